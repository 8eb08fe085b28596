"""
A small stateful accumulator over scenes for the pure metrics of ``metrics.py``.

Each ``add`` matches one scene right away and keeps only the matching result (classes, scores,
matched indices, observed fractions), so memory does not grow with the masks.
"""

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from revealnet_core.classes import CLASS_NAMES
from revealnet_core.evaluation.metrics import (
    class_average_precision,
    class_pr_curves,
    DEFAULT_OBSERVED_FRACTION_EDGES,
    match_scene,
    split_by_observed_fraction,
    TaskMatches,
    TASKS,
)
from revealnet_core.geometry.grid import Grid


@dataclass(frozen=True)
class EvaluationConfig:
    """How predictions are scored."""

    iou_threshold: float = 0.5  # a match needs IoU >= this (mAP@0.5)
    # Bins of the ground truth's observed fraction: [e0, e1), ..., [e_{n-1}, e_n].
    observed_fraction_edges: tuple[float, ...] = DEFAULT_OBSERVED_FRACTION_EDGES

    def __post_init__(self):
        if not 0.0 < self.iou_threshold <= 1.0:
            raise ValueError(f'iou_threshold must be in (0, 1], got {self.iou_threshold}')
        edges = self.observed_fraction_edges
        if len(edges) < 2 or any(b <= a for a, b in zip(edges[:-1], edges[1:])):
            raise ValueError(f'observed_fraction_edges must be increasing, got {edges}')


class EvaluationAccumulator:
    """
    Accumulates scenes, then computes the three tasks' per-class AP and mAP.

    Usage::

        acc = EvaluationAccumulator()
        for sample in samples:
            acc.add(predictor.predict(...), sample.objects, sample.grid)
        metrics = acc.compute()   # {'completion/mAP': 0.42, 'detection/chair': 0.61, ...}
    """

    def __init__(self, config: EvaluationConfig = EvaluationConfig()):
        self.config = config
        self._matches: dict[str, list[TaskMatches]] = {task: [] for task in TASKS}

    def reset(self) -> None:
        self._matches = {task: [] for task in TASKS}

    @property
    def num_scenes(self) -> int:
        return len(self._matches[TASKS[0]])

    def add(
        self, scene_predictions: Sequence, scene_gt: Sequence, grid: Grid
    ) -> dict[str, TaskMatches]:
        """
        Match one scene and keep the result.

        Args:
            scene_predictions: ``CompletedObject`` list of the scene.
            scene_gt: ``ObjectAnnotation`` list of the scene, masks in ``grid``.
            grid: the scene grid.

        Returns:
            The scene's matches per task.
        """
        matches = match_scene(scene_predictions, scene_gt, grid, self.config.iou_threshold)
        for task in TASKS:
            self._matches[task].append(matches[task])
        return matches

    def task_ap(self, task: str) -> dict[str, float]:
        """``{class_name: AP, ..., 'mAP': mean}`` of one task, values in [0, 1]."""
        return class_average_precision(self._task_matches(task))

    def pr_curves(self, task: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """``{class_name: (precision, recall)}`` of one task, for classes with ground truth."""
        return class_pr_curves(self._task_matches(task))

    def num_gt(self, task: str) -> dict[str, int]:
        """Ground-truth objects per class counted by one task."""
        matches = self._task_matches(task)
        gt_class = (
            np.concatenate([m.gt_class for m in matches]) if matches else np.zeros(0, np.int64)
        )
        return {name: int(np.sum(gt_class == c)) for c, name in enumerate(CLASS_NAMES)}

    def observed_fraction_split(self) -> dict[str, dict[str, float]]:
        """Completion AP per observed-fraction bin (see ``split_by_observed_fraction``)."""
        return split_by_observed_fraction(
            self._matches['completion'], self.config.observed_fraction_edges
        )

    def compute(self) -> dict[str, float]:
        """
        All metrics as one flat dictionary, values in [0, 1], nan for classes without ground truth.

        Keys: ``'<task>/<class_name>'`` and ``'<task>/mAP'`` for each task in
        ``('completion', 'detection', 'segmentation')``, and
        ``'completion_by_observed/<bin>/<class_name | mAP | num_gt>'``.
        """
        result = {}
        for task in TASKS:
            for key, value in self.task_ap(task).items():
                result[f'{task}/{key}'] = value
        for label, row in self.observed_fraction_split().items():
            for key, value in row.items():
                result[f'completion_by_observed/{label}/{key}'] = value
        return result

    def _task_matches(self, task: str) -> list[TaskMatches]:
        if task not in self._matches:
            raise ValueError(f'task must be one of {TASKS}, got {task!r}')
        return self._matches[task]
