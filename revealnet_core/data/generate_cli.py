"""
``revealnet generate``: write a split of synthetic scenes, in parallel and resumable.

Scenes already present in ``OUT/<split>/`` are skipped (whatever ``--realism`` made them: give
each preset its own ``--out``); each file is written to a temporary name and renamed, so an
interrupted run leaves no partial scene. The output of a seed does not depend on the number of
workers.
"""

import os


def add_arguments(parser) -> None:
    from revealnet_core.data.sample import GROUND_TRUTH_FRAMES
    from revealnet_core.data.synthetic.realism import PRESET_NAMES
    from revealnet_core.data.synthetic.scene import SceneConfig

    scene = SceneConfig()
    parser.add_argument('--split', required=True, choices=('train', 'val', 'test'))
    parser.add_argument('--scenes', type=int, required=True, help='number of scenes')
    parser.add_argument(
        '--first-scene',
        type=int,
        default=0,
        metavar='N',
        help="start at the split's scene N (its seed is the split's first plus N), so that "
        'several runs or presets get other rooms (default: 0)',
    )
    parser.add_argument('--out', required=True, help='output directory (split subfolder added)')
    parser.add_argument(
        '--workers', type=int, default=os.cpu_count() or 1, help='processes (default: all cores)'
    )
    parser.add_argument(
        '--frames',
        type=int,
        default=None,
        help=f'frames rendered and fused per scene (default: {scene.num_frames})',
    )
    parser.add_argument(
        '--filled',
        action='store_true',
        default=None,
        help='complete masks with solid interiors '
        f'(default: {"on" if scene.filled_gt else "off"})',
    )
    parser.add_argument(
        '--realism',
        choices=PRESET_NAMES,
        default='clean',
        help='sensor and pose errors: clean (none), realistic (SLAM pose drift, structured-light '
        'depth artefacts, colour artefacts, more furniture sub-types and clutter), drift (pose '
        'error only) or real (realistic plus the furniture and rooms of real homes and offices, '
        'depth lost on thin parts and at the range limits, colour field-of-view mismatch, '
        'loop-closure jumps, stereo RMS depth noise) (default: clean)',
    )
    parser.add_argument(
        '--ground-truth-frame',
        choices=GROUND_TRUTH_FRAMES,
        default=scene.ground_truth_frame,
        help="under pose error, annotate the objects in the scan's reconstruction (map: each "
        'object aligned to where the drifted poses fused it, as ScanNet annotates its meshes) '
        f'or in the true world frame (world) (default: {scene.ground_truth_frame})',
    )


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)


def _generate_one(job) -> tuple[int, float]:
    import time

    from revealnet_core.data.sample import save_sample
    from revealnet_core.data.synthetic.scene import generate_scene

    seed, path, config = job
    t0 = time.perf_counter()
    save_sample(path, generate_scene(seed, config))
    return seed, time.perf_counter() - t0


def generate_split(
    split: str,
    num_scenes: int,
    out_dir: str,
    workers: int = 1,
    config=None,
    progress: bool = True,
    first_scene: int = 0,
) -> dict:
    """
    Generate ``num_scenes`` scenes of ``split``, from its scene ``first_scene`` on, into
    ``out_dir/<split>/``.

    Returns:
        ``{'written': n, 'skipped': n, 'seconds': s, 'scenes_per_minute': r}``.
    """
    import multiprocessing as mp
    import time

    from tqdm import tqdm

    from revealnet_core.data.splits import scene_filename, split_seeds
    from revealnet_core.data.synthetic.scene import SceneConfig

    if workers < 1:
        raise ValueError(f'workers must be >= 1, got {workers}')
    config = config or SceneConfig()
    directory = os.path.join(out_dir, split)
    os.makedirs(directory, exist_ok=True)
    jobs = []
    for seed in split_seeds(split, num_scenes, first_scene):
        path = os.path.join(directory, scene_filename(seed))
        if not os.path.exists(path):
            jobs.append((seed, path, config))
    skipped = num_scenes - len(jobs)
    t0 = time.perf_counter()
    bar = tqdm(total=len(jobs), desc=f'generate {split}', unit='scene', disable=not progress)
    if workers == 1 or len(jobs) <= 1:
        _init_worker()
        for job in jobs:
            _generate_one(job)
            bar.update(1)
    else:
        # Spawned workers with single-threaded BLAS: threads only fight over the cores.
        for var in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
            os.environ.setdefault(var, '1')
        with mp.get_context('spawn').Pool(workers, initializer=_init_worker) as pool:
            for _ in pool.imap_unordered(_generate_one, jobs):
                bar.update(1)
    bar.close()
    seconds = time.perf_counter() - t0
    rate = len(jobs) / seconds * 60 if jobs and seconds > 0 else 0.0
    return {
        'written': len(jobs),
        'skipped': skipped,
        'seconds': seconds,
        'scenes_per_minute': rate,
    }


def run(args) -> int:
    from revealnet_core.data.splits import split_seeds
    from revealnet_core.data.synthetic.realism import RealismConfig
    from revealnet_core.data.synthetic.scene import SceneConfig
    from revealnet_core.settings import with_values

    if args.scenes < 0:
        print(f'--scenes must be >= 0, got {args.scenes}')
        return 2
    first_scene = getattr(args, 'first_scene', 0)
    try:
        split_seeds(args.split, args.scenes, first_scene)  # the range exists
        config = with_values(
            SceneConfig(),
            num_frames=args.frames,
            filled_gt=args.filled,
            ground_truth_frame=getattr(args, 'ground_truth_frame', None),
            realism=RealismConfig.preset(getattr(args, 'realism', None) or 'clean'),
        )
    except ValueError as e:
        print(e)
        return 2
    stats = generate_split(
        args.split, args.scenes, args.out, args.workers, config, first_scene=first_scene
    )
    print(
        f'wrote {stats["written"]} scenes, skipped {stats["skipped"]} existing, '
        f'{stats["seconds"]:.1f} s, {stats["scenes_per_minute"]:.1f} scenes/min '
        f'with {args.workers} workers'
    )
    return 0
