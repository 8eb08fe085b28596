"""Checkpoints and the inference API (untrained network: plumbing, not quality)."""

import inspect
import math
import os

import numpy as np
import pytest
import torch

from revealnet_core.fusion.surface import observed_surface
from revealnet_core.geometry.grid import Grid
from revealnet_core.inference import (
    InferenceConfig,
    RevealNetPredictor,
    untrained_predictor,
)
from revealnet_core.model.anchors import DEFAULT_ANCHORS_VOX
from revealnet_core.model.checkpoint import (
    average_weights,
    export_weights,
    load_checkpoint,
    model_from_checkpoint,
    save_checkpoint,
)
from revealnet_core.model.config import get_config
from revealnet_core.model.detection_config import DetectionConfig
from revealnet_core.model.network_input import network_input
from revealnet_core.model.revealnet import build_model, RevealNet
from revealnet_core.objects import Keyframes
from revealnet_core.settings import settings_of


class _Evil:
    """An arbitrary pickled object: weights_only loading must refuse it."""


def _room(dims=(40, 32, 24)):
    tsdf = np.full(dims, 3.0, np.float32)
    tsdf[:, :, 1] = 0.0
    tsdf[:, :, 0] = -1.0
    tsdf[10:20, 8:16, 2:12] = 0.0
    known = np.ones(dims, bool)
    known[30:] = False
    return tsdf, known


def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    model = build_model(get_config('lite', use_proxy_loss=False), DEFAULT_ANCHORS_VOX)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    path = str(tmp_path / 'ckpt.pt')
    save_checkpoint(path, model, DEFAULT_ANCHORS_VOX, opt, step=17, train_config={'steps': 5})
    state = load_checkpoint(path)
    assert state['step'] == 17 and state['train_config'] == {'steps': 5}
    loaded, anchors = model_from_checkpoint(state)
    np.testing.assert_array_equal(anchors, DEFAULT_ANCHORS_VOX)
    assert loaded.config == model.config and loaded.config.use_proxy_loss is False
    for (n, a), (_, b) in zip(model.state_dict().items(), loaded.state_dict().items()):
        assert torch.equal(a, b), n
    small = str(tmp_path / 'weights.pt')
    export_weights(path, small)
    assert 'optimizer' not in load_checkpoint(small)
    assert os.path.getsize(small) < 25e6 and os.path.getsize(small) < os.path.getsize(path)


def test_average_weights_is_the_weighted_mean_and_keeps_the_last_training_state(tmp_path):
    torch.manual_seed(0)
    config = get_config('lite', use_proxy_loss=False)
    first = build_model(config, DEFAULT_ANCHORS_VOX)
    second = build_model(config, DEFAULT_ANCHORS_VOX)
    opt = torch.optim.Adam(second.parameters(), lr=1e-3)
    a, b = str(tmp_path / 'a.pt'), str(tmp_path / 'b.pt')
    save_checkpoint(a, first, DEFAULT_ANCHORS_VOX, step=10)
    save_checkpoint(b, second, DEFAULT_ANCHORS_VOX, opt, step=20)
    out = str(tmp_path / 'mean.pt')
    average_weights([a, b], out, [0.25, 0.75])
    state = load_checkpoint(out)
    assert state['step'] == 20 and 'optimizer' in state
    averaged, _ = model_from_checkpoint(state)
    wa, wb, wm = first.state_dict(), second.state_dict(), averaged.state_dict()
    floats = [n for n, t in wm.items() if t.is_floating_point()]
    assert floats and any(not torch.equal(wa[n], wb[n]) for n in floats)
    for name in floats:
        torch.testing.assert_close(wm[name], 0.25 * wa[name] + 0.75 * wb[name])
    with pytest.raises(ValueError, match='sum to 1'):
        average_weights([a, b], out, [0.5, 0.6])
    with pytest.raises(ValueError, match='at least two'):
        average_weights([a], out)
    other = build_model(get_config('lite', use_proxy_loss=True), DEFAULT_ANCHORS_VOX)
    c = str(tmp_path / 'other_config.pt')
    save_checkpoint(c, other, DEFAULT_ANCHORS_VOX)
    with pytest.raises(ValueError, match='other_config.pt: model configuration differs'):
        average_weights([c, b], out)


def test_bad_weights_files_name_the_path(tmp_path):
    missing = str(tmp_path / 'nope.pt')
    with pytest.raises(FileNotFoundError, match='nope.pt'):
        RevealNetPredictor(InferenceConfig(weights_path=missing))
    garbage = tmp_path / 'garbage.pt'
    garbage.write_bytes(b'not a zip file at all')
    with pytest.raises(ValueError, match='garbage.pt'):
        load_checkpoint(str(garbage))
    foreign = tmp_path / 'foreign.pt'
    torch.save({'state_dict': {'w': torch.zeros(2)}}, foreign)
    with pytest.raises(ValueError, match='foreign.pt is not a RevealNet checkpoint'):
        RevealNetPredictor(InferenceConfig(weights_path=str(foreign)))
    pickled = tmp_path / 'pickled.pt'
    torch.save({'format': 'revealnet-checkpoint', 'obj': _Evil()}, pickled)
    with pytest.raises(ValueError, match='pickled.pt'):
        load_checkpoint(str(pickled))
    truncated = tmp_path / 'truncated.pt'
    model = build_model(get_config('lite'), DEFAULT_ANCHORS_VOX)
    save_checkpoint(str(truncated), model, DEFAULT_ANCHORS_VOX)
    truncated.write_bytes(truncated.read_bytes()[:5000])
    with pytest.raises(ValueError, match='truncated.pt'):
        load_checkpoint(str(truncated))
    with torch.no_grad():
        next(model.parameters()).view(-1)[0] = float('nan')
    nan = tmp_path / 'nan.pt'
    save_checkpoint(str(nan), model, DEFAULT_ANCHORS_VOX)
    with pytest.raises(ValueError, match='nan.pt: non-finite weights'):
        RevealNetPredictor(InferenceConfig(weights_path=str(nan)))


