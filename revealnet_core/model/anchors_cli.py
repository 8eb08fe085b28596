"""``revealnet anchors``: k-means anchor sizes (voxels) of the boxes of a training split."""

import inspect


def _kmeans_defaults() -> dict:
    """The defaults of :func:`kmeans_anchors`' options (the one source of ``--k``, ``--seed``)."""
    from revealnet_core.model.anchors import kmeans_anchors

    parameters = inspect.signature(kmeans_anchors).parameters
    return {name: parameters[name].default for name in ('k', 'seed')}


def add_arguments(parser) -> None:
    defaults = _kmeans_defaults()
    parser.add_argument('--data', required=True, help='directory of training scenes (*.npz)')
    parser.add_argument('--out', required=True, help='anchors JSON to write')
    parser.add_argument(
        '--k',
        type=int,
        default=None,
        help=f'number of anchors (default: {defaults["k"]}; paper: 9)',
    )
    parser.add_argument(
        '--seed',
        type=int,
        default=None,
        help=f'seed of the k-means++ initialisation (default: {defaults["seed"]})',
    )


def run(args) -> int:
    from revealnet_core.model.anchors import (
        box_sizes_from_samples,
        kmeans_anchors,
        save_anchors,
        split_anchors,
    )
    from revealnet_core.model.config import LITE
    from revealnet_core.training.data import scene_paths

    sizes = box_sizes_from_samples(scene_paths(args.data))
    given = {'k': args.k, 'seed': args.seed}
    anchors = kmeans_anchors(sizes, **{n: v for n, v in given.items() if v is not None})
    save_anchors(args.out, anchors, LITE.voxel_size_m)
    small, _ = split_anchors(anchors, LITE.voxel_size_m, LITE.large_anchor_m)
    for a, is_small in zip(anchors, small):
        print(f'{"small" if is_small else "large"} {a[0]:6.1f} {a[1]:6.1f} {a[2]:6.1f}')
    print(f'{len(sizes)} boxes -> {args.out}')
    return 0
