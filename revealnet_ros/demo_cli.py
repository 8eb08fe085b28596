"""``revealnet demo``: scan a synthetic room from one side, replay it, complete its objects."""

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--out', default='demo_out', help='output directory (default demo_out)')
    parser.add_argument(
        '--weights', default=None, help='RevealNet checkpoint (default: the shipped lite weights)'
    )
    parser.add_argument('--device', default='cpu', help='torch device, e.g. cpu or cuda')
    parser.add_argument('--seed', type=int, default=None, help='demo scene seed')
    parser.add_argument(
        '--score-threshold',
        type=float,
        default=None,
        help='minimum detection score (default: the predictor default)',
    )
    parser.add_argument(
        '--augmentations',
        type=int,
        default=None,
        choices=(1, 2, 4, 8),
        help='network passes on flipped / rotated copies of the scene, fused '
        '(default: the predictor default, 8; 1 is ~8x faster)',
    )
    parser.add_argument('--no-progress', action='store_true', help='hide progress bars')


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace
    import os
    import time

    from revealnet_core.inference import InferenceConfig, RevealNetPredictor
    from revealnet_ros.demo import DemoConfig, run_demo

    start = time.time()
    inference = InferenceConfig(weights_path=args.weights, device=args.device)
    if args.score_threshold is not None:
        inference = replace(inference, score_threshold=args.score_threshold)
    if args.augmentations is not None:
        inference = replace(inference, augmentations=args.augmentations)
    try:
        predictor = RevealNetPredictor(inference)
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
