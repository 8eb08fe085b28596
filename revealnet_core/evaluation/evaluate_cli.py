"""
``revealnet evaluate``: mAP@0.5 of one or more checkpoints on a split of generated scenes.

Runs the predictor on every scene (``*.npz`` written by ``revealnet generate``), matches its
objects to the ground truth and prints the paper's tables (per class, in percent): semantic
instance completion, 3D detection, semantic instance segmentation, a summary, and the completion
split by observed fraction. Under ``--out`` it writes ``metrics.json``, ``report.md``, the
precision-recall curves ``pr_<task>.png`` and ``observed_fraction.png`` (in ``<label>/``
subfolders when several checkpoints are compared). The last printed line is
``completion_map50: <percent>`` of the first checkpoint.
"""

import argparse
from collections import Counter
from dataclasses import replace
import json
import math
import os
import re
import sys
import time
from typing import Callable, Iterable, Mapping, Sequence

SHIPPED_LABEL = 'RevealNet (shipped)'

# The predictor's minimum score when evaluating: mAP integrates the whole precision-recall curve,
# so low-scoring detections are kept (the node, the replay tool and the demo report at
# DetectionConfig.score_threshold).
EVALUATION_SCORE_THRESHOLD = 0.05


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from revealnet_core.evaluation.accumulator import EvaluationConfig
    from revealnet_core.geometry.augmentation import AUGMENTATION_COUNTS
    from revealnet_core.inference import InferenceConfig
    from revealnet_core.model.detection_config import DetectionConfig
    from revealnet_core.model.precision import PRECISIONS
    from revealnet_core.settings import option_help

    parser.add_argument(
        '--data',
        default=None,
        metavar='DIR',
        help='folder of scene .npz files; overrides --split / --data-root',
    )
    parser.add_argument(
        '--split',
        default='test',
        choices=('train', 'val', 'test'),
        help='split to evaluate: DATA_ROOT/SPLIT (default: test)',
    )
    parser.add_argument(
        '--data-root',
        default='data',
        metavar='DIR',
        help='folder holding the split folders (default: data)',
    )
    parser.add_argument(
        '--weights',
        nargs='+',
        default=None,
        metavar='PATH',
        help='checkpoint(s), one table row each (default: the shipped weights)',
    )
    parser.add_argument(
        '--labels',
        nargs='+',
        default=None,
        metavar='NAME',
        help='table row names, one per checkpoint (default: file names)',
    )
    parser.add_argument('--device', help=option_help(InferenceConfig, 'device'))
    parser.add_argument(
        '--out',
        default=None,
        metavar='DIR',
        help='output folder (default: eval_out/<split or data folder name>)',
    )
    parser.add_argument(
        '--max-scenes',
        type=int,
        default=None,
        metavar='N',
        help='evaluate only the first N scenes (sorted by file name)',
    )
    parser.add_argument(
        '--score-threshold',
        type=float,
        help=option_help(DetectionConfig, 'score_threshold', EVALUATION_SCORE_THRESHOLD)
        + ': low, since mAP needs the whole precision-recall curve (the node reports at '
        f'{DetectionConfig().score_threshold:g})',
    )
    parser.add_argument(
        '--augmentations',
        type=int,
        choices=AUGMENTATION_COUNTS,
        help=option_help(InferenceConfig, 'augmentations'),
    )
    parser.add_argument(
        '--completion',
        choices=('per_pass', 'fused'),
        help=option_help(InferenceConfig, 'completion'),
    )
    parser.add_argument(
        '--completion-passes',
        type=int,
        metavar='N',
        help=option_help(InferenceConfig, 'completion_passes'),
    )
    parser.add_argument(
        '--precision', choices=PRECISIONS, help=option_help(InferenceConfig, 'precision')
    )
    parser.add_argument(
        '--max-objects',
        type=int,
        metavar='N',
        help=option_help(DetectionConfig, 'max_objects'),
    )
    parser.add_argument(
        '--iou-threshold',
        type=float,
        help=f'IoU needed for a match (default: {EvaluationConfig().iou_threshold:g})',
    )
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')


