"""
Bad input never kills the node: every cause is dropped, counted in /diagnostics, logged once.

The node runs without usable weights (``weights_path`` does not exist): it still fuses, and
``~/complete`` answers success=False with the reason.
"""

import time

import numpy as np
import pytest

from msg_adapters import (
    camera_info_from_intrinsics,
    image_from_array,
    image_from_depth_m,
    pose_stamped_from_matrix,
)

pytestmark = pytest.mark.slow

STAMP0_NS = 2_000_000_000_000
STEP_NS = 100_000_000
MISSING_WEIGHTS = '/nonexistent/revealnet/lite.pt'


@pytest.fixture(scope='module')
def node(start_node, node_params):
    params = dict(
        node_params,
        untrained_model=False,
        **{'inference.weights_path': MISSING_WEIGHTS, 'tsdf.max_memory_mb': 12.0},
        warn_throttle_s=60.0,
        mesh_rate_hz=0.0,
    )
    process = start_node(params, name='bad_input')
    yield process
    process.stop()


class Stamps:
    """Increasing stamps: every published frame gets the next one."""

    def __init__(self):
        self.k = 0

    def next(self) -> int:
        self.k += 1
        return STAMP0_NS + self.k * STEP_NS


@pytest.fixture(scope='module')
def stamps():
    return Stamps()


def wait_cause(graph, cause: str, n: int = 1, kind: str = 'dropped'):
    return graph.wait_for_diagnostics(
        lambda v: int(v[f'{kind}_{cause}']) >= n, 20, f'{n} x {cause} in /diagnostics'
    )


def publish(graph, frame, stamp_ns, **kwargs):
    graph.publish_frame(frame, stamp_ns, **kwargs)


def test_missing_camera_info(node, graph, scene_frames, stamps):
    graph.wait_for_subscribers()
    publish(graph, scene_frames[0], stamps.next(), info_keys=())
    wait_cause(graph, 'missing_camera_info')


def test_fuses_good_frames(node, graph, scene_frames, stamps):
    for frame in scene_frames[:3]:
        publish(graph, frame, stamps.next())
    graph.wait_for_diagnostics(lambda v: int(v['frames_fused']) == 3, 30, '3 frames fused')


def test_model_unavailable_complete_answers_with_reason(node, graph):
    response, _ = graph.call('complete')
    assert not response.success
    assert 'model unavailable' in response.message and MISSING_WEIGHTS in response.message
    values = wait_cause(graph, 'model_unavailable', kind='refused')
    assert MISSING_WEIGHTS in values['model_error']


def test_bad_encodings_are_logged_once(node, graph, scene_frames, stamps):
    frame = scene_frames[0]
    for _ in range(3):
        t = stamps.next()
        bad = image_from_array(frame['color'], 'rgb8', 'camera', t)
        bad.encoding = 'yuv422'
        graph.publish('color', bad)
        bad_depth = image_from_depth_m(frame['depth_m'], '16UC1', 'camera', t)
        bad_depth.encoding = '8UC3'
        graph.publish('depth', bad_depth)
    wait_cause(graph, 'bad_encoding', 6)
    warnings = [line for line in node.log().splitlines() if 'bad_encoding:' in line]
    assert len(warnings) == 1, warnings  # throttled: once per cause and period


def test_image_sizes_that_do_not_fit_the_buffer_are_size_errors(node, graph, scene_frames, stamps):
    before = int(graph.diagnostics()['dropped_size_mismatch'])
    bad_depth = image_from_depth_m(scene_frames[0]['depth_m'], '16UC1', 'camera', stamps.next())
    bad_depth.height = bad_depth.height * 2  # the header claims twice the rows it carries
    graph.publish('depth', bad_depth)
    wait_cause(graph, 'size_mismatch', before + 1)


def test_all_invalid_depth(node, graph, scene_frames, stamps):
    frame = dict(scene_frames[1], depth_m=np.zeros_like(scene_frames[1]['depth_m']))
    publish(graph, frame, stamps.next())
    wait_cause(graph, 'invalid_depth')


def test_colour_of_another_size_fuses_depth_only(node, graph, scene_frames, stamps):
    before = int(graph.diagnostics()['frames_fused'])
    frame = dict(scene_frames[4], color=np.zeros((60, 80, 3), np.uint8))
    publish(graph, frame, stamps.next())
    wait_cause(graph, 'size_mismatch')
    graph.wait_for_diagnostics(
        lambda v: int(v['frames_fused']) == before + 1, 20, 'the depth fused without colour'
    )


