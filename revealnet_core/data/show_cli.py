"""``revealnet show SCENE.npz --out PNG``: a colour keyframe, the partial scan, the complete GT."""

MAX_POINTS = 20000  # points drawn per 3D panel


def add_arguments(parser) -> None:
    parser.add_argument('scene', help='scene sample (.npz) written by revealnet generate')
    parser.add_argument('--out', required=True, help='PNG file to write')
    parser.add_argument(
        '--max-points',
        type=int,
        default=None,
        help=f'points drawn per 3D panel, subsampled (default: {MAX_POINTS})',
    )


def render_overview(sample, out_path: str, max_points: int = MAX_POINTS) -> None:
    """Write a three-panel PNG of ``sample`` (``SceneSample``) to ``out_path``."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np

    from revealnet_core.classes import CLASS_COLORS, CLASS_NAMES
    from revealnet_core.data.sample import paste_mask
    from revealnet_core.fusion.surface import observed_surface

    rng = np.random.default_rng(0)
    grid = sample.grid
    v = grid.voxel_size_m
    origin = np.asarray(grid.origin_m)

    def centres(mask):
        return origin + (np.argwhere(mask) + 0.5) * v

    def thin(points, colors):
        if len(points) > max_points:
            keep = rng.choice(len(points), max_points, replace=False)
            return points[keep], colors[keep]
        return points, colors

    fig = plt.figure(figsize=(18, 6))
    ax = fig.add_subplot(1, 3, 1)
    if len(sample.keyframes):
        ax.imshow(sample.keyframes.images[len(sample.keyframes) // 2])
        ax.set_title(f'keyframe {len(sample.keyframes) // 2} of {len(sample.keyframes)}')
    else:
        ax.set_title('no keyframes')
    ax.axis('off')
    surface = observed_surface(sample.tsdf_vox, sample.known)
    pts = centres(surface)
    z = pts[:, 2] if len(pts) else np.zeros(0)
    cols = plt.cm.viridis(np.clip(z / 2.2, 0, 1))[:, :3] if len(pts) else np.zeros((0, 3))
    pts, cols = thin(pts, cols)
    lo, hi = origin, np.asarray(grid.max_m)
    for k, (title, P, C) in enumerate([('fused partial surface (observed voxels)', pts, cols)]):
        ax = fig.add_subplot(1, 3, 2 + k, projection='3d')
        ax.scatter(P[:, 0], P[:, 1], P[:, 2], c=C, s=0.5, depthshade=False)
        ax.set_title(title)
    obj_pts, obj_cols = [], []
    for o in sample.objects:
        full = paste_mask(o.complete, o.offset_vox, grid.dims)
        p = centres(full)
        c = np.tile(np.asarray(CLASS_COLORS[o.class_id]), (len(p), 1))
        observed = paste_mask(o.observed, o.offset_vox, grid.dims)[full]
        c[~observed] *= 0.55  # unseen parts darker
        obj_pts.append(p)
        obj_cols.append(c)
    P = np.concatenate(obj_pts) if obj_pts else np.zeros((0, 3))
    C = np.concatenate(obj_cols) if obj_cols else np.zeros((0, 3))
    P, C = thin(P, C)
    ax3 = fig.add_subplot(1, 3, 3, projection='3d')
    ax3.scatter(P[:, 0], P[:, 1], P[:, 2], c=C, s=0.8, depthshade=False)
    counts = {}
    for o in sample.objects:
        counts[CLASS_NAMES[o.class_id]] = counts.get(CLASS_NAMES[o.class_id], 0) + 1
    ax3.set_title(
        'complete GT by class (unseen darker)\n'
        + ', '.join(f'{n} {k}' for k, n in counts.items()),
        fontsize=9,
    )
    for a in fig.axes[1:]:
        a.set_xlim(lo[0], hi[0])
        a.set_ylim(lo[1], hi[1])
        a.set_zlim(lo[2], max(hi[2], lo[2] + 0.5))
        a.set_box_aspect((hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]))
        a.view_init(elev=55, azim=-60)
    fig.suptitle(
        f'{sample.name}: {len(sample.objects)} objects, grid {grid.dims}, realism {sample.realism}'
    )
    fig.tight_layout()
    fig.savefig(out_path, dpi=90)
    plt.close(fig)


def summary(sample) -> str:
    """Two lines about ``sample``: name, objects and grid; the sensor and pose errors it has."""
    from revealnet_core.data.sample import describe_ground_truth
    from revealnet_core.data.synthetic.realism import describe_realism

    where = describe_ground_truth(sample.realism, sample.ground_truth_frame)
    where = f'; {where}' if where else ''
    return (
        f'{sample.name}: {len(sample.objects)} objects, grid {tuple(sample.grid.dims)}\n'
        f'realism: {describe_realism(sample.realism)}{where}'
    )


def run(args) -> int:
    from revealnet_core.data.sample import load_sample

    try:
        sample = load_sample(args.scene)
    except ValueError as exc:
        print(f'error: {exc}')
        return 1
    max_points = MAX_POINTS if args.max_points is None else args.max_points
    print(summary(sample))
    render_overview(sample, args.out, max_points)
    print(f'wrote {args.out}')
    return 0
