"""FrameSynchronizer: pairing by timestamp, waiting rules, interpolation and drop reasons."""

import numpy as np
import pytest

from revealnet_ros.frame_sync import FrameSynchronizer, interpolate_pose, SyncConfig

MS = 1_000_000


def _pose(x, yaw=0.0):
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[0, 3] = x
    return T


def _sync(**kwargs):
    kwargs.setdefault('pose_timeout_s', 0.05)
    return FrameSynchronizer(SyncConfig(slop_s=0.01, **kwargs))


def test_in_order_pairs_color_and_exact_pose():
    sync = _sync()
    out = []
    for i in range(3):
        t = 100 * MS + i * 33 * MS
        out += sync.add_pose(t, _pose(i))
        out += sync.add_color(t + 2 * MS, f'c{i}')
        out += sync.add_depth(t, f'd{i}')
    out += sync.flush()
    assert [f.depth for f in out] == ['d0', 'd1', 'd2']
    assert [f.color for f in out] == ['c0', 'c1', 'c2']
    assert [f.color_stamp_ns - f.stamp_ns for f in out] == [2 * MS] * 3
    assert [f.T_world_cam[0, 3] for f in out] == [0, 1, 2]
    assert not sync.drops and sync.counts['emitted'] == 3


def test_depth_waits_for_color_then_pairs():
    sync = _sync()
    sync.add_color(0, 'c_early')  # colour stream is alive
    assert sync.add_pose(50 * MS, _pose(0)) == []
    assert sync.add_depth(50 * MS, 'd') == []  # colour for 50 ms not here yet: waits
    out = sync.add_color(53 * MS, 'c')
    assert len(out) == 1 and out[0].color == 'c' and out[0].depth == 'd'


def test_out_of_order_arrivals_and_a_lagging_pose_stream():
    sync = _sync(pose_timeout_s=0.1)
    sync.add_color(10 * MS, 'c_old')
    out = sync.add_depth(70 * MS, 'd70') + sync.add_depth(40 * MS, 'd40')
    out += sync.add_color(70 * MS, 'c70') + sync.add_color(41 * MS, 'c41')
    out += sync.add_pose(75 * MS, _pose(75)) + sync.add_pose(35 * MS, _pose(35))
    out += sync.flush()
    frames = {f.depth: f for f in out}
    assert set(frames) == {'d40', 'd70'}
    assert frames['d40'].color == 'c41' and frames['d70'].color == 'c70'
    # the pose at 75 came first: d40 waited for a pose before it, then took the nearest (35)
    assert frames['d40'].T_world_cam[0, 3] == 35 and frames['d40'].pose_stamp_ns == 35 * MS
    assert frames['d70'].T_world_cam[0, 3] == 75 and frames['d70'].pose_stamp_ns == 75 * MS
    assert [f.stamp_ns for f in out] == sorted(f.stamp_ns for f in out)


def test_interpolation_between_bracketing_poses():
    sync = _sync()
    sync.add_pose(0, _pose(0.0, 0.0))
    sync.add_pose(10 * MS, _pose(1.0, 0.2))
    out = sync.add_depth(2 * MS, 'd')
    assert len(out) == 1 and out[0].pose_interpolated and out[0].color is None
    expected = _pose(0.2, 0.04)
    np.testing.assert_allclose(out[0].T_world_cam, expected, atol=1e-9)
    np.testing.assert_allclose(
        interpolate_pose(_pose(0, 0), _pose(2, 1.0), 0.5), _pose(1, 0.5), atol=1e-9
    )


def test_nearest_pose_when_not_interpolating():
    sync = _sync(interpolate_poses=False)
    sync.add_pose(0, _pose(0.0))
    sync.add_pose(8 * MS, _pose(1.0))
    out = sync.add_depth(5 * MS, 'd')
    assert out[0].pose_stamp_ns == 8 * MS and not out[0].pose_interpolated


def test_missing_pose_is_dropped_once_the_stream_moves_on():
    sync = _sync()
    assert sync.add_depth(0, 'd0') == []  # might still get a pose
    assert sync.add_depth(33 * MS, 'd1') == []  # still within the pose timeout of 50 ms
    assert not sync.drops
    assert sync.add_depth(66 * MS, 'd2') == []  # stream time moved past 0 + 50 ms
    assert sync.drops['pose missing'] == 1 and sync.pending == 2
    assert sync.flush() == []
    assert sync.drops['pose missing'] == 3


def test_stale_pose_and_pose_gap():
    sync = _sync()
    sync.add_pose(0, _pose(0))
    assert sync.add_depth(100 * MS, 'late') == []
    sync.add_depth(200 * MS, 'later')  # moves stream time on
    assert sync.drops['pose too old'] == 1
    sync.add_pose(300 * MS, _pose(3))  # brackets 'later' but both far away
    assert sync.drops['pose gap'] == 1 and sync.pending == 0


