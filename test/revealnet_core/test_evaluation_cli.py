"""``revealnet evaluate``: its core with a fixed predictor, the report files, the error paths."""

import argparse
import json
import math
import os
from types import SimpleNamespace

import numpy as np
import pytest

from revealnet_core.classes import CLASS_NAMES
from revealnet_core.data.sample import ObjectAnnotation
from revealnet_core.evaluation import evaluate_cli
from revealnet_core.evaluation.evaluate_cli import evaluate_predictors, find_scenes, write_report
from revealnet_core.geometry.grid import Grid
from revealnet_core.objects import CompletedObject, Keyframes
from revealnet_ros.cli import SUBCOMMANDS

VOXEL_M = 0.05
CHAIR = CLASS_NAMES.index('chair')
TABLE = CLASS_NAMES.index('table')


def evaluate(argv: list[str]) -> int:
    """``revealnet evaluate ARGV`` through this subcommand's own parser and ``run``."""
    parser = argparse.ArgumentParser(prog='revealnet evaluate')
    evaluate_cli.add_arguments(parser)
    return evaluate_cli.run(parser.parse_args(argv))


def scene(name, objects_vox, grid_origin_vox=(-4, 2, 0)):
    """A scene sample with cubes ``(class_id, corner_vox, size, fraction)`` in its grid."""
    grid = Grid(tuple(np.asarray(grid_origin_vox, np.float64) * VOXEL_M), VOXEL_M, (32, 32, 16))
    objects = []
    for class_id, corner, size, fraction in objects_vox:
        complete = np.ones((size,) * 3, bool)
        observed = complete.copy()
        observed[:, :, size // 2 :] = False
        lo = (np.asarray(grid_origin_vox) + np.asarray(corner)) * VOXEL_M
        objects.append(
            ObjectAnnotation(
                class_id,
                np.concatenate([lo, lo + size * VOXEL_M]),
                np.asarray(corner, np.int64),
                complete,
                observed,
                fraction,
            )
        )
    return SimpleNamespace(
        name=name,
        grid=grid,
        tsdf_vox=np.full(grid.dims, -3.0, np.float32),
        known=np.zeros(grid.dims, bool),
        keyframes=Keyframes.empty(12, 16),
        objects=objects,
    )


class OraclePredictor:
    """Returns the ground truth as predictions, keeping only the classes it is told to see."""

    def __init__(self, samples, classes):
        self._by_grid = {id(s.grid): s for s in samples}
        self.classes = set(classes)
        self.calls = 0

    def predict(self, tsdf_vox, known, grid, keyframes):
        self.calls += 1
        assert tsdf_vox.shape == grid.dims and len(keyframes) == 0
        out = []
        for i, obj in enumerate(self._by_grid[id(grid)].objects):
            if obj.class_id not in self.classes:
                continue
            origin_m = np.asarray(grid.origin_m) + obj.offset_vox * VOXEL_M
            out.append(
                CompletedObject(
                    i,
                    obj.class_id,
                    0.9 - 0.1 * i,
                    obj.box_m[:3],
                    obj.box_m[3:],
                    origin_m,
                    VOXEL_M,
                    obj.complete.copy(),
                    obj.observed.copy(),
                )
            )
        return out


def samples():
    return [
        scene('a', [(CHAIR, (1, 1, 1), 4, 0.5), (TABLE, (10, 10, 0), 6, 0.3)]),
        scene('b', [(CHAIR, (20, 3, 2), 3, 0.9)]),
    ]


def test_evaluate_predictors_and_report(tmp_path):
    data = samples()
    predictors = {
        'oracle': OraclePredictor(data, range(8)),
        'chairs only': OraclePredictor(data, [CHAIR]),
    }
    accumulators, stats = evaluate_predictors(predictors, iter(data), total=2)
    assert predictors['oracle'].calls == 2
    assert stats['oracle']['objects'] == 3 and stats['chairs only']['objects'] == 2
    assert accumulators['oracle'].task_ap('completion')['mAP'] == 1.0
    assert accumulators['chairs only'].task_ap('detection')['mAP'] == 0.5
    assert accumulators['chairs only'].task_ap('segmentation')['table'] == 0.0

    scans = {('realistic', 'map'): 1, ('clean', 'world'): 1}
    text = write_report(accumulators, stats, str(tmp_path), data_dir='data/test', scans=scans)
    lines = text.splitlines()
    assert lines[-1] == 'completion_map50: 100.00'
    assert 'Scans: 1 clean; 1 realistic, ground truth in the map frame.' in lines
    assert '| oracle | - | 100.00 | - | - | - | 100.00 | - | - | 100.00 |' in lines
    assert '| chairs only | - | 0.00 | - | - | - | 100.00 | - | - | 50.00 |' in lines
    assert '| chairs only | 50.00 | 50.00 | 50.00 |' in lines
    assert '| [0.25, 0.50) | 1 | - | 0.00 | - | - | - | - | - | - | 0.00 |' in lines

    metrics = json.loads((tmp_path / 'metrics.json').read_text())
    assert metrics['completion_map50'] == 100.0
    assert metrics['num_scenes'] == 2
    assert metrics['scans'] == [
        {'realism': 'clean', 'ground_truth_frame': 'world', 'count': 1},
        {'realism': 'realistic', 'ground_truth_frame': 'map', 'count': 1},
    ]
    chairs = metrics['results']['chairs only']
    assert chairs['detection']['mAP'] == 50.0
    assert chairs['detection']['display'] is None
    assert chairs['num_gt']['completion']['chair'] == 2
    assert chairs['completion_by_observed_fraction']['[0.75, 1.00]']['num_gt'] == 1
    for folder in ('oracle', 'chairs_only'):
        for name in ('pr_completion', 'pr_detection', 'pr_segmentation', 'observed_fraction'):
            with open(tmp_path / folder / f'{name}.png', 'rb') as f:
                assert f.read(8) == b'\x89PNG\r\n\x1a\n'
    assert (tmp_path / 'report.md').read_text().strip().endswith('completion_map50: 100.00')


def test_report_single_label_and_no_ground_truth(tmp_path):
    empty = [scene('empty', [])]
    accumulators, stats = evaluate_predictors({'x': OraclePredictor(empty, [])}, empty)
    text = write_report(accumulators, stats, str(tmp_path))
    assert text.splitlines()[-1] == 'completion_map50: nan'
    assert not any(line.startswith('Scans:') for line in text.splitlines())
    assert json.loads((tmp_path / 'metrics.json').read_text())['completion_map50'] is None
    assert (tmp_path / 'pr_completion.png').is_file()
    assert math.isnan(accumulators['x'].task_ap('detection')['mAP'])


def test_find_scenes(tmp_path):
    for name in ('scene_3.npz', 'scene_1.npz', 'notes.txt'):
        (tmp_path / name).write_bytes(b'')
    assert [os.path.basename(p) for p in find_scenes(str(tmp_path))] == [
        'scene_1.npz',
        'scene_3.npz',
    ]
    assert len(find_scenes(str(tmp_path), max_scenes=1)) == 1
    with pytest.raises(ValueError, match='max_scenes'):
        find_scenes(str(tmp_path), max_scenes=0)
    (tmp_path / 'empty').mkdir()
    with pytest.raises(FileNotFoundError, match='no scene'):
        find_scenes(str(tmp_path / 'empty'))
    with pytest.raises(FileNotFoundError, match='data folder not found'):
        find_scenes(str(tmp_path / 'missing'))


def test_cli_errors_name_the_path(tmp_path, capsys):
    missing = tmp_path / 'nowhere'
    assert evaluate(['--data', str(missing), '--no-progress']) == 2
    assert f'data folder not found: {missing}' in capsys.readouterr().err

    assert evaluate(['--data-root', str(tmp_path), '--split', 'val']) == 2
    assert os.path.join(str(tmp_path), 'val') in capsys.readouterr().err

    (tmp_path / 'test').mkdir()
    assert evaluate(['--data-root', str(tmp_path)]) == 2
    assert 'no scene .npz files' in capsys.readouterr().err

    (tmp_path / 'test' / 'scene_0.npz').write_bytes(b'not a zip')
    weights = tmp_path / 'missing.pt'
    assert evaluate(['--data-root', str(tmp_path), '--weights', str(weights)]) == 2
    assert f'weights file not found: {weights}' in capsys.readouterr().err

    (tmp_path / 'a.pt').write_bytes(b'')
    assert (
        evaluate(
            [
                '--data-root',
                str(tmp_path),
                '--weights',
                str(tmp_path / 'a.pt'),
                '--labels',
                'x',
                'y',
            ]
        )
        == 2
    )
    assert '--labels needs 1 distinct names' in capsys.readouterr().err


def test_registered_as_revealnet_evaluate():
    assert SUBCOMMANDS['evaluate'][0] == 'revealnet_core.evaluation.evaluate_cli'


def test_options_default_to_the_configs(tmp_path, capsys):
    from revealnet_core.evaluation.accumulator import EvaluationConfig
    from revealnet_core.inference import InferenceConfig

    parser = argparse.ArgumentParser(prog='revealnet evaluate')
    evaluate_cli.add_arguments(parser)
    args = parser.parse_args([])
    for name in ('device', 'augmentations', 'max_objects', 'score_threshold', 'iou_threshold'):
        assert getattr(args, name) is None, name  # None = the config's default
    text = ' '.join(parser.format_help().split())
    inference = InferenceConfig()
    assert f'(default: {inference.device})' in text
    assert f'(default: {inference.augmentations})' in text
    assert f'(default: {inference.detection.max_objects})' in text
    assert f'(default: {EvaluationConfig().iou_threshold:g})' in text
    assert f'(default: {evaluate_cli.EVALUATION_SCORE_THRESHOLD:g})' in text
    # A value out of a setting's range is an error naming the option's field.
    (tmp_path / 'test').mkdir()
    (tmp_path / 'test' / 'scene_0.npz').write_bytes(b'')
    assert evaluate(['--data-root', str(tmp_path), '--max-objects', '0']) == 2
    assert 'max_objects must be in [1, 1000], got 0' in capsys.readouterr().err
    assert evaluate(['--data-root', str(tmp_path), '--score-threshold', '2']) == 2
    assert 'score_threshold must be in [0, 1]' in capsys.readouterr().err