def test_depth_camera_info_of_another_size(node, graph, scene_frames, stamps):
    t = stamps.next()
    graph.publish(
        'depth_info', camera_info_from_intrinsics(scene_frames[0]['K'], 80, 60, stamp_ns=t)
    )
    mismatches = int(graph.diagnostics()['dropped_size_mismatch'])
    time.sleep(0.5)  # let the camera info arrive before the frame
    publish(graph, scene_frames[2], t, info_keys=())
    wait_cause(graph, 'size_mismatch', mismatches + 1)
    # a correct depth camera info makes the next frame fuse again
    before = int(graph.diagnostics()['frames_fused'])
    publish(graph, scene_frames[3], stamps.next(), info_keys=('depth_info',))
    graph.wait_for_diagnostics(
        lambda v: int(v['frames_fused']) == before + 1, 20, 'fusing after a good depth/camera_info'
    )


def test_bad_camera_info(node, graph, scene_frames, stamps):
    info = camera_info_from_intrinsics(np.zeros((3, 3)), 160, 120, stamp_ns=stamps.next())
    graph.publish('color_info', info)
    wait_cause(graph, 'bad_camera_info')
    # a hostile size with distortion: refused before any undistortion map is allocated
    huge = camera_info_from_intrinsics(
        scene_frames[0]['K'],
        100_000,
        100_000,
        distortion=np.array([0.1, 0, 0, 0, 0]),
        stamp_ns=stamps.next(),
    )
    graph.publish('depth_info', huge)
    wait_cause(graph, 'bad_camera_info', 2)
    assert node.alive()


def test_nan_pose_and_wrong_frame(node, graph, scene_frames, stamps):
    T = scene_frames[0]['T_world_cam'].copy()
    nan_pose = pose_stamped_from_matrix(T, 'map', stamps.next())
    nan_pose.pose.position.x = float('nan')
    graph.publish('pose', nan_pose)
    wait_cause(graph, 'bad_pose')
    graph.publish('pose', pose_stamped_from_matrix(T, 'odom', stamps.next()))
    wait_cause(graph, 'pose_frame_mismatch')


def test_depth_without_a_pose_in_the_slop(node, graph, scene_frames, stamps):
    frame = scene_frames[5]
    t = stamps.next()
    graph.publish('depth', image_from_depth_m(frame['depth_m'], '16UC1', 'camera', t))
    graph.publish('color', image_from_array(frame['color'], 'rgb8', 'camera', t))
    # the only poses are 0.5 s before and after: the frame is dropped when the later one comes
    graph.publish('pose', pose_stamped_from_matrix(frame['T_world_cam'], 'map', t + 5 * STEP_NS))
    for _ in range(5):
        stamps.next()
    wait_cause(graph, 'no_pose')


def test_memory_cap_keeps_what_was_fused(node, graph, scene_frames, stamps):
    before = graph.diagnostics()
    far = dict(scene_frames[6], T_world_cam=scene_frames[6]['T_world_cam'].copy())
    far['T_world_cam'][:3, 3] += (60.0, 0.0, 0.0)  # the volume would span 60 m
    publish(graph, far, stamps.next())
    values = wait_cause(graph, 'memory_cap')
    assert values['volume_min_m'] == before['volume_min_m']
    assert values['volume_max_m'] == before['volume_max_m']
    assert float(values['volume_memory_mb']) <= 12.0


def test_a_future_stamp_is_a_clock_jump_not_the_end_of_fusion(node, graph, scene_frames, stamps):
    before = graph.diagnostics()
    publish(graph, scene_frames[2], stamps.next() + 1000 * 10**9)  # one frame 1000 s ahead
    graph.wait_for_diagnostics(
        lambda v: int(v['frames_fused']) > int(before['frames_fused']), 20, 'the future frame'
    )  # (its messages are not interleaved with the next frames' ones)
    for frame in scene_frames[3:5]:
        publish(graph, frame, stamps.next())  # back to normal: time jumped back
    values = graph.wait_for_diagnostics(
        lambda v: int(v['frames_fused']) >= int(before['frames_fused']) + 3,
        20,
        'frames fused after a future stamp',
    )
    assert int(values['time_jumps']) == int(before['time_jumps']) + 1
    assert int(values['dropped_no_pose']) == int(before['dropped_no_pose'])


def test_node_survived_everything(node, graph, scene_frames, stamps):
    before = int(graph.diagnostics()['frames_fused'])
    publish(graph, scene_frames[7], stamps.next())
    values = graph.wait_for_diagnostics(
        lambda v: int(v['frames_fused']) == before + 1, 20, 'a good frame fused at the end'
    )
    for cause in (
        'missing_camera_info',
        'bad_encoding',
        'invalid_depth',
        'size_mismatch',
        'bad_camera_info',
        'bad_pose',
        'pose_frame_mismatch',
        'no_pose',
        'memory_cap',
    ):
        assert int(values[f'dropped_{cause}']) >= 1, cause
    assert int(values['refused_model_unavailable']) >= 1
    assert node.alive()
    assert 'Traceback' not in node.log()