@pytest.mark.slow
def test_predictor_from_checkpoint_equals_in_memory(tmp_path):
    pred = untrained_predictor(max_objects=4)
    path = str(tmp_path / 'w.pt')
    save_checkpoint(path, pred.model, pred.anchors_vox)
    loaded = RevealNetPredictor(
        InferenceConfig(
            weights_path=path, detection=DetectionConfig(score_threshold=0.0, max_objects=4)
        )
    )
    tsdf, known = _room()
    grid = Grid((0.0469 * 3, -0.0469 * 2, 0.0), 0.0469, tsdf.shape)
    a = pred.predict(tsdf, known, grid, None)
    b = loaded.predict(tsdf, known, grid, None)
    assert [o.summary() for o in a] == [o.summary() for o in b]


@pytest.mark.slow
def test_untrained_predictor_objects_are_consistent():
    pred = untrained_predictor(max_objects=5)
    again = untrained_predictor(max_objects=5)
    tsdf, known = _room()
    grid = Grid((0.0469 * 3, -0.0469 * 2, 0.0), 0.0469, tsdf.shape)
    objs = pred.predict(tsdf, known, grid, Keyframes.empty(120, 160))
    assert 0 < len(objs) <= 5
    assert [o.summary() for o in objs] == [
        o.summary() for o in again.predict(tsdf, known, grid, None)
    ]
    surface = observed_surface(tsdf, known)
    for i, o in enumerate(objs):
        assert o.id == i and 0 <= o.class_id < 8 and 0.0 <= o.score <= 1.0
        lo = np.round((o.origin_m - np.asarray(grid.origin_m)) / 0.0469).astype(int)
        hi = lo + np.asarray(o.occupancy.shape)
        assert (lo >= 0).all() and (hi <= np.asarray(tsdf.shape)).all()
        np.testing.assert_array_equal(
            o.observed, o.occupancy & surface[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
        )
        assert (o.box_min_m >= np.asarray(grid.origin_m) - 1e-9).all()
        assert (o.box_max_m <= grid.max_m + 1e-9).all()
    assert [o.score for o in objs] == sorted((o.score for o in objs), reverse=True)
    strict = untrained_predictor(score_threshold=0.99)
    assert strict.predict(tsdf, known, grid, None) == []


def test_predict_validates_inputs():
    pred = untrained_predictor()
    tsdf, known = _room()
    with pytest.raises(ValueError, match='grid dims'):
        pred.predict(tsdf, known, Grid((0.0, 0.0, 0.0), 0.0469, (1, 2, 3)), None)
    with pytest.raises(ValueError, match='voxel size'):
        pred.predict(tsdf, known, Grid((0.0, 0.0, 0.0), 0.1, tsdf.shape), None)
    with pytest.raises(ValueError, match='same'):
        network_input(tsdf, known[:-1])
    x = network_input(np.array([[[5.0, -0.5]]]), np.array([[[True, False]]]))
    np.testing.assert_array_equal(x, [[[[3.0, -3.0]]], [[[1.0, 0.0]]]])


def test_detect_defaults_are_the_predictors():
    # bench/model.py and every direct caller of detect time and test the predictor's path.
    default = inspect.signature(RevealNet.detect).parameters['config'].default
    assert default == InferenceConfig().detection == DetectionConfig()
    assert untrained_predictor(score_threshold=0.25, max_objects=3).config.detection == (
        DetectionConfig(score_threshold=0.25, max_objects=3)
    )


@pytest.mark.parametrize(
    'config_type, name, value',
    [
        (DetectionConfig, 'score_threshold', 1.5),
        (DetectionConfig, 'score_threshold', -0.1),
        (DetectionConfig, 'score_threshold', math.nan),
        (DetectionConfig, 'nms_iou', 1.01),
        (DetectionConfig, 'max_objects', 0),
        (DetectionConfig, 'max_objects', 1001),
        (DetectionConfig, 'mask_box_weight', 1.5),
        (DetectionConfig, 'mask_box_weight', -0.25),
        (InferenceConfig, 'max_views', 0),
        (InferenceConfig, 'augmentations', 3),
        (InferenceConfig, 'completion_passes', 0),
        (InferenceConfig, 'cluster_iou', 0.0),
        (InferenceConfig, 'cluster_iou', 1.5),
    ],
)
def test_out_of_range_settings_name_the_field(config_type, name, value):
    with pytest.raises(ValueError, match=f'^{name} must '):
        config_type(**{name: value})


def test_inference_settings_are_described():
    # The node exposes them as ROS parameters: each has a description, its default is valid.
    for config_type in (DetectionConfig, InferenceConfig):
        described = settings_of(config_type)
        assert described and all(meta.description.strip() for _, meta in described)
    names = {f.name for f, _ in settings_of(InferenceConfig)}
    assert names == {
        'weights_path',
        'device',
        'precision',
        'max_views',
        'augmentations',
        'completion',
        'completion_passes',
        'cluster_iou',
        'max_network_mb',
        'window_overlap_m',
    }
    assert {f.name for f, _ in settings_of(DetectionConfig)} == {
        'score_threshold',
        'nms_iou',
        'max_objects',
        'mask_box_weight',
        'mask_scoring',
        'recomplete',
    }
    with pytest.raises(TypeError, match='detection must be a DetectionConfig'):
        InferenceConfig(detection={'score_threshold': 0.1})