def test_depth_only_when_color_never_arrives_or_is_newer():
    sync = _sync()
    sync.add_pose(0, _pose(0))
    out = sync.add_depth(0, 'd0')  # no colour ever: geometry only, at once
    assert len(out) == 1 and out[0].color is None
    sync.add_color(100 * MS, 'c100')
    sync.add_pose(60 * MS, _pose(6))
    out = sync.add_depth(60 * MS, 'd60')  # a newer colour exists: do not wait
    assert len(out) == 1 and out[0].color is None
    assert sync.counts['emitted without color'] == 2


def test_expect_color_waits_for_the_first_color():
    sync = _sync(expect_color=True)
    sync.add_pose(0, _pose(0))
    assert sync.add_depth(0, 'd0') == []  # colour expected though none came yet
    out = sync.add_color(1 * MS, 'c0')
    assert [(f.depth, f.color) for f in out] == [('d0', 'c0')]


def test_color_timeout_releases_a_frame_whose_color_is_lost():
    sync = _sync(color_timeout_s=0.05)
    sync.add_color(0, 'c0')
    for t in (0, 33, 66):
        sync.add_pose(t * MS, _pose(t))
    sync.add_color(0, 'c0b')
    out = sync.add_depth(33 * MS, 'd33')  # colour stream stalls at 0 ms
    assert out == []
    out = sync.add_depth(90 * MS, 'd90')  # 90 > 33 + 50: give up on colour for d33
    assert [f.depth for f in out] == ['d33'] and out[0].color is None


def test_overflow_keeps_the_newest():
    sync = FrameSynchronizer(SyncConfig(slop_s=0.01, max_pending=2))
    sync.add_color(0, 'c')  # colour alive, so depth frames wait
    sync.add_pose(0, _pose(0))
    for t in (1, 2, 3, 4):
        sync.add_depth(t * MS, f'd{t}')
    assert sync.drops['queue overflow'] == 2 and sync.pending == 2
    out = sync.add_color(3 * MS, 'c3') + sync.add_pose(9 * MS, _pose(9)) + sync.flush()
    assert sorted(f.depth for f in out) == ['d3', 'd4']


def test_bounded_pose_and_color_buffers():
    sync = FrameSynchronizer(SyncConfig(max_poses=3, max_colors=2))
    for t in range(10):
        sync.add_pose(t * MS, _pose(t))
        sync.add_color(t * MS, t)
    assert len(sync._poses) == 3 and [p[0] for p in sync._poses] == [7 * MS, 8 * MS, 9 * MS]
    assert [c[2] for c in sync._colors] == [8, 9]


def test_config_and_input_validation():
    with pytest.raises(ValueError, match='slop_s'):
        SyncConfig(slop_s=-1)
    with pytest.raises(ValueError, match='max_pending'):
        SyncConfig(max_pending=0)
    with pytest.raises(ValueError, match=r'\(4, 4\)'):
        FrameSynchronizer().add_pose(0, np.eye(3))
    T = np.eye(4)
    T[0, 0] = np.nan
    with pytest.raises(ValueError, match='finite'):
        FrameSynchronizer().add_pose(0, T)


def _stream(sync, t0_ns, n):
    """``n`` frames at 30 Hz from ``t0_ns``, their poses (5 ms either side) after the image."""
    out = []
    for i in range(n):
        t = t0_ns + i * 33 * MS
        out += sync.add_depth(t, f'd{t}')
        out += sync.add_pose(t + 5 * MS, _pose(i))
        out += sync.add_pose(t - 5 * MS, _pose(i))
    return out


def test_one_future_stamp_does_not_stop_pairing():
    sync = _sync(pose_timeout_s=0.1)
    out = _stream(sync, 1000 * MS, 5)
    out += sync.add_depth(10**6 * 10**9, 'rogue')  # one image stamped 11 days ahead
    out += _stream(sync, 1200 * MS, 10)  # back to the real clock: a jump back, pairing resumes
    out += sync.flush()
    fused = [f.depth for f in out]
    assert 'rogue' not in fused and len(fused) >= 13, (fused, sync.drops)
    assert sync.time_jumps == 1 and sync.drops['time jump'] >= 1
    assert sync.drops['pose missing'] == 0 and sync.drops['pose gap'] == 0


def test_a_bag_looped_back_keeps_pairing():
    sync = _sync(pose_timeout_s=0.1)
    out = _stream(sync, 300 * 10**9, 10)
    n_first = len(out)
    out += _stream(sync, 100 * 10**9, 10)  # looped back by 200 s
    out += sync.flush()
    assert n_first >= 8 and len(out) >= n_first + 9
    assert sync.time_jumps == 1
    assert not {k: v for k, v in sync.drops.items() if k != 'time jump'}


def test_time_jump_must_exceed_the_timeouts():
    with pytest.raises(ValueError, match='time_jump_s'):
        SyncConfig(time_jump_s=0.3, pose_timeout_s=0.5)
