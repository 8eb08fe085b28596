"""``revealnet anchors``: k-means anchor sizes (voxels) of the boxes of a training split."""


def add_arguments(parser) -> None:
    parser.add_argument('--data', required=True, help='directory of training scenes (*.npz)')
    parser.add_argument('--out', required=True, help='anchors JSON to write')
    parser.add_argument('--k', type=int, default=9, help='number of anchors (paper: 9)')
    parser.add_argument('--seed', type=int, default=0)


def run(args) -> int:
    from revealnet_core.model.anchors import (
        box_sizes_from_samples,
        kmeans_anchors,
        save_anchors,
        split_anchors,
    )
    from revealnet_core.model.config import LITE
    from revealnet_core.train import scene_paths

    sizes = box_sizes_from_samples(scene_paths(args.data))
    anchors = kmeans_anchors(sizes, args.k, seed=args.seed)
    save_anchors(args.out, anchors, LITE.voxel_size_m)
    small, _ = split_anchors(anchors, LITE.voxel_size_m, LITE.large_anchor_m)
    for a, is_small in zip(anchors, small):
        print(f'{"small" if is_small else "large"} {a[0]:6.1f} {a[1]:6.1f} {a[2]:6.1f}')
    print(f'{len(sizes)} boxes -> {args.out}')
    return 0