def find_scenes(data_dir: str, max_scenes: int | None = None) -> list[str]:
    """
    Sorted scene files ``*.npz`` of a split folder, the first ``max_scenes`` if given.

    Raises:
        FileNotFoundError: if the folder does not exist or holds no ``.npz`` file.
        ValueError: if ``max_scenes`` is not positive.
    """
    if max_scenes is not None and max_scenes <= 0:
        raise ValueError(f'max_scenes must be positive, got {max_scenes}')
    if not os.path.isdir(data_dir):
        raise FileNotFoundError(
            f'data folder not found: {data_dir} (write one with '
            f"'revealnet generate --split SPLIT --scenes N --out DIR', or pass --data)"
        )
    paths = sorted(
        os.path.join(data_dir, name) for name in os.listdir(data_dir) if name.endswith('.npz')
    )
    if not paths:
        raise FileNotFoundError(f'no scene .npz files in {data_dir}')
    return paths[:max_scenes] if max_scenes is not None else paths


def evaluate_predictors(
    predictors: Mapping[str, object],
    samples: Iterable,
    config=None,
    progress: bool = False,
    total: int | None = None,
) -> tuple[dict, dict]:
    """
    Run each predictor on each scene and accumulate its matches.

    Args:
        predictors: ``{label: predictor}``; a predictor has ``predict(tsdf_vox, known, grid,
            keyframes) -> list[CompletedObject]`` (``RevealNetPredictor``).
        samples: ``SceneSample``-like objects (``grid``, ``tsdf_vox``, ``known``, ``keyframes``,
            ``objects``), e.g. lazily loaded; each is visited once for all predictors.
        config: ``EvaluationConfig``.
        progress: show a tqdm bar on stderr.
        total: number of samples, for the bar.

    Returns:
        ``({label: EvaluationAccumulator}, {label: {'seconds_per_scene': s, 'objects': n}})``.
    """
    from tqdm import tqdm

    from revealnet_core.evaluation.accumulator import EvaluationAccumulator, EvaluationConfig

    config = config if config is not None else EvaluationConfig()
    if not predictors:
        raise ValueError('no predictor to evaluate')
    accumulators = {label: EvaluationAccumulator(config) for label in predictors}
    seconds = {label: 0.0 for label in predictors}
    objects = {label: 0 for label in predictors}
    bar = tqdm(
        samples, total=total, desc='evaluate', unit='scene', disable=not progress, file=sys.stderr
    )
    for sample in bar:
        for label, predictor in predictors.items():
            start = time.perf_counter()
            predictions = predictor.predict(
                sample.tsdf_vox, sample.known, sample.grid, sample.keyframes
            )
            seconds[label] += time.perf_counter() - start
            objects[label] += len(predictions)
            accumulators[label].add(predictions, sample.objects, sample.grid)
        first = next(iter(accumulators.values()))
        bar.set_postfix(
            objects=objects[next(iter(objects))], gt=sum(first.num_gt('completion').values())
        )
    bar.close()
    num_scenes = next(iter(accumulators.values())).num_scenes
    stats = {
        label: {
            'seconds_per_scene': seconds[label] / max(num_scenes, 1),
            'objects': objects[label],
        }
        for label in predictors
    }
    return accumulators, stats


def _slug(label: str) -> str:
    return re.sub(r'[^A-Za-z0-9_.-]+', '_', label).strip('_') or 'run'


def _json_value(value):
    """Percent with 4 decimals; nan -> None (valid JSON)."""
    return None if math.isnan(value) else round(100.0 * value, 4)


def _label_metrics(acc, stats: Mapping, weights: str | None) -> dict:
    from revealnet_core.evaluation.metrics import TASKS

    out = {'weights': weights, **stats}
    for task in TASKS:
        out[task] = {k: _json_value(v) for k, v in acc.task_ap(task).items()}
    out['completion_by_observed_fraction'] = {
        label: {k: (int(v) if k == 'num_gt' else _json_value(v)) for k, v in row.items()}
        for label, row in acc.observed_fraction_split().items()
    }
    out['num_gt'] = {task: acc.num_gt(task) for task in TASKS}
    return out


