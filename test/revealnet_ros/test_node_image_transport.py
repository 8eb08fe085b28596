"""The node's image transports: compressed colour and compressedDepth subscriptions, decoded."""

import time

import numpy as np
import pytest
from test_replay_formats import _rendered, K

from msg_adapters.camera_info import camera_info_from_intrinsics
from msg_adapters.compressed import compressed_depth_from_depth_m, compressed_from_rgb
from msg_adapters.pose import pose_stamped_from_matrix

pytestmark = pytest.mark.slow


def test_compressed_transports_subscribe_and_fuse(ros_env, monkeypatch):
    import rclpy
    from rclpy.parameter import Parameter

    from revealnet_ros.node import RevealNetNode

    for key, value in ros_env.items():
        monkeypatch.setenv(key, value)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = RevealNetNode(
        context=context,
        cli_args=['--ros-args', '-r', 'color/image:=/cam/color/image_raw'],
        parameter_overrides=[
            Parameter('untrained_model', value=True),
            Parameter('pose_source', value='topic'),
            Parameter('image_transport.color', value='compressed'),
            Parameter('image_transport.depth', value='compressed'),
        ],
    )
    try:
        topics = {s.topic_name: s.msg_type.__name__ for s in node.subscriptions}
        # image_transport's names, after the remapping of the base topic
        assert topics['/cam/color/image_raw/compressed'] == 'CompressedImage'
        assert topics['/depth/image/compressedDepth'] == 'CompressedImage'
        assert '/color/image' not in topics and '/depth/image' not in topics
        stamp, depth_m, rgb, T = _rendered()[0]
        height, width = depth_m.shape
        info = camera_info_from_intrinsics(K, width, height, frame_id='cam', stamp_ns=stamp)
        node._on_camera_info(info, 'color')
        node._on_pose(pose_stamped_from_matrix(T, 'map', stamp))
        node._on_color(compressed_from_rgb(rgb, 'jpeg', 'cam', stamp))
        node._on_depth(compressed_depth_from_depth_m(depth_m, '16UC1', 'cam', stamp))
        deadline = time.monotonic() + 20
        while node.session.frames_fused < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        snapshot = node.session.snapshot()
        assert snapshot.frames_fused == 1 and snapshot.frames_fused_without_color == 0
        assert not any(snapshot.dropped.values())
        # a compressedDepth shorter than its header is dropped and counted, the node goes on
        broken = compressed_depth_from_depth_m(depth_m, '16UC1', 'cam', stamp + 100_000_000)
        broken.data = bytes(broken.data)[:10]
        node._on_depth(broken)
        assert node.session.snapshot().dropped['bad_encoding'] == 1
        assert np.isfinite(node.session.volume.observed_grid().origin_m).all()
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
