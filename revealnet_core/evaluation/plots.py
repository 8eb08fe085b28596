"""
Figures of the evaluation: precision-recall curves per class, completion mAP per observed fraction.

Matplotlib is used through its object API (``Figure`` + Agg canvas): no global backend is set and
nothing is imported until a figure is drawn.
"""

import math
import os
from typing import Mapping

import numpy as np

from revealnet_core.classes import CLASS_COLORS, CLASS_NAMES


def _save(fig, path: str) -> str:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    FigureCanvasAgg(fig)
    from revealnet_core.io.atomic import atomic_write

    with atomic_write(path) as f:  # whole or not at all
        fig.savefig(f, format='png', dpi=100)
    return path


def plot_pr_curves(
    curves: Mapping[str, tuple[np.ndarray, np.ndarray]],
    ap: Mapping[str, float],
    title: str,
    path: str,
) -> str:
    """
    Write one PNG with the precision-recall curve of each class (raw and interpolated precision).

    Args:
        curves: ``{class_name: (precision (P,), recall (P,))}``.
        ap: ``{class_name: AP}`` in [0, 1], shown in the legend.
        title: figure title.
        path: output PNG path (parent folders are created).

    Returns:
        ``path``.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 5.2))
    ax = fig.add_subplot(1, 1, 1)
    for c, name in enumerate(CLASS_NAMES):
        if name not in curves:
            continue
        precision, recall = (np.asarray(v, np.float64) for v in curves[name])
        color = CLASS_COLORS[c]
        # The curve starts at recall 0 with the first precision; interpolation = running max.
        rec = np.concatenate([[0.0], recall])
        pre = np.concatenate([precision[:1], precision]) if precision.size else np.zeros(1)
        interp = np.maximum.accumulate(pre[::-1])[::-1]
        value = ap.get(name, math.nan)
        label = f'{name} ({100 * value:.1f})' if not math.isnan(value) else name
        ax.plot(rec, pre, color=color, alpha=0.35, linewidth=1.0)
        ax.step(rec, interp, where='pre', color=color, linewidth=1.6, label=label)
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(0.0, 1.02)
    ax.set_xlabel('recall')
    ax.set_ylabel('precision')
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if curves:
        ax.legend(loc='lower left', fontsize=8, title='class (AP %)', title_fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def plot_observed_fraction(split: Mapping[str, Mapping[str, float]], title: str, path: str) -> str:
    """
    Bar chart of the completion mAP per observed-fraction bin (like the appendix's Fig. 5).

    Args:
        split: ``{bin_label: {'mAP': value in [0, 1], 'num_gt': count, ...}}``.
    """
    from matplotlib.figure import Figure

    labels = list(split)
    values = [100 * split[b]['mAP'] if not math.isnan(split[b]['mAP']) else 0.0 for b in labels]
    fig = Figure(figsize=(6.0, 4.0))
    ax = fig.add_subplot(1, 1, 1)
    bars = ax.bar(range(len(labels)), values, color=(0.2, 0.45, 0.7))
    for bar, b in zip(bars, labels):
        text = '-' if math.isnan(split[b]['mAP']) else f'{bar.get_height():.1f}'
        ax.annotate(
            f'{text}\n(n={int(split[b].get("num_gt", 0))})',
            (bar.get_x() + bar.get_width() / 2, bar.get_height()),
            ha='center',
            va='bottom',
            fontsize=8,
        )
    ax.set_xticks(range(len(labels)), labels)
    ax.set_xlabel('observed fraction of the object')
    ax.set_ylabel('completion mAP@0.5 (%)')
    ax.set_ylim(0, max(values + [1.0]) * 1.25)
    ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path)
