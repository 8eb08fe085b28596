"""The shared frame pipeline: validation, one drop cause per bad input, fusion, completion."""

import os

import numpy as np
import pytest

from revealnet_core.data.synthetic.trajectory import look_at
from revealnet_core.fusion import TSDFConfig
from revealnet_core.geometry.camera_model import CameraModel
from revealnet_core.inference import untrained_predictor
from revealnet_core.pipeline import (
    CompletionError,
    depth_camera,
    DROP_CAUSES,
    Frame,
    FrameRejected,
    FusionConfig,
    ScanSession,
    SessionConfig,
)

H, W = 24, 32
K = np.array([[28.0, 0, 15.5], [0, 28.0, 11.5], [0, 0, 1.0]])
CAMERA = CameraModel(K, np.zeros(5), 'plumb_bob', W, H)
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _frame(i: int = 0, **changes) -> Frame:
    """A frame looking at a wall 1.5 m away, moving sideways with ``i``."""
    eye = np.array([0.3 * i, 0.0, 1.2])
    T = look_at(eye, eye + np.array([0.0, 1.0, 0.0]))
    color = np.full((H, W, 3), (200, 40, 30), np.uint8)
    frame = Frame(
        stamp_ns=1_000_000_000 + i,
        depth_m=np.full((H, W), 1.5, np.float32),
        T_world_cam=T,
        camera=CAMERA,
        color_rgb=color,
    )
    for name, value in changes.items():
        setattr(frame, name, value)
    return frame


def _dropped(session: ScanSession) -> dict:
    return {cause: n for cause, n in session.snapshot().dropped.items() if n}


def test_good_frames_fuse_and_keep_keyframes():
    session = ScanSession()
    assert session.fuse(_frame(0)) and session.fuse(_frame(1))
    snapshot = session.snapshot()
    assert snapshot.frames_fused == 2 and snapshot.frames_fused_without_color == 0
    assert snapshot.keyframes == 2 and not _dropped(session)
    assert session.newest_stamp_ns == 1_000_000_001
    assert session.volume.observed_grid() is not None


@pytest.mark.parametrize(
    'changes, cause',
    [
        ({'camera': None}, 'missing_camera_info'),
        ({'camera': CameraModel(K, np.zeros(5), 'plumb_bob', W + 1, H)}, 'size_mismatch'),
        ({'depth_m': np.zeros((H, W), np.float32)}, 'invalid_depth'),
        ({'depth_m': np.full((H, W), np.nan, np.float32)}, 'invalid_depth'),
        ({'depth_m': np.full((H, W), 9.0, np.float32)}, 'invalid_depth'),  # beyond max depth
        ({'depth_m': np.ones((2, H, W), np.float32)}, 'size_mismatch'),
        ({'T_world_cam': np.diag([2.0, 1, 1, 1])}, 'bad_pose'),
        ({'T_world_cam': np.full((4, 4), np.nan)}, 'bad_pose'),
        ({'camera': CameraModel(K, np.ones(3), 'fisheye_unknown', W, H)}, 'fusion_error'),
    ],
)
def test_each_bad_frame_is_dropped_under_one_cause(changes, cause):
    session = ScanSession()
    assert session.fuse(_frame(0))
    assert not session.fuse(_frame(1, **changes))
    assert _dropped(session) == {cause: 1}
    assert cause in DROP_CAUSES
    assert session.frames_fused == 1  # what was fused is kept
    assert session.fuse(_frame(2))  # and the session keeps fusing