def write_report(
    accumulators: Mapping,
    stats: Mapping,
    out_dir: str,
    weights: Mapping[str, str | None] | None = None,
    data_dir: str = '',
    scans: Mapping[tuple[str, str], int] | None = None,
) -> str:
    """
    Write ``metrics.json``, ``report.md`` and the PNGs under ``out_dir``; return the report text.

    ``scans`` (``{(realism, ground_truth_frame): count}``, from ``_load_samples``) adds a line
    saying what scans the numbers are on: the same weights score very differently on clean and
    realistic scans, and on world- and map-frame ground truth.

    The text is the markdown tables followed by the line ``completion_map50: <percent>`` of the
    first label (``nan`` when there is no ground truth).
    """
    from revealnet_core.evaluation.metrics import TASKS
    from revealnet_core.evaluation.plots import plot_observed_fraction, plot_pr_curves
    from revealnet_core.evaluation.tables import (
        class_table,
        format_percent,
        observed_fraction_table,
        summary_table,
        TASK_TITLES,
    )

    os.makedirs(out_dir, exist_ok=True)
    labels = list(accumulators)
    first = accumulators[labels[0]]
    weights = weights or {}
    iou = first.config.iou_threshold
    lines = [
        f'## RevealNet evaluation: {first.num_scenes} scenes of {data_dir or "-"}, '
        f'mAP@{iou:g} (%)',
        '',
    ]
    if scans:
        lines += [f'Scans: {describe_scans(scans)}.', '']
    per_task = {
        task: {label: accumulators[label].task_ap(task) for label in labels} for task in TASKS
    }
    for task in TASKS:
        lines += [f'### {TASK_TITLES[task]}', '', class_table(per_task[task]), '']
    lines += [
        '### Summary (mean over classes with ground truth)',
        '',
        summary_table(
            {label: {task: per_task[task][label]['mAP'] for task in TASKS} for label in labels}
        ),
        '',
    ]
    for label in labels:
        lines += [
            f'### Semantic instance completion by observed fraction: {label}',
            '',
            observed_fraction_table(accumulators[label].observed_fraction_split()),
            '',
        ]

    metrics = {
        'data': data_dir,
        'num_scenes': first.num_scenes,
        'iou_threshold': iou,
        'scans': [
            {'realism': realism, 'ground_truth_frame': frame, 'count': n}
            for (realism, frame), n in sorted((scans or {}).items())
        ],
        'units': 'percent',
        'results': {},
    }
    for label in labels:
        acc = accumulators[label]
        folder = out_dir if len(labels) == 1 else os.path.join(out_dir, _slug(label))
        for task in TASKS:
            plot_pr_curves(
                acc.pr_curves(task),
                per_task[task][label],
                f'{TASK_TITLES[task]}: {label} (IoU {iou:g})',
                os.path.join(folder, f'pr_{task}.png'),
            )
        plot_observed_fraction(
            acc.observed_fraction_split(),
            f'Completion mAP@{iou:g} by observed fraction: {label}',
            os.path.join(folder, 'observed_fraction.png'),
        )
        metrics['results'][label] = _label_metrics(acc, stats.get(label, {}), weights.get(label))
    completion_map = per_task['completion'][labels[0]]['mAP']
    metrics['completion_map50'] = _json_value(completion_map)
    from revealnet_core.io.atomic import atomic_write

    with atomic_write(os.path.join(out_dir, 'metrics.json'), 'w') as f:
        json.dump(metrics, f, indent=2)
    final = 'completion_map50: ' + (
        'nan' if math.isnan(completion_map) else format_percent(completion_map)
    )
    text = '\n'.join(lines + [final])
    with atomic_write(os.path.join(out_dir, 'report.md'), 'w') as f:
        f.write(text + '\n')
    return text


