"""``revealnet train``: train RevealNet on generated scenes (see :mod:`revealnet_core.train`)."""


def add_arguments(parser) -> None:
    parser.add_argument('--data', required=True, help='directory of training scenes (*.npz)')
    parser.add_argument('--out', required=True, help='run directory (checkpoints, log, plot)')
    parser.add_argument(
        '--config', default='lite', choices=('lite', 'paper'), help='network configuration'
    )
    parser.add_argument('--steps', type=int, default=20000, help='total training steps')
    parser.add_argument('--resume', action='store_true', help='continue from OUT/last.pt')
    parser.add_argument('--device', default='cpu', help="'cpu', 'cuda' or 'cuda:N'")
    parser.add_argument('--val', default=None, help='directory of validation scenes (*.npz)')
    parser.add_argument('--anchors', default=None, help='anchors JSON (default: k-means)')
    parser.add_argument(
        '--optimizer',
        default=None,
        choices=('sgd', 'adam'),
        help='default: adam for lite, sgd (the paper) for paper',
    )
    parser.add_argument(
        '--lr',
        type=float,
        default=None,
        help='default 0.005 sgd, 0.001 adam; with --resume: restart at this rate',
    )
    parser.add_argument(
        '--lr-decay-steps',
        type=int,
        default=100_000,
        help='multiply the learning rate by 0.1 every this many steps',
    )
    parser.add_argument(
        '--completion-iou-loss',
        type=float,
        default=None,
        metavar='W',
        help='add W * (1 - soft IoU) per box to the completion BCE '
        "(default: the configuration's / checkpoint's, 0 = paper)",
    )
    parser.add_argument('--checkpoint-every-s', type=float, default=300.0)
    parser.add_argument('--val-every', type=int, default=500)
    parser.add_argument('--workers', type=int, default=1, help='DataLoader workers for crops')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument(
        '--threads', type=int, default=None, help='CPU threads (default: all cores)'
    )
    parser.add_argument('--no-color', action='store_true', help="ablation 'no color'")
    parser.add_argument('--no-proxy', action='store_true', help="ablation 'no proxy'")
    parser.add_argument('--no-completion', action='store_true', help="ablation 'no completion'")


def run(args) -> int:
    from revealnet_core.model.config import get_config
    from revealnet_core.train import train, TrainConfig

    model_config = get_config(
        args.config,
        use_color=not args.no_color,
        use_proxy_loss=not args.no_proxy,
        use_completion=not args.no_completion,
    )
    train_config = TrainConfig(
        steps=args.steps,
        optimizer=args.optimizer,
        lr=args.lr,
        lr_decay_steps=args.lr_decay_steps,
        checkpoint_every_s=args.checkpoint_every_s,
        val_every=args.val_every,
        seed=args.seed,
        num_workers=args.workers,
        completion_iou_loss_weight=args.completion_iou_loss,
    )
    result = train(
        model_config,
        train_config,
        args.data,
        args.out,
        device=args.device,
        resume=args.resume,
        val_dir=args.val,
        anchors_path=args.anchors,
        threads=args.threads,
    )
    losses = ' '.join(f'{k}={v:.4f}' for k, v in result['last_losses'].items())
    print(f'step {result["step"]}: {losses}')
    print(f'seconds_per_step: {result["seconds_per_step"]:.3f}')
    print(f'checkpoint: {result["checkpoint"]}')
    return 130 if result['interrupted'] else 0