def test_colour_camera_fallback_and_unregistered_colour():
    session = ScanSession()
    assert session.fuse(_frame(0, camera=None, color_camera=CAMERA))  # registered depth
    small = CameraModel(K, np.zeros(5), 'plumb_bob', W // 2, H // 2)
    assert not session.fuse(_frame(1, camera=None, color_camera=small))
    assert _dropped(session) == {'missing_camera_info': 1}
    # colour of another size: the colour is dropped (once), the depth still fuses
    assert session.fuse(_frame(2, color_rgb=np.zeros((H // 2, W // 2, 3), np.uint8)))
    assert _dropped(session) == {'missing_camera_info': 1, 'size_mismatch': 1}
    assert session.snapshot().frames_fused_without_color == 1


def test_a_bad_frame_with_bad_colour_counts_once():
    session = ScanSession()
    small = np.zeros((H // 2, W // 2, 3), np.uint8)
    assert not session.fuse(_frame(0, depth_m=np.zeros((H, W), np.float32), color_rgb=small))
    assert _dropped(session) == {'invalid_depth': 1}


def test_depth_camera_choice():
    assert depth_camera((H, W), CAMERA, None) is CAMERA
    assert depth_camera((H, W), None, CAMERA) is CAMERA
    with pytest.raises(FrameRejected, match='no camera_info') as info:
        depth_camera((H, W), None, None)
    assert info.value.cause == 'missing_camera_info'


def test_memory_cap_drops_the_frame_and_keeps_the_volume():
    session = ScanSession(SessionConfig(tsdf=TSDFConfig(max_memory_mb=0.05)))
    assert not session.fuse(_frame(0))
    assert _dropped(session) == {'memory_cap': 1}
    assert session.frames_fused == 0


def test_stride_and_distortion_are_applied():
    strided = ScanSession(SessionConfig(fusion=FusionConfig(integrate_stride_px=2)))
    assert strided.fuse(_frame(0))
    full = ScanSession()
    assert full.fuse(_frame(0))
    grid = full.volume.observed_grid()
    a, b = full.volume.extract(grid), strided.volume.extract(grid)
    # a flat wall: the strided frame sees the same surface
    near = a.known & b.known & (np.abs(a.tsdf_vox) < 1)
    assert near.sum() > 20
    np.testing.assert_allclose(a.tsdf_vox[near], b.tsdf_vox[near], atol=0.2)
    distorted = CameraModel(K, np.array([0.05, 0.0, 0.0, 0.0, 0.0]), 'plumb_bob', W, H)
    session = ScanSession()
    assert session.fuse(_frame(0, camera=distorted)) and not _dropped(session)


@pytest.mark.slow
def test_complete_refuses_without_model_or_data_and_keeps_objects():
    session = ScanSession()
    with pytest.raises(CompletionError) as info:
        session.complete()
    assert info.value.cause == 'model_unavailable'
    session.predictor = untrained_predictor(score_threshold=0.0, max_objects=3)
    with pytest.raises(CompletionError, match='volume is empty') as info:
        session.complete()
    assert info.value.cause == 'empty_volume'
    # refused requests are counted apart from dropped inputs
    assert session.snapshot().refused == {'empty_volume': 1, 'model_unavailable': 1}
    assert not _dropped(session)
    for i in range(3):
        assert session.fuse(_frame(i))
    completion = session.complete()
    assert completion.frames_fused == 3 and completion.stamp_ns == 1_000_000_002
    assert session.objects is completion.objects and len(completion.objects) <= 3
    summary = completion.summary('map')
    assert summary['frame_id'] == 'map' and summary['frames_fused'] == 3
    # live settings apply at the next completion
    config = session.predictor.config
    session.set_inference_config(type(config)(augmentations=1, detection=config.detection))
    session.complete()
    assert session.predictor.config.augmentations == 1
    assert session.snapshot().completions == 2


def test_reset_save_and_resume(tmp_path):
    session = ScanSession()
    for i in range(2):
        session.fuse(_frame(i))
    path = str(tmp_path / 'vol' / 'volume.npz')
    assert session.save(path) == 2
    other = ScanSession()
    assert other.resume(path) == (2, 2)
    grid = session.volume.observed_grid()
    np.testing.assert_array_equal(
        other.volume.extract(grid).tsdf_vox, session.volume.extract(grid).tsdf_vox
    )
    session.reset()
    assert session.frames_fused == 0 and len(session.keyframe_store) == 0
    assert session.objects == [] and session.newest_stamp_ns is None
    with pytest.raises(Exception):  # noqa: B017 - any read error; the state is kept
        other.resume(str(tmp_path / 'missing.npz'))
    assert other.frames_fused == 2
    # a volume fused at another voxel size is refused, naming the file and both values
    coarse = ScanSession(SessionConfig(tsdf=TSDFConfig(voxel_size_m=0.2)))
    with pytest.raises(ValueError, match=r'volume.npz: .*voxel_size_m=0.0469.*0.2'):
        coarse.resume(path)
    # the resuming session's own caps apply to the resumed volume
    capped = ScanSession(SessionConfig(tsdf=TSDFConfig(max_memory_mb=100.0)))
    capped.resume(path)
    assert capped.volume.config.max_memory_mb == 100.0


def test_adapters_never_integrate_themselves():
    """The node and the replay hand frames to the session; neither fuses on its own."""
    for name in ('node.py', 'replay.py', 'replayer.py', 'frame_sources.py', 'demo.py'):
        with open(os.path.join(REPO, 'revealnet_ros', name)) as f:
            source = f.read()
        assert '.integrate(' not in source, name
        assert 'ScanSession' in source or name not in ('node.py', 'replayer.py'), name


def _far(distance_m: float) -> np.ndarray:
    T = _frame(0).T_world_cam.copy()
    T[0, 3] += distance_m
    return T


TINY_FOCAL = CameraModel(np.diag([1e-12, 1e-12, 1.0]), np.zeros(5), 'plumb_bob', W, H)


@pytest.mark.parametrize(
    'changes, alone',
    [
        ({'T_world_cam': _far(1e15)}, False),  # the box size overflows int64 voxel counts
        ({'T_world_cam': _far(1e18)}, False),  # lattice indices beyond int64
        ({'T_world_cam': _far(1e9)}, True),  # fine on its own, too far from the first frame
        ({'camera': TINY_FOCAL}, False),
    ],
)
@pytest.mark.parametrize('first', [False, True])
def test_an_outlier_frame_is_dropped_and_fusion_goes_on(changes, alone, first):
    session = ScanSession()
    if not first:  # else the outlier is the very first frame, on an empty volume
        assert session.fuse(_frame(0))
    if first and alone:
        assert session.fuse(_frame(1, **changes))
        return
    assert not session.fuse(_frame(1, **changes))
    assert _dropped(session) == {'memory_cap': 1}
    assert session.fuse(_frame(2)) and session.frames_fused == (1 if first else 2)


def test_object_ids_persist_across_completions_saves_and_restarts(tmp_path):
    session = ScanSession()
    session.predictor = untrained_predictor(score_threshold=0.0, max_objects=3)
    for i in range(3):
        session.fuse(_frame(i))
    first = session.complete()
    ids = [o.id for o in first.objects]
    assert ids and first.tracks.added == sorted(ids)
    second = session.complete()  # the same volume: the same objects keep their ids
    assert [o.id for o in second.objects] == ids
    assert second.tracks.added == [] and second.tracks.updated == sorted(ids)
    path = str(tmp_path / 'volume.npz')
    session.save(path)
    restarted = ScanSession()
    restarted.predictor = untrained_predictor(score_threshold=0.0, max_objects=3)
    restarted.resume(path)
    assert [o.id for o in restarted.complete().objects] == ids  # ids survive a restart
    assert restarted.reset() == sorted(ids)  # what the node removes from the planners
    assert restarted.reset() == []
    for i in range(3):
        restarted.fuse(_frame(i))
    assert min(o.id for o in restarted.complete().objects) > max(ids)  # never reused
    with open(path + '.tracks.json', 'w') as f:
        f.write('{"broken')
    warnings = []
    fresh = ScanSession(warn=warnings.append)
    assert fresh.resume(path) == (3, 3)  # the volume still loads; ids start over
    assert 'tracks.json' in warnings[0] and len(fresh.tracker) == 0


def test_depth_range_is_live():
    session = ScanSession()
    session.set_depth_range(0.1, 1.0)  # the wall at 1.5 m is now out of range
    assert not session.fuse(_frame(0))
    assert _dropped(session) == {'invalid_depth': 1}
    session.set_depth_range(0.1, 4.0)
    assert session.fuse(_frame(1)) and session.volume.config.max_depth_m == 4.0
