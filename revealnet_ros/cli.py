"""
The ``revealnet`` command line: one subcommand per module.

Each subcommand module defines ``add_arguments(parser)`` and ``run(args) -> int``; it is imported
only when its subcommand runs (no work at import time).
"""

import argparse
import importlib
import sys

# name -> (module, one-line help)
SUBCOMMANDS = {
    'demo': (
        'revealnet_ros.demo_cli',
        'the main job: scan a synthetic room from one side, replay it and complete its objects',
    ),
    'train': ('revealnet_core.training.train_cli', 'train RevealNet on generated scenes'),
    'train-head': (
        'revealnet_core.training.head_cli',
        'retrain the completion head alone on a frozen network (e.g. factorised kernels)',
    ),
    'anchors': ('revealnet_core.model.anchors_cli', 'k-means anchor sizes of a training split'),
    'evaluate': (
        'revealnet_core.evaluation.evaluate_cli',
        'mAP@0.5 of completion, detection and instance segmentation on a split',
    ),
    'replay': ('revealnet_ros.replay_cli', 'fuse and complete a recorded bag offline (no ROS)'),
    'play': ('revealnet_ros.play_cli', 'publish a bag into a live ROS 2 graph (needs rclpy)'),
    'generate': (
        'revealnet_core.data.generate_cli',
        'write a split of synthetic scanned scenes with complete ground truth',
    ),
    'show': ('revealnet_core.data.show_cli', 'PNG overview of a scene sample'),
}


def build_parser(commands=None) -> argparse.ArgumentParser:
    """
    The parser; the options of ``commands`` (names, None = all) are added, which imports their
    modules (the others are listed with their help line only, so ``revealnet --help`` is fast).
    """
    parser = argparse.ArgumentParser(
        prog='revealnet', description='RevealNet: seeing behind objects in RGB-D scans.'
    )
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        sub_parser.set_defaults(_module=module_name)
        if commands is None or name in commands:
            importlib.import_module(module_name).add_arguments(sub_parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    chosen = next((a for a in argv if not a.startswith('-')), None)
    parser = build_parser([chosen] if chosen in SUBCOMMANDS else [])
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    return int(importlib.import_module(args._module).run(args) or 0)


if __name__ == '__main__':
    sys.exit(main())
