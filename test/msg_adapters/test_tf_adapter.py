"""``tf2_msgs/TFMessage`` -> transform records and the TF buffer (fake and rosbags messages)."""

from types import SimpleNamespace as NS

import numpy as np

from msg_adapters.pose import transform_stamped_from_matrix
from msg_adapters.tf import feed, FeedResult, transform_from_stamped, transforms_from_tf_message
from msg_adapters.types import rosbags_types
from revealnet_core.geometry.tf_buffer import StampedTransform, TFBuffer


def _ts(parent, child, sec, nanosec, t=(0.0, 0.0, 0.0), q=(0.0, 0.0, 0.0, 1.0)):
    """A fake ``geometry_msgs/TransformStamped``."""
    return NS(
        header=NS(stamp=NS(sec=sec, nanosec=nanosec), frame_id=parent),
        child_frame_id=child,
        transform=NS(
            translation=NS(x=t[0], y=t[1], z=t[2]),
            rotation=NS(x=q[0], y=q[1], z=q[2], w=q[3]),
        ),
    )


def test_records_read_every_field():
    msg = NS(transforms=[_ts('/map', 'odom', 12, 345, (1, 2, 3), (0, 0, 0.6, 0.8))])
    (record,) = transforms_from_tf_message(msg)
    assert record == StampedTransform(
        '/map', 'odom', 12_000_000_345, (1.0, 2.0, 3.0), (0.0, 0.0, 0.6, 0.8)
    )
    assert transform_from_stamped(msg.transforms[0]) == record
    assert transforms_from_tf_message(NS(transforms=[])) == []


def test_feed_stores_the_good_and_reports_each_bad_one():
    buffer = TFBuffer()
    msg = NS(
        transforms=[
            _ts('map', 'odom', 1, 0, (1, 0, 0)),
            _ts('odom', 'base_link', 1, 0, (float('nan'), 0, 0)),
            _ts('odom', 'base_link', 1, 0, q=(0, 0, 0, 0)),
            _ts('odom', 'odom', 1, 0),
            _ts('odom', 'imu', 1, 0, ('oops', 0, 0)),
            _ts('/odom', '/base_link', 1, 500, (0, 2, 0)),
        ]
    )
    result = feed(buffer, msg, static=False)
    assert isinstance(result, FeedResult)
    assert result.stored == 2 and result.notices == []
    assert result.error_causes == ['bad_transform', 'bad_transform', 'bad_frame', 'bad_transform']
    assert all(str(e) for e in result.errors)
    np.testing.assert_allclose(buffer.lookup('map', 'base_link', 1_000_000_500)[:3, 3], [1, 2, 0])


def test_feed_static_holds_at_any_time_and_notices_are_reported():
    buffer = TFBuffer()
    feed(buffer, NS(transforms=[_ts('base_link', 'camera_link', 0, 0, (0, 0, 1))]), static=True)
    assert buffer.lookup('base_link', 'camera_link', 10**18)[2, 3] == 1
    feed(buffer, NS(transforms=[_ts('odom', 'base_link', 100, 0)]), static=False)
    result = feed(buffer, NS(transforms=[_ts('map', 'base_link', 100, 0)]), static=False)
    assert result.notices == ['reparent'] and result.stored == 1
    result = feed(buffer, NS(transforms=[_ts('map', 'base_link', 3, 0)]), static=False)
    assert result.notices == ['time_jump'] and result.errors == []


def test_rosbags_messages_through_cdr():
    types = rosbags_types()
    T_odom_base = np.eye(4)
    T_odom_base[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T_odom_base[:3, 3] = [1.0, 2.0, 0.0]
    T_base_cam = np.eye(4)
    T_base_cam[:3, 3] = [0.2, 0.0, 0.8]
    msg = types.new(
        'tf2_msgs/msg/TFMessage',
        transforms=[
            transform_stamped_from_matrix(T_odom_base, 'odom', 'base_link', 7_000_000_001, types),
            transform_stamped_from_matrix(T_base_cam, 'base_link', 'cam', 7_000_000_001, types),
        ],
    )
    store = types.typestore
    raw = store.serialize_cdr(msg, 'tf2_msgs/msg/TFMessage')
    decoded = store.deserialize_cdr(raw, 'tf2_msgs/msg/TFMessage')
    buffer = TFBuffer()
    result = feed(buffer, decoded, static=False)
    assert result.stored == 2 and result.errors == []
    np.testing.assert_allclose(
        buffer.lookup('odom', 'cam', 7_000_000_001), T_odom_base @ T_base_cam, atol=1e-12
    )
    assert transforms_from_tf_message(decoded)[0].stamp_ns == 7_000_000_001
