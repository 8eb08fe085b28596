"""
``revealnet train-head``: retrain the completion head alone on a frozen network (see
:mod:`revealnet_core.training.completion_head`), then write the weights with the new head.

    revealnet train-head --weights lite.pt --data clean/train realistic/train \\
        --val clean/val realistic/val --out RUN [--resume]

``RUN/cache/`` holds the cached crops (kept: a rerun or ``--resume`` goes on from them),
``RUN/last.pt`` / ``RUN/best.pt`` the head, ``RUN/weights.pt`` the exported weights (the best
head by validation mask IoU).
"""

# Options that set a HeadTrainConfig field (None: the config's default).
CONFIG_OPTIONS = (
    'steps',
    'boxes_per_step',
    'lr',
    'lr_decay_steps',
    'distill_weight',
    'channels',
    'seed',
)


def add_arguments(parser) -> None:
    from revealnet_core.training.config import HeadTrainConfig  # light: no torch import

    d = HeadTrainConfig()
    parser.add_argument('--weights', required=True, help='the network to keep (frozen)')
    parser.add_argument('--data', nargs='+', required=True, help='training scene folders')
    parser.add_argument('--val', nargs='+', required=True, help='validation scene folders')
    parser.add_argument('--out', required=True, help='run directory (cache, head, weights)')
    parser.add_argument('--resume', action='store_true', help='continue from OUT/last.pt')
    parser.add_argument('--steps', type=int, default=None, help=f'default {d.steps}')
    parser.add_argument(
        '--boxes-per-step', type=int, default=None, help=f'default {d.boxes_per_step}'
    )
    parser.add_argument('--lr', type=float, default=None, help=f'Adam, default {d.lr}')
    parser.add_argument(
        '--lr-decay-steps',
        type=int,
        default=None,
        help=f'x0.1 every N (default {d.lr_decay_steps})',
    )
    parser.add_argument(
        '--distill-weight',
        type=float,
        default=None,
        help=f'share of the loss from the old head (default {d.distill_weight})',
    )
    parser.add_argument(
        '--channels', type=int, default=None, help="the new head's width (default: the source's)"
    )
    parser.add_argument('--seed', type=int, default=None, help=f'default {d.seed}')
    parser.add_argument('--threads', type=int, default=None, help='CPU threads (default: all)')


def run(args) -> int:
    import os

    import torch

    from revealnet_core.training.completion_head import (
        build_head_cache,
        export_head_weights,
        train_head,
    )
    from revealnet_core.training.config import HeadTrainConfig

    if args.threads:
        torch.set_num_threads(args.threads)
    given = {k: getattr(args, k) for k in CONFIG_OPTIONS if getattr(args, k) is not None}
    config = HeadTrainConfig(**given)
    cache = os.path.join(args.out, 'cache')
    train_cache = build_head_cache(args.weights, args.data, os.path.join(cache, 'train'), config)
    val_cache = build_head_cache(args.weights, args.val, os.path.join(cache, 'val'), config)
    result = train_head(args.weights, train_cache, val_cache, args.out, config, args.resume)
    weights = os.path.join(args.out, 'weights.pt')
    export_head_weights(args.weights, os.path.join(args.out, 'best.pt'), weights)
    print(f'step {result["step"]}: best val mask IoU {result["best_iou"]:.4f}')
    print(f'weights: {weights}')
    return 130 if result['interrupted'] else 0
