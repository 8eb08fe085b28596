"""
Completion time and peak memory on rooms of 5 x 5, 10 x 10 and 15 x 15 m (numbers, not tests).

Each room is a furnished box room (bench/model.py's ``make_scene``: floor, walls, random boxes;
2.25 m high, 4.69 cm voxels) with 20 colour keyframes, completed by the shipped weights through
``RevealNetPredictor.predict`` with the inference defaults (passes, precision, memory budget)
unless overridden. A room whose estimated network peak exceeds ``inference.max_network_mb``
runs on windows (``revealnet_core.inference.windows``); the table shows how many. Every room
runs in a fresh process, whose peak RSS is the memory figure (model, scene, keyframes and the
network together); ``estimate`` is the windows' estimated network peak.

    .venv/bin/python bench/rooms.py [--sizes-m 5 10 15] [--augmentations 8] [--precision fp32]
                                    [--max-network-mb 2048] [--threads 2]
"""

import argparse
from dataclasses import replace
import multiprocessing as mp
import os
import resource
import time

from model import HEIGHT_VOX, make_scene, render_views, VOXEL_M


def run_room(size_m, overrides, threads, queue):
    import numpy as np
    import torch

    from revealnet_core.geometry.grid import Grid
    from revealnet_core.inference import InferenceConfig, RevealNetPredictor
    from revealnet_core.inference.windows import estimated_pass_mb

    torch.set_num_threads(threads)
    n = int(round(size_m / VOXEL_M))
    tsdf, known = make_scene((n, n), seed=int(size_m))
    keyframes = render_views(tsdf, known, 20)
    predictor = RevealNetPredictor(replace(InferenceConfig(), **overrides))
    grid = Grid((0.0, 0.0, 0.0), VOXEL_M, tsdf.shape)
    windows = predictor.windows(grid)
    cfg = predictor.model.config
    estimate = max(
        estimated_pass_mb(w.hi - w.lo, cfg.color_feature_channels, cfg.f5_channels)
        for w in windows
    )
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    t0 = time.perf_counter()
    objects = predictor.predict(tsdf, known, grid, keyframes)
    seconds = time.perf_counter() - t0
    queue.put(
        {
            'room': f'{size_m:g} x {size_m:g} m',
            'voxels': f'{n}x{n}x{HEIGHT_VOX}',
            'windows': len(windows),
            'window': 'x'.join(str(int(v)) for v in windows[0].hi - windows[0].lo),
            'estimate_mb': estimate,
            'seconds': seconds,
            'objects': len(objects),
            'rss_before_mb': before,
            'peak_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            'precision': str(predictor.compute_dtype).replace('torch.', ''),
            'passes': predictor.config.augmentations,
            'budget_mb': predictor.config.max_network_mb,
            'objects_per_window': np.bincount(
                [o.extra.get('window', 0) for o in objects], minlength=len(windows)
            ).tolist(),
        }
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--sizes-m', type=float, nargs='+', default=[5.0, 10.0, 15.0])
    parser.add_argument('--augmentations', type=int, default=None)
    parser.add_argument('--precision', default=None, choices=('auto', 'fp32', 'bf16'))
    parser.add_argument('--max-network-mb', type=float, default=None)
    parser.add_argument('--threads', type=int, default=os.cpu_count() or 1)
    args = parser.parse_args(argv)
    overrides = {
        key: value
        for key, value in (
            ('augmentations', args.augmentations),
            ('precision', args.precision),
            ('max_network_mb', args.max_network_mb),
        )
        if value is not None
    }
    ctx = mp.get_context('spawn')
    rows = []
    for size in args.sizes_m:
        q = ctx.Queue()
        proc = ctx.Process(target=run_room, args=(size, overrides, args.threads, q))
        proc.start()
        proc.join()
        if proc.exitcode != 0 or q.empty():
            print(f'{size:g} m room: failed (exit code {proc.exitcode})')
            continue
        row = q.get()
        rows.append(row)
        print(
            f'{row["room"]:13s} {row["voxels"]:11s} {row["precision"]} {row["passes"]} passes: '
            f'{row["windows"]} window(s) of {row["window"]} (estimate {row["estimate_mb"]:.0f} '
            f'MB, budget {row["budget_mb"]:.0f}), {row["seconds"]:.1f} s, {row["objects"]} '
            f'objects {row["objects_per_window"]}, peak RSS {row["peak_mb"]:.0f} MB '
            f'(before {row["rss_before_mb"]:.0f})',
            flush=True,
        )
    return 0 if len(rows) == len(args.sizes_m) else 1


if __name__ == '__main__':
    raise SystemExit(main())
