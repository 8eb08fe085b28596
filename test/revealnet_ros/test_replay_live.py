"""
``revealnet replay --complete-every N``: live completions during the replay of a bag.

A stand-in predictor returns one object at a fixed place whenever the grid it runs on holds that
place, so the ids, tiles and written messages are exact; the network's own path is covered by
``test_replay.py::test_depth_only_bag_and_live_completions``.
"""

import logging

import numpy as np
import pytest
from test_replay import _camera_pose, _read_output_bag, write_bag

from msg_adapters.collision import ADD, operation_of
from revealnet_core.inference import InferenceConfig
from revealnet_core.objects import CompletedObject
from revealnet_ros.replay import ReplayConfig, run_replay

VOXEL = 0.04
CENTRE = np.array([0.05, 0.05, 0.3])  # the stand-in object's box centre (on the scene's box)


class _BoxPredictor:
    """One object centred at ``CENTRE`` (0.2 m cube) when the grid holds it; ``fail_first``
    calls raise. Records the dims of the grids it ran on."""

    def __init__(self, fail_first: int = 0):
        self.config = InferenceConfig()
        self.grids = []
        self.fail_first = fail_first

    def predict(self, tsdf_vox, known, grid, keyframes, keep=None):
        self.grids.append(tuple(grid.dims))
        if len(self.grids) <= self.fail_first:
            raise RuntimeError('out of memory')
        lo, hi = np.asarray(grid.origin_m), np.asarray(grid.max_m)
        if not ((CENTRE >= lo) & (CENTRE < hi)).all():
            return []
        occupancy = np.ones((5, 5, 5), bool)
        return [
            CompletedObject(
                id=0,
                class_id=1,
                score=0.9,
                box_min_m=CENTRE - 0.1,
                box_max_m=CENTRE + 0.1,
                origin_m=CENTRE - 0.1,
                voxel_size_m=VOXEL,
                occupancy=occupancy,
                observed=occupancy.copy(),
            )
        ]


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp('live_bags')
    still = _camera_pose(0, 5)
    return {
        'moving': write_bag(str(root / 'moving'), frames=5),
        'still': write_bag(str(root / 'still'), frames=4, pose_at=lambda i: still),
    }


def _replay(bag, tmp_path, predictor, **config):
    config = ReplayConfig(progress=False, voxel_size_m=VOXEL, **config)
    return run_replay(bag, str(tmp_path / 'out'), predictor, config)


def test_a_live_completion_every_n_frames_keeps_the_ids_of_the_final_one(bags, tmp_path):
    result = _replay(bags['moving'], tmp_path, _BoxPredictor(), complete_every=2)
    run = result.summary['run']
    live = run['live_completions']
    assert [c['frames_fused'] for c in live] == [2, 4]  # none at frame 5
    assert live[0]['tiles'] > 0 and len(live[0]['dims']) == 3
    (object_id,) = live[0]['added']
    assert live[0]['ids'] == [object_id] and live[0]['removed'] == []
    assert all(c['ids'] == [object_id] and c['removed'] == [] for c in live)
    assert [c['frames_fused'] for c in run['completions']] == [5]  # the final full one
    assert run['completions'][0]['ids'] == [object_id]
    assert [o['id'] for o in result.summary['objects']] == [object_id]


def test_nothing_changed_reruns_no_tile_and_writes_nothing(bags, tmp_path, caplog):
    caplog.set_level(logging.INFO, logger='revealnet.replay')
    predictor = _BoxPredictor()
    out_bag = str(tmp_path / 'out_bag')
    result = _replay(bags['still'], tmp_path, predictor, complete_every=2, out_bag=out_bag)
    first, again = result.summary['run']['live_completions']
    (object_id,) = first['added']
    # the same view fused again: no tile changed, the object and its id are kept
    assert again['tiles'] == 0 and again['dims'] is None
    assert again['ids'] == [object_id]
    assert again['added'] == again['updated'] == again['removed'] == []
    assert len(predictor.grids) == 2  # the first live completion and the final one
    assert [o['id'] for o in result.summary['objects']] == [object_id]
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith('live ')]
    assert lines[0].startswith(f'live completion 1 at frame 2: {first["tiles"]} tiles re-run on ')
    assert lines[0].endswith(f'objects 1 (added [{object_id}], updated [], removed [])')
    assert lines[1].startswith('live completion 2 at frame 4: nothing changed, 0 tiles re-run')
    assert len(lines) == 2
    # the bag holds the first live completion and the final one, not the unchanged one
    topics = _read_output_bag(out_bag)
    detections = topics['/revealnet/detections']
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in detections]
    assert stamps == [first['stamp_ns'], again['stamp_ns']]  # the newest fused frame's
    assert [len(m.markers) > 0 for m in topics['/revealnet/objects/markers']] == [True, True]
    collision = topics['/collision_object']
    assert [operation_of(m) for m in collision] == [ADD, ADD]  # added, then the final's update
    assert {m.id for m in collision} == {f'revealnet/{object_id}'}


def test_complete_every_0_runs_only_the_final_completion(bags, tmp_path, caplog):
    caplog.set_level(logging.INFO, logger='revealnet.replay')
    predictor = _BoxPredictor()
    result = _replay(bags['moving'], tmp_path, predictor)
    run = result.summary['run']
    assert 'live_completions' not in run
    assert [c['frames_fused'] for c in run['completions']] == [5]
    assert len(predictor.grids) == 1
    assert not [r for r in caplog.records if 'live completion' in r.getMessage()]


def test_a_failed_live_completion_is_reported_once_and_the_replay_goes_on(bags, tmp_path, caplog):
    caplog.set_level(logging.INFO, logger='revealnet.replay')
    result = _replay(bags['moving'], tmp_path, _BoxPredictor(fail_first=2), complete_every=2)
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len([w for w in warnings if 'live completion' in w]) == 1
    assert 'live completion at frame 2: completion failed: RuntimeError' in warnings[0]
    assert result.summary['run']['live_completions'] == []
    assert result.counts['frames fused'] == 5 and len(result.objects) == 1


def test_complete_every_option_and_validation():
    from revealnet_ros.cli import build_parser
    from revealnet_ros.replay_cli import config_from_args

    parser = build_parser(['replay'])
    assert config_from_args(parser.parse_args(['replay', 'b', '--out', 'o'])).complete_every == 0
    args = parser.parse_args(['replay', 'b', '--out', 'o', '--complete-every', '30'])
    assert config_from_args(args).complete_every == 30
    with pytest.raises(ValueError, match='complete_every must be in \\[0, inf\\], got -1'):
        config_from_args(parser.parse_args(['replay', 'b', '--out', 'o', '--complete-every=-1']))
    with pytest.raises(ValueError, match='complete_every'):
        ReplayConfig(complete_every=-2)