def _default_labels(weights: Sequence[str | None]) -> list[str]:
    labels = []
    for path in weights:
        label = SHIPPED_LABEL if path is None else os.path.splitext(os.path.basename(path))[0]
        if label in labels and path is not None:
            label = f'{os.path.basename(os.path.dirname(os.path.abspath(path)))}/{label}'
        while label in labels:
            label += "'"
        labels.append(label)
    return labels


class SceneLoadError(RuntimeError):
    """A scene file could not be read (the message names it)."""


def _load_samples(paths: Sequence[str], load_fn: Callable, scans: Counter | None = None):
    """Load each scene; count ``(realism, ground_truth_frame)`` of each in ``scans``."""
    for path in paths:
        try:
            sample = load_fn(path)
        except (OSError, ValueError, KeyError, EOFError) as e:
            raise SceneLoadError(f'cannot read scene {path}: {e}') from e
        if scans is not None:
            scans[(sample.realism, sample.ground_truth_frame)] += 1
        yield sample


def describe_scans(scans: Mapping[tuple[str, str], int]) -> str:
    """``'40 realistic, ground truth in the map frame'``: what kind of scans were evaluated."""
    from revealnet_core.data.sample import describe_ground_truth

    parts = []
    for (realism, frame), n in sorted(scans.items()):
        where = describe_ground_truth(realism, frame)
        parts.append(f'{n} {realism}' + (f', {where}' if where else ''))
    return '; '.join(parts)


def run(args: argparse.Namespace) -> int:
    def fail(message: str) -> int:
        print(f'revealnet evaluate: {message}', file=sys.stderr)
        return 2

    data_dir = args.data if args.data is not None else os.path.join(args.data_root, args.split)
    try:
        paths = find_scenes(data_dir, args.max_scenes)
    except (FileNotFoundError, ValueError) as e:
        return fail(str(e))
    weights = list(args.weights) if args.weights else [None]
    for path in weights:
        if path is not None and not os.path.isfile(path):
            return fail(f'weights file not found: {path}')
    labels = list(args.labels) if args.labels else _default_labels(weights)
    if len(labels) != len(weights) or len(set(labels)) != len(labels):
        return fail(f'--labels needs {len(weights)} distinct names, got {labels}')
    out_dir = args.out or os.path.join('eval_out', os.path.basename(os.path.normpath(data_dir)))

    from revealnet_core.data.sample import load_sample
    from revealnet_core.evaluation.accumulator import EvaluationConfig
    from revealnet_core.inference import InferenceConfig, RevealNetPredictor
    from revealnet_core.settings import with_values

    score_threshold = args.score_threshold
    if score_threshold is None:
        score_threshold = EVALUATION_SCORE_THRESHOLD
    try:
        config = with_values(EvaluationConfig(), iou_threshold=args.iou_threshold)
        inference = InferenceConfig()
        detection = with_values(
            inference.detection, score_threshold=score_threshold, max_objects=args.max_objects
        )
        inference = with_values(
            inference,
            device=args.device,
            augmentations=args.augmentations,
            completion=args.completion,
            completion_passes=args.completion_passes,
            precision=args.precision,
            detection=detection,
        )
    except ValueError as e:
        return fail(str(e))
    predictors = {}
    for label, path in zip(labels, weights):
        try:
            predictors[label] = RevealNetPredictor(replace(inference, weights_path=path))
        except (OSError, ValueError, RuntimeError, KeyError) as e:
            return fail(f'cannot load weights {path or "(shipped default)"}: {e}')
    scans = Counter()
    try:
        accumulators, stats = evaluate_predictors(
            predictors,
            _load_samples(paths, load_sample, scans),
            config,
            progress=not args.no_progress,
            total=len(paths),
        )
    except SceneLoadError as e:
        return fail(str(e))
    text = write_report(
        accumulators,
        stats,
        out_dir,
        weights=dict(zip(labels, weights)),
        data_dir=data_dir,
        scans=scans,
    )
    print(f'wrote {os.path.join(out_dir, "metrics.json")} and the PR curves to {out_dir}')
    print(text)
    return 0
