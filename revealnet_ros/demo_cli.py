"""``revealnet demo``: scan a synthetic room from one side, replay it, complete its objects."""

import argparse

from revealnet_ros.replay_cli import add_completion_arguments, inference_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--out', default='demo_out', help='output directory (default demo_out)')
    parser.add_argument('--seed', type=int, default=None, help='demo scene seed')
    add_completion_arguments(parser)
    parser.add_argument('--no-progress', action='store_true', help='hide progress bars')


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace
    import os
    import time

    from revealnet_core.inference import RevealNetPredictor
    from revealnet_ros.demo import DemoConfig, run_demo

    start = time.time()
    try:
        predictor = RevealNetPredictor(inference_config(args))
    except (FileNotFoundError, ValueError) as err:
        print(f'error: {err}')
        return 2
    config = DemoConfig() if args.seed is None else replace(DemoConfig(), seed=args.seed)
    result = run_demo(args.out, predictor, config, progress=not args.no_progress)
    out = os.path.abspath(args.out)
    print(
        f'\n{result["scene"]}: {len(result["ground_truth"])} ground-truth objects, '
        f'{len(result["detections"])} detections\n'
    )
    print(result['table'])
    print(f'\nwrote to {out}/ in {time.time() - start:.0f} s:')
    for name in (
        'preview.png',
        'objects.json',
        'objects/',
        'scene_mesh.ply',
        'report.md',
        'demo_scan/',
    ):
        print(f'  {os.path.join(out, name)}')
    return 0
