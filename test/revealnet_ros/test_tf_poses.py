"""Camera poses from /tf + /tf_static: depth frames waiting for their transform (pure, no ROS)."""

from types import SimpleNamespace as NS

import numpy as np
import pytest

from msg_adapters.pose import transform_stamped_from_matrix
from msg_adapters.types import rosbags_types
from revealnet_core.geometry.tf_buffer import TFBuffer, TFBufferConfig
from revealnet_core.pipeline.stats import DROP_CAUSES, PipelineStats
from revealnet_core.settings import flat_settings
from revealnet_ros.frame_sync import FrameSynchronizer
from revealnet_ros.tf_poses import (
    compose_pose_with_extrinsic,
    PoseFrame,
    PoseFrameError,
    TFPoseConfig,
    TFPoseSource,
)

S = 1_000_000_000  # ns per second
T0 = 100 * S
# camera_link (x forward, z up) -> optical (z forward, x right, y down): rpy (-pi/2, 0, -pi/2)
Q_OPTICAL = (-0.5, 0.5, -0.5, 0.5)
Q_YAW_90 = (0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5))


def _ts(parent, child, stamp_ns, t=(0.0, 0.0, 0.0), q=(0.0, 0.0, 0.0, 1.0)):
    """A fake ``geometry_msgs/TransformStamped`` (``T_parent_child``)."""
    return NS(
        header=NS(stamp=NS(sec=stamp_ns // S, nanosec=stamp_ns % S), frame_id=parent),
        child_frame_id=child,
        transform=NS(
            translation=NS(x=t[0], y=t[1], z=t[2]),
            rotation=NS(x=q[0], y=q[1], z=q[2], w=q[3]),
        ),
    )


def _tf(*transforms):
    """A fake ``tf2_msgs/TFMessage``."""
    return NS(transforms=list(transforms))


def _static_camera(source, stamp_ns=0):
    """``base_link -> camera_link -> cam`` (the optical frame), on /tf_static."""
    return source.add_tf(
        _tf(
            _ts('base_link', 'camera_link', stamp_ns, (0.1, 0.0, 0.5)),
            _ts('camera_link', 'cam', stamp_ns, q=Q_OPTICAL),
        ),
        static=True,
    )


def _robot(stamp_ns, base_xy=(0.0, 2.0)):
    """``map -> odom`` (1 m along x, 90 deg yaw) and ``odom -> base_link`` at ``stamp_ns``."""
    return _tf(
        _ts('map', 'odom', stamp_ns, (1.0, 0.0, 0.0), Q_YAW_90),
        _ts('odom', 'base_link', stamp_ns, (base_xy[0], base_xy[1], 0.0)),
    )


# T_map_cam of the chain above, by hand: the optical z (forward) is the camera's x, the robot's x,
# odom's x, which the 90 deg yaw turns into map's y; optical x (right) is the robot's -y, map's x;
# optical y (down) is -z. The origin: (0.1, 0, 0.5) in base_link, (0.1, 2, 0.5) in odom, rotated
# to (-2, 0.1, 0.5) and shifted to (-1, 0.1, 0.5) in map.
T_MAP_CAM = np.array(
    [
        [1.0, 0.0, 0.0, -1.0],
        [0.0, 0.0, 1.0, 0.1],
        [0.0, -1.0, 0.0, 0.5],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


def _source(**config):
    return TFPoseSource(TFPoseConfig(**config), world_frame='map')


def test_static_extrinsics_and_the_dynamic_chain_give_the_hand_computed_pose():
    source = _source()
    assert _static_camera(source).errors == []
    assert source.add_tf(_robot(T0), static=False).ready == []
    update = source.add_depth(T0, 'cam', 'depth-0')
    assert update.dropped == [] and update.errors == []
    (frame,) = update.ready
    assert isinstance(frame, PoseFrame) and frame.stamp_ns == T0 and frame.item == 'depth-0'
    np.testing.assert_allclose(frame.T_world_cam, T_MAP_CAM, atol=1e-12)
    assert frame.T_world_cam.dtype == np.float64 and source.pending == 0
    # a point 1 m in front of the camera lies 1 m along map's y from the camera
    np.testing.assert_allclose(frame.T_world_cam @ [0, 0, 1, 1], [-1.0, 1.1, 0.5, 1.0])


def test_rosbags_messages_and_a_leading_slash_work_too():
    types = rosbags_types()
    T_odom_base = np.eye(4)
    T_odom_base[:3, 3] = (0.0, 2.0, 0.0)
    T_map_odom = np.eye(4)
    T_map_odom[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T_map_odom[:3, 3] = (1.0, 0.0, 0.0)
    source = _source()
    _static_camera(source)
    msg = types.new(
        'tf2_msgs/msg/TFMessage',
        transforms=[
            transform_stamped_from_matrix(T_map_odom, 'map', 'odom', T0, types),
            transform_stamped_from_matrix(T_odom_base, 'odom', 'base_link', T0, types),
        ],
    )
    assert source.add_tf(msg, static=False).errors == []
    (frame,) = source.add_depth(T0, '/cam', None).ready
    np.testing.assert_allclose(frame.T_world_cam, T_MAP_CAM, atol=1e-12)


def test_a_frame_before_its_tf_waits_and_gets_the_pose_at_its_stamp():
    source = _source()
    _static_camera(source)
    source.add_tf(_robot(T0, (0.0, 2.0)), static=False)
    t = T0 + 30_000_000  # within the extrapolation tolerance of the last tf: still waits
    update = source.add_depth(t, 'cam', 'd')
    assert update.ready == [] and update.dropped == [] and source.pending == 1
    update = source.add_tf(_robot(T0 + 60_000_000, (0.0, 2.6)), static=False)
    (frame,) = update.ready  # interpolated at its stamp, not the value held from T0
    assert frame.item == 'd' and source.pending == 0
    expected = T_MAP_CAM.copy()
    expected[0, 3] -= 0.3  # base_link 0.3 m further along odom's y = 0.3 m along map's -x
    np.testing.assert_allclose(frame.T_world_cam, expected, atol=1e-12)


def test_a_frame_whose_tf_never_comes_is_dropped_after_tf_wait_s_of_stream_time():
    source = _source(tf_wait_s=0.2)
    _static_camera(source)
    source.add_tf(_robot(T0), static=False)
    t = T0 + 500_000_000  # 0.5 s after the last tf: beyond the tolerance
    assert source.add_depth(t, 'cam', 'late').ready == []
    # stream time moves on with /tf of another robot: the frame waits up to t + 0.2 s
    other = _tf(_ts('world', 'drone', t + 200_000_000))
    assert source.add_tf(other, static=False).dropped == [] and source.pending == 1
    other = _tf(_ts('world', 'drone', t + 210_000_000))
    update = source.add_tf(other, static=False)
    (drop,) = update.dropped
    assert drop.cause == 'no_transform' and drop.item == 'late' and drop.stamp_ns == t
    assert "'map' <- 'cam'" in drop.text and 'within 0.2 s' in drop.text
    assert 'extrapolation' in drop.text and source.pending == 0
    # newer depth frames move the stream time too
    source.add_depth(t + S, 'cam', 'a')
    (drop,) = source.add_depth(t + S + 300_000_000, 'cam', 'b').dropped
    assert drop.item == 'a' and drop.cause == 'no_transform'
    assert [d.item for d in source.flush().dropped] == ['b']


def test_flush_looks_up_once_more_within_the_tolerance():
    source = _source()
    _static_camera(source)
    source.add_tf(_robot(T0), static=False)
    source.add_depth(T0 + 30_000_000, 'cam', 'near')
    source.add_depth(T0 + 200_000_000, 'cam', 'far')  # 'near' still waits: not expired
    update = source.flush()
    assert [f.item for f in update.ready] == ['near']  # the value of T0, 30 ms old
    np.testing.assert_allclose(update.ready[0].T_world_cam, T_MAP_CAM, atol=1e-12)
    (drop,) = update.dropped
    assert drop.item == 'far' and 'by the end of the stream' in drop.text


def test_a_nan_quaternion_is_refused_with_its_cause_and_nothing_is_fused_with_it():
    source = _source()
    _static_camera(source)
    source.add_tf(_robot(T0), static=False)
    source.add_depth(T0 + 50_000_000, 'cam', 'd')
    nan = (float('nan'), 0.0, 0.0, 1.0)
    bad = _tf(_ts('odom', 'base_link', T0 + 100_000_000, (0.0, 9.0, 0.0), nan))
    update = source.add_tf(bad, static=False)
    assert [e.cause for e in update.errors] == ['bad_transform']
    assert update.ready == [] and source.pending == 1  # still waiting, no pose from the bad one
    stats = PipelineStats()
    update.report(lambda cause, text, n: stats.dropped(cause, n))
    assert stats.snapshot().dropped['bad_transform'] == 1
    good = _robot(T0 + 100_000_000, (0.0, 3.0))
    (frame,) = source.add_tf(good, static=False).ready
    assert frame.T_world_cam[0, 3] == pytest.approx(-1.0 - 0.5)  # half way from y=2 to y=3


def test_a_loop_is_refused():
    source = _source()
    _static_camera(source)
    source.add_tf(_robot(T0), static=False)
    update = source.add_tf(_tf(_ts('cam', 'map', T0)), static=False)
    (err,) = update.errors
    assert err.cause == 'tf_loop' and 'loop' in str(err)
    texts = []
    update.report(lambda cause, text, n: texts.append((cause, text, n)))
    assert texts == [('bad_transform', f'tf transform refused (tf_loop): {err}', 1)]
    (frame,) = source.add_depth(T0, 'cam', 'd').ready  # the tree is unchanged
    np.testing.assert_allclose(frame.T_world_cam, T_MAP_CAM, atol=1e-12)


def test_a_time_jump_clears_dynamic_transforms_and_drops_the_waiting_frames():
    source = _source()
    _static_camera(source)
    source.add_tf(_robot(T0), static=False)
    source.add_depth(T0 + 100_000_000, 'cam', 'a')
    source.add_depth(T0 + 150_000_000, 'cam', 'b')
    update = source.add_tf(_robot(T0 - 5 * S), static=False)  # the bag looped
    assert update.time_jump and source.time_jumps == 1
    assert [(d.cause, d.item) for d in update.dropped] == [('time_jump', 'a'), ('time_jump', 'b')]
    assert 'jumped back' in update.dropped[0].text
    # /tf from before the jump is gone, /tf_static stays, the new tf is stored
    assert source.buffer.latest_common_time('map', 'base_link') == T0 - 5 * S
    assert source.buffer.can_transform('base_link', 'cam', 0)
    (frame,) = source.add_depth(T0 - 5 * S, 'cam', 'c').ready
    np.testing.assert_allclose(frame.T_world_cam, T_MAP_CAM, atol=1e-12)
    # a depth stamp jumping back restarts too
    source.add_depth(T0 - 5 * S + 100_000_000, 'cam', 'd')
    update = source.add_depth(T0 - 20 * S, 'cam', 'e')
    assert update.time_jump and [d.item for d in update.dropped] == ['d']
    assert source.pending == 1 and not source.buffer.can_transform('map', 'base_link', 0)


def test_a_depth_image_without_frame_id_is_dropped_with_a_clear_cause():
    source = _source()
    _static_camera(source)
    for frame_id in ('', '/', None):
        (drop,) = source.add_depth(T0, frame_id, 'd').dropped
        assert drop.cause == 'no_transform' and 'depth image has no frame_id' in drop.text
    assert source.pending == 0


def test_waiting_frames_are_bounded():
    source = _source(tf_max_pending=2)
    _static_camera(source)
    source.add_depth(T0, 'cam', 'a')
    source.add_depth(T0 + 10_000_000, 'cam', 'b')
    (drop,) = source.add_depth(T0 + 20_000_000, 'cam', 'c').dropped
    assert drop.cause == 'queue_full' and drop.item == 'a' and source.pending == 2


def test_every_drop_cause_is_a_session_cause():
    for cause in ('no_transform', 'bad_transform', 'queue_full', 'time_jump'):
        assert cause in DROP_CAUSES


def test_world_frame_none_picks_map_else_the_root_of_a_moving_tree():
    source = TFPoseSource(TFPoseConfig(), world_frame=None)
    _static_camera(source)
    source.add_tf(_robot(T0), static=False)
    (frame,) = source.add_depth(T0, 'cam', 'd').ready
    assert source.world_frame == 'map'
    np.testing.assert_allclose(frame.T_world_cam, T_MAP_CAM, atol=1e-12)

    source = TFPoseSource(TFPoseConfig(tf_wait_s=0.2), world_frame=None)
    _static_camera(source)
    assert source.add_depth(T0, 'cam', 'static only').ready == []
    odom = _tf(_ts('odom', 'base_link', T0, (0.0, 2.0, 0.0)))
    source.add_tf(odom, static=False)
    assert source.add_depth(T0, 'cam', 'odom').ready == []  # a 'map' may still come
    assert source.world_frame is None
    later = _tf(_ts('odom', 'base_link', T0 + 300_000_000, (0.0, 2.0, 0.0)))
    update = source.add_tf(later, static=False)
    assert source.world_frame == 'odom'
    assert sorted(f.item for f in update.ready) == ['odom', 'static only']
    expected = np.array([[0, 0, 1, 0.1], [-1, 0, 0, 2.0], [0, -1, 0, 0.5], [0, 0, 0, 1]])
    np.testing.assert_allclose(update.ready[0].T_world_cam, expected, atol=1e-12)

    source = TFPoseSource(TFPoseConfig(), world_frame=None)
    _static_camera(source)
    source.add_depth(T0, 'cam', 'd')
    (drop,) = source.flush().dropped  # a static tree has no world frame
    assert 'no moving transform' in drop.text and source.world_frame is None


def test_ready_frames_feed_the_synchronizer_which_pairs_colour_as_before():
    source = _source()
    sync = FrameSynchronizer()
    _static_camera(source)
    synced = sync.add_color(T0 + 5_000_000, 'rgb')
    for stamp in (T0, T0 + 100_000_000):
        source.add_tf(_robot(stamp), static=False)
    synced += source.add_depth(T0, 'cam', 'depth').to_synchronizer(sync)
    (frame,) = synced
    assert frame.color == 'rgb' and frame.depth == 'depth' and frame.pose_stamp_ns == T0
    np.testing.assert_allclose(frame.T_world_cam, T_MAP_CAM, atol=1e-12)


def test_a_pose_that_ends_a_colour_wait_hands_on_the_waiting_frame():
    # colour streamed, then stalls: depth frames wait color_timeout_s (0.2 s) of stream time;
    # the pose of a later frame moves stream time past it and completes the earlier frame
    source, sync = _source(), FrameSynchronizer()
    _static_camera(source)
    sync.add_color(T0 - S, 'old rgb')
    step = 100_000_000
    synced = []
    for k in range(5):
        stamp = T0 + k * step
        source.add_tf(_robot(stamp), static=False)
        synced += source.add_depth(stamp, 'cam', f'd{k}').to_synchronizer(sync)
    # d0 ends its wait at d3's pose (0.3 s > 0.2 s), d1 at d4's; d2..d4 still wait
    assert [f.depth for f in synced] == ['d0', 'd1'] and all(f.color is None for f in synced)
    assert sync.pending == 3 and not sync.drops


def test_config_settings_and_checks():
    names = [s.name for s in flat_settings(TFPoseConfig)]
    assert names == [
        'tf_wait_s',
        'tf_max_pending',
        'tf.cache_s',
        'tf.extrapolation_tolerance_s',
        'tf.time_jump_s',
        'tf.max_frames',
    ]
    assert TFPoseConfig().tf_wait_s == 0.2
    with pytest.raises(ValueError, match='tf_wait_s'):
        TFPoseConfig(tf_wait_s=-1.0)
    with pytest.raises(ValueError, match=r'tf_wait_s \(1.5\) must be below tf.time_jump_s'):
        TFPoseConfig(tf_wait_s=1.5, buffer=TFBufferConfig(time_jump_s=1.0))
    with pytest.raises(ValueError, match='world_frame'):
        TFPoseSource(world_frame='/')


def test_compose_pose_with_extrinsic():
    buffer = TFBuffer()
    buffer.set_transform('base_link', 'camera_link', 0, (0.1, 0.0, 0.5), (0, 0, 0, 1), True)
    buffer.set_transform('camera_link', 'cam', 0, (0, 0, 0), Q_OPTICAL, True)
    # map -> odom -> base_link of the tests above: yaw 90 deg, base_link at map (-1, 0)
    T_map_base = np.array([[0, -1, 0, -1.0], [1, 0, 0, 0.0], [0, 0, 1, 0.0], [0, 0, 0, 1.0]])
    composed = compose_pose_with_extrinsic(T_map_base, 'base_link', 'cam', buffer, T0)
    np.testing.assert_allclose(composed, T_MAP_CAM, atol=1e-12)
    # the pose is the depth frame's (same child, leading '/', PoseStamped without child): as is
    for child, depth in (('cam', 'cam'), ('/cam', 'cam'), ('', 'cam'), (None, 'cam'), ('b', '')):
        np.testing.assert_array_equal(
            compose_pose_with_extrinsic(T_MAP_CAM, child, depth, buffer), T_MAP_CAM
        )
    with pytest.raises(PoseFrameError, match=r"pose is of frame 'odom_link'.*'cam'") as info:
        compose_pose_with_extrinsic(T_MAP_CAM, 'odom_link', 'cam', buffer)
    assert info.value.cause == 'pose_frame_mismatch' and 'pose_frame_mismatch' in DROP_CAUSES
