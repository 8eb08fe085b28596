"""
Markdown tables shaped like the paper's (Tables 1-4 and the appendix's Fig. 5 split).

Inputs are metric dictionaries with values in [0, 1]; cells print percent with two decimals, as
the paper does, and ``-`` where a value is nan or missing (a class without ground truth).
"""

import math
from typing import Mapping

from revealnet_core.classes import CLASS_NAMES

TASK_TITLES = {
    'completion': 'Semantic instance completion',
    'detection': '3D detection',
    'segmentation': 'Semantic instance segmentation',
}


def format_percent(value) -> str:
    """``0.21774 -> '21.77'``; nan or None -> ``'-'``."""
    if value is None or math.isnan(float(value)):
        return '-'
    return f'{100.0 * float(value):.2f}'


def _markdown(header: list[str], rows: list[list[str]]) -> str:
    align = [':--'] + ['--:'] * (len(header) - 1)
    lines = ['| ' + ' | '.join(cells) + ' |' for cells in [header, align] + rows]
    return '\n'.join(lines)


def class_table(rows: Mapping[str, Mapping[str, float]], first_column: str = 'method') -> str:
    """
    Per-class table like the paper's Table 1: one row per method, the 8 classes and the average.

    Args:
        rows: ``{row_label: {class_name: AP, ..., 'mAP': mean}}``, values in [0, 1].
        first_column: header of the label column.
    """
    header = [first_column, *CLASS_NAMES, '**avg**']
    body = [
        [
            label,
            *(format_percent(row.get(name)) for name in CLASS_NAMES),
            format_percent(row.get('mAP')),
        ]
        for label, row in rows.items()
    ]
    return _markdown(header, body)


def summary_table(rows: Mapping[str, Mapping[str, float]]) -> str:
    """
    Task summary like the paper's Tables 3 and 4 (plus the completion column).

    Args:
        rows: ``{row_label: {'completion': mAP, 'detection': mAP, 'segmentation': mAP}}``.
    """
    tasks = list(TASK_TITLES)
    header = ['method', *(TASK_TITLES[t] for t in tasks)]
    body = [[label, *(format_percent(row.get(t)) for t in tasks)] for label, row in rows.items()]
    return _markdown(header, body)


def observed_fraction_table(split: Mapping[str, Mapping[str, float]]) -> str:
    """
    Completion mAP@0.5 per observed-fraction bin (the appendix's Fig. 5 as a table).

    Args:
        split: ``{bin_label: {class_name: AP, ..., 'mAP': mean, 'num_gt': count}}``.
    """
    header = ['observed fraction', 'objects', *CLASS_NAMES, '**avg**']
    body = [
        [
            label,
            str(int(row.get('num_gt', 0))),
            *(format_percent(row.get(name)) for name in CLASS_NAMES),
            format_percent(row.get('mAP')),
        ]
        for label, row in split.items()
    ]
    return _markdown(header, body)
