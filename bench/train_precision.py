"""
Training in fp32 and in bf16 side by side (numbers and a plot, not a test).

Runs ``revealnet train`` twice from the same seed on the same scenes, one run per precision,
one after the other (so neither slows the other), and writes the overlaid loss curves of the
two runs (``--png``, default ``training/bf16_vs_fp32_losses.png``) and prints the median
seconds per step of each (real crops: every step a new crop, so new shapes for the completion
head) and their ratio.

    .venv/bin/python bench/train_precision.py --data data/train --steps 300 [--threads 2]
"""

import argparse
import csv
import os
import subprocess
import sys
import tempfile

import numpy as np

PRECISIONS = ('fp32', 'bf16')
CURVES = ('total', 'objectness', 'class', 'box', 'completion', 'proxy')


def run(data: str, out: str, steps: int, precision: str, threads: int) -> float:
    """Train one run; returns its median seconds per step (from the command's output)."""
    command = [
        sys.executable,
        '-m',
        'revealnet_ros.cli',
        'train',
        '--data',
        data,
        '--out',
        out,
        '--steps',
        str(steps),
        '--precision',
        precision,
        '--threads',
        str(threads),
        '--val-every',
        str(10 * steps),
        '--checkpoint-every-s',
        '1e9',
    ]
    result = subprocess.run(command, capture_output=True, text=True, check=True)
    for line in result.stdout.splitlines():
        if line.startswith('seconds_per_step:'):
            return float(line.split(':')[1])
    raise RuntimeError(f'no seconds_per_step in the output of {" ".join(command)}')


def read_log(path: str) -> dict[str, np.ndarray]:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in ('step', *CURVES)}


def plot(logs: dict[str, dict], png: str, window: int = 3) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(13, 7), sharex=True)
    for ax, name in zip(axes.flat, CURVES):
        for precision, log in logs.items():
            v = log[name]
            w = min(window, len(v))
            smooth = np.convolve(v, np.ones(w) / w, mode='valid')
            ax.plot(log['step'][w - 1 :], smooth, label=precision)
        ax.set_title(name)
        ax.set_yscale('log')
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend()
    for ax in axes[1]:
        ax.set_xlabel('step')
    fig.suptitle(
        f'lite, same seed and crops: fp32 vs bf16 (moving average of {window} logged points, '
        'one per 10 steps)'
    )
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(png)), exist_ok=True)
    fig.savefig(png, dpi=90)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--data', required=True, help='directory of training scenes (*.npz)')
    parser.add_argument('--steps', type=int, default=300)
    parser.add_argument('--threads', type=int, default=os.cpu_count() or 1)
    parser.add_argument('--png', default=os.path.join('training', 'bf16_vs_fp32_losses.png'))
    args = parser.parse_args(argv)
    logs, seconds = {}, {}
    with tempfile.TemporaryDirectory(prefix='revealnet_precision_') as tmp:
        for precision in PRECISIONS:
            out = os.path.join(tmp, precision)
            seconds[precision] = run(args.data, out, args.steps, precision, args.threads)
            logs[precision] = read_log(os.path.join(out, 'log.csv'))
            final = logs[precision]['total'][-20:].mean()
            print(
                f'{precision}: {seconds[precision]:.3f} s per step, mean total loss of the '
                f'last 20 logged points {final:.3f}',
                flush=True,
            )
    plot(logs, args.png)
    print(f'wrote {args.png}')
    print(f'bf16_vs_fp32_train_step_speedup: {seconds["fp32"] / seconds["bf16"]:.2f}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
