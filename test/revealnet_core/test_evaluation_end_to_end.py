"""``revealnet evaluate`` end to end: saved scenes, a small untrained checkpoint, its parser."""

import argparse
import json

import numpy as np
import pytest
import torch

from revealnet_core.classes import CLASS_NAMES
from revealnet_core.data.sample import ObjectAnnotation, save_sample, SceneSample
from revealnet_core.evaluation import evaluate_cli
from revealnet_core.geometry.grid import Grid
from revealnet_core.inference import InferenceConfig, RevealNetPredictor, untrained_predictor
from revealnet_core.model.checkpoint import save_checkpoint
from revealnet_core.model.detection_config import DetectionConfig
from revealnet_core.objects import Keyframes

pytestmark = pytest.mark.slow

VOXEL_M = 0.0469


def evaluate(argv: list[str]) -> int:
    """``revealnet evaluate ARGV`` through this subcommand's own parser and ``run``."""
    parser = argparse.ArgumentParser(prog='revealnet evaluate')
    evaluate_cli.add_arguments(parser)
    return evaluate_cli.run(parser.parse_args(argv))


def make_scene(name: str, seed: int) -> SceneSample:
    """A random TSDF on a lattice-aligned grid; its objects are added from predictions."""
    rng = np.random.default_rng(seed)
    grid = Grid((-8 * VOXEL_M, 4 * VOXEL_M, 0.0), VOXEL_M, (32, 32, 16))
    tsdf_vox = rng.uniform(-3, 3, grid.dims).astype(np.float32)
    known = rng.random(grid.dims) < 0.8
    return SceneSample(
        name=name,
        grid=grid,
        tsdf_vox=tsdf_vox,
        known=known,
        keyframes=Keyframes.empty(12, 16),
        objects=[],
    )


def annotation_from(obj, grid: Grid) -> ObjectAnnotation:
    """The ground truth that a predicted object matches exactly (IoU 1 in all three tasks)."""
    offset = np.round((obj.origin_m - np.asarray(grid.origin_m)) / VOXEL_M).astype(np.int64)
    return ObjectAnnotation(
        class_id=obj.class_id,
        box_m=np.concatenate([obj.box_min_m, obj.box_max_m]),
        offset_vox=offset,
        complete=obj.occupancy.copy(),
        observed=obj.observed.copy(),
        observed_fraction=obj.observed_fraction,
    )


@pytest.fixture(scope='module')
def setup(tmp_path_factory):
    torch.set_num_threads(2)
    root = tmp_path_factory.mktemp('eval_e2e')
    model = untrained_predictor(max_objects=4)
    weights = root / 'tiny.pt'
    save_checkpoint(str(weights), model.model, model.anchors_vox)
    # The predictor the CLI builds from the checkpoint; each scene's ground truth is its
    # top-scoring object, so every metric of that class must be 100 and the others '-'.
    predictor = RevealNetPredictor(
        InferenceConfig(
            weights_path=str(weights),
            detection=DetectionConfig(score_threshold=0.0, max_objects=4),
        )
    )
    scenes, first_classes = [], []
    for i in range(2):
        scene = make_scene(f'scene_{i}', i)
        predictions = predictor.predict(scene.tsdf_vox, scene.known, scene.grid, scene.keyframes)
        assert predictions and predictions[0].observed.any()
        scene.objects.append(annotation_from(predictions[0], scene.grid))
        first_classes.append(predictions[0].class_id)
        save_sample(str(root / 'data' / 'test' / f'{scene.name}.npz'), scene)
        scenes.append(scene)
    return root, scenes, weights, first_classes


def test_cli_end_to_end(setup, capsys):
    root, scenes, weights, first_classes = setup
    out = root / 'out'
    rc = evaluate(
        [
            '--data-root',
            str(root / 'data'),
            '--weights',
            str(weights),
            '--out',
            str(out),
            '--score-threshold',
            '0.0',
            '--max-objects',
            '4',
            '--no-progress',
        ]
    )
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    lines = captured.out.strip().splitlines()
    assert lines[-1] == 'completion_map50: 100.00'
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['num_scenes'] == 2
    assert metrics['completion_map50'] == 100.0
    result = metrics['results']['tiny']
    assert result['objects'] > 2
    for task in ('completion', 'detection', 'segmentation'):
        for c, name in enumerate(CLASS_NAMES):
            expected = 100.0 if c in first_classes else None
            assert result[task][name] == expected, (task, name)
        assert result[task]['mAP'] == 100.0
        assert sum(result['num_gt'][task].values()) == 2
    assert '### Semantic instance completion' in captured.out
    assert any(line.startswith('| tiny |') for line in lines)
    for name in ('pr_completion', 'pr_detection', 'pr_segmentation', 'observed_fraction'):
        assert (out / f'{name}.png').stat().st_size > 1000


def test_cli_corrupt_inputs_are_clear_errors(setup, tmp_path, capsys):
    root, _, weights, _ = setup
    bad_weights = tmp_path / 'bad.pt'
    bad_weights.write_bytes(b'not a checkpoint')
    assert (
        evaluate(
            [
                '--data-root',
                str(root / 'data'),
                '--weights',
                str(bad_weights),
                '--out',
                str(tmp_path / 'o1'),
                '--no-progress',
            ]
        )
        == 2
    )
    assert str(bad_weights) in capsys.readouterr().err

    (tmp_path / 'data').mkdir()
    bad_scene = tmp_path / 'data' / 'scene_9.npz'
    bad_scene.write_bytes(b'truncated')
    assert (
        evaluate(
            [
                '--data',
                str(tmp_path / 'data'),
                '--weights',
                str(weights),
                '--out',
                str(tmp_path / 'o2'),
                '--no-progress',
            ]
        )
        == 2
    )
    assert f'cannot read scene {bad_scene}' in capsys.readouterr().err
