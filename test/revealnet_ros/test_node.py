"""
The live node, end to end: a generated scene is published to a ``revealnet`` subprocess.

Checks ``~/complete`` (JSON summary vs the published markers and points), the mesh and the
diagnostics, services answering while frames are fused, ``~/save`` + restart resuming the
volume, ``~/reset``, and a clean SIGINT shutdown.
"""

import json
import threading
import time

import numpy as np
import pytest

from msg_adapters import MarkerConfig, points_from_point_cloud
from msg_adapters.objects import (
    CUBE_LIST,
    DELETEALL,
    marker_voxel_budget,
    points_from_marker,
    TRIANGLE_LIST,
)

pytestmark = pytest.mark.slow

STAMP0_NS = 1_000_000_000_000


@pytest.fixture(scope='module')
def volume_path(tmp_path_factory):
    return str(tmp_path_factory.mktemp('volume') / 'room.npz')


@pytest.fixture(scope='module')
def node(start_node, node_params, volume_path):
    process = start_node(dict(node_params, volume_path=volume_path), name='node')
    yield process
    process.stop()


@pytest.fixture(scope='module')
def fused(node, graph, scene_frames):
    """Publish the scene once; returns the number of frames the node fused."""
    graph.wait_for_subscribers()
    response, _ = graph.call('complete')  # before any frame: the empty-volume answer
    assert not response.success and 'empty' in response.message
    for i, frame in enumerate(scene_frames):
        graph.publish_frame(frame, STAMP0_NS + i * 100_000_000)
        time.sleep(0.03)
    n = len(scene_frames)
    values = graph.wait_for_diagnostics(
        lambda v: int(v['frames_fused']) >= n, 60, f'{n} frames fused'
    )
    return int(values['frames_fused']), values


def test_empty_volume_is_refused_and_counted(fused):
    _, values = fused
    assert int(values['refused_empty_volume']) == 1  # a refused request, not a dropped input
    assert int(values['requests_refused']) == 1


def test_all_frames_fused_without_drops(fused, scene_frames):
    frames, values = fused
    assert frames == len(scene_frames)
    assert int(values['depth_received']) == len(scene_frames)
    assert int(values['frames_dropped']) == 0
    assert float(values['fusion_latency_p95_ms']) > 0
    assert float(values['volume_memory_mb']) > 0
    vmin = np.array(values['volume_min_m'].split(), float)
    vmax = np.array(values['volume_max_m'].split(), float)
    # the observed region covers the objects on the floor (the floor is 3 x 3 m at z = 0)
    assert (vmin <= [-0.7, -0.5, 0.0]).all() and (vmax >= [0.8, 0.4, 0.8]).all()
    assert int(values['keyframes']) >= 2


def test_complete_summary_matches_markers_and_points(fused, graph):
    frames, _ = fused
    graph.clear('markers')
    graph.clear('points')
    response, _ = graph.call('complete', timeout_s=60)
    assert response.success, response.message
    summary = json.loads(response.message)
    assert summary['frames_fused'] == frames and summary['frame_id'] == 'map'
    assert summary['completion_s'] > 0  # its latency is measured by bench/node.py
    objects = summary['objects']
    assert len(objects) > 0  # the untrained network with threshold 0 reports objects

    markers = graph.wait_for(lambda: graph.messages('markers'), 10, 'markers')[-1].markers
    assert markers[0].action == DELETEALL
    voxel_markers = {m.id: m for m in markers if m.type == CUBE_LIST}
    cloud = graph.wait_for(lambda: graph.messages('points'), 10, 'points')[-1]
    assert cloud.header.frame_id == 'map'
    points = points_from_point_cloud(cloud)
    assert len(points) == sum(o['voxels'] for o in objects)
    budget = dict(
        zip(
            [o['id'] for o in objects],
            marker_voxel_budget([o['voxels'] for o in objects], MarkerConfig().max_marker_voxels),
        )
    )
    for obj in objects:
        mine = points[points['instance'] == obj['id']]
        assert len(mine) == obj['voxels']
        assert (mine['class'] == obj['class_id']).all()
        assert np.allclose(mine['score'], obj['score'], atol=1e-4)
        assert mine['observed'].mean() == pytest.approx(obj['observed_fraction'], abs=1e-3)
        xyz = np.stack([mine['x'], mine['y'], mine['z']], axis=1)
        pad = 0.0469
        assert (xyz >= np.array(obj['box_min_m']) - pad).all()
        assert (xyz <= np.array(obj['box_max_m']) + pad).all()
        # the voxel marker holds the object's voxel centres (evenly thinned beyond the cap)
        marker_xyz = points_from_marker(voxel_markers[obj['id']])
        assert len(marker_xyz) == budget[obj['id']]
        cloud_keys = {tuple(k) for k in np.round(xyz / 1e-3).astype(np.int64)}
        assert all(tuple(k) in cloud_keys for k in np.round(marker_xyz / 1e-3).astype(np.int64))
    labels = sorted(m.text.split() for m in markers if m.text)  # "<class> <score:.2f>"
    expected = sorted([o['class'], o['score']] for o in objects)
    assert [name for name, _ in labels] == [name for name, _ in expected]
    assert np.allclose([float(v) for _, v in labels], [v for _, v in expected], atol=0.006)


def _set_parameter(graph, name: str, value):
    """Set one node parameter through its set_parameters service; the SetParametersResult."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    client = graph.node.create_client(SetParameters, '/revealnet/set_parameters')
    try:
        assert client.wait_for_service(timeout_sec=10)
        request = SetParameters.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg()]
        )
        future = client.call_async(request)
        graph.wait_for(future.done, 10, f'set_parameters {name}')
        return future.result().results[0]
    finally:
        graph.node.destroy_client(client)


def test_parameters_read_only_ranges_and_live(fused, graph):
    refused = _set_parameter(graph, 'tsdf.voxel_size_m', 0.05)
    assert not refused.successful and 'read-only' in refused.reason.lower()
    out_of_range = _set_parameter(graph, 'inference.score_threshold', 1.5)
    assert not out_of_range.successful
    live = _set_parameter(graph, 'inference.max_objects', 1)
    assert live.successful, live.reason
    try:
        response, _ = graph.call('complete', timeout_s=60)
        assert response.success, response.message
        assert len(json.loads(response.message)['objects']) == 1  # applied at this completion
    finally:
        assert _set_parameter(graph, 'inference.max_objects', 8).successful
    # complete_rate_hz is live: periodic completions start and stop without a restart
    before = int(graph.diagnostics()['completions'])
    assert _set_parameter(graph, 'complete_rate_hz', 4.0).successful
    graph.wait_for_diagnostics(
        lambda v: int(v['completions']) >= before + 2, 30, 'periodic completions'
    )
    assert _set_parameter(graph, 'complete_rate_hz', 0.0).successful
    response, _ = graph.call('complete', timeout_s=60)  # queued after any periodic one
    assert response.success
    time.sleep(0.5)
    stopped = int(graph.diagnostics()['completions'])
    time.sleep(3.0)
    assert int(graph.diagnostics()['completions']) == stopped
    depth = _set_parameter(graph, 'tsdf.max_depth_m', 0.05)  # below min_depth_m
    assert not depth.successful and 'min_depth_m' in depth.reason
    assert _set_parameter(graph, 'tsdf.max_depth_m', 4.5).successful


def test_mesh_is_published(fused, graph):
    mesh = graph.wait_for(
        lambda: [m for m in graph.messages('mesh') if m.points], 10, 'a non-empty mesh'
    )[-1]
    assert mesh.type == TRIANGLE_LIST and mesh.header.frame_id == 'map'
    assert len(mesh.points) % 3 == 0 and len(mesh.points) > 300
    z = np.array([p.z for p in mesh.points])
    assert z.min() > -0.2 and z.max() < 1.0  # floor at 0, box top at 0.8 m


def test_services_answer_while_fusing(fused, graph, scene_frames):
    frames, _ = fused
    stop = threading.Event()

    def publish_loop():
        while not stop.is_set() and len(published) < 30:
            i = len(published)
            graph.publish_frame(
                scene_frames[i % len(scene_frames)], STAMP0_NS + (100 + i) * 100_000_000
            )
            published.append(i)
            time.sleep(0.02)

    published = []

    thread = threading.Thread(target=publish_loop)
    thread.start()
    try:
        for _ in range(5):  # answered while frames stream in (latency: bench/node.py)
            response, _ = graph.call('save')
            assert response.success, response.message
    finally:
        stop.set()
        thread.join()
    # every frame published meanwhile is fused (or, if fusion fell behind, counted as dropped)
    total = frames + len(published)
    graph.wait_for_diagnostics(
        lambda v: int(v['frames_fused']) + int(v['dropped_queue_full']) == total,
        30,
        f'{total} frames fused or dropped',
    )


def test_save_restart_resumes_and_reset(node, graph, start_node, node_params, volume_path, fused):
    for _ in range(5):  # frames of the previous test may still be in the fusion queue
        response, _ = graph.call('save')
        assert response.success and volume_path in response.message
        before, _ = graph.call('complete', timeout_s=60)
        assert before.success
        saved = json.loads(before.message)
        if f'saved {saved["frames_fused"]} frames' in response.message:
            break
    assert f'saved {saved["frames_fused"]} frames' in response.message
    diag = graph.diagnostics()
    assert node.stop() == 0
    log = node.log()
    assert 'Traceback' not in log and 'rror' not in log, log

    graph.clear('diagnostics')
    restarted = start_node(
        dict(
            node_params,
            volume_path=volume_path,
            complete_rate_hz=2.0,
            periodic_completion='full',
        ),
        name='restarted',
    )
    assert 'resumed from' in restarted.log()
    # complete_rate_hz: completions run and publish by themselves on the resumed volume
    graph.clear('markers')
    graph.wait_for_diagnostics(lambda v: int(v['completions']) >= 1, 30, 'a periodic completion')
    graph.wait_for(lambda: graph.messages('markers'), 10, 'markers of a periodic completion')
    after, _ = graph.call('complete', timeout_s=60)
    assert after.success, after.message
    resumed = json.loads(after.message)
    # the same volume and keyframes, hence the same objects from the same (seeded) network
    assert resumed['frames_fused'] == saved['frames_fused']
    assert [o['class'] for o in resumed['objects']] == [o['class'] for o in saved['objects']]
    assert [o['id'] for o in resumed['objects']] == [o['id'] for o in saved['objects']]
    for a, b in zip(resumed['objects'], saved['objects']):
        assert np.allclose(a['box_min_m'], b['box_min_m'], atol=1e-3)
        assert a['voxels'] == b['voxels']
    values = graph.wait_for_diagnostics(lambda v: True, 10)
    assert values['keyframes'] == diag['keyframes']
    assert values['volume_min_m'] == diag['volume_min_m']

    response, _ = graph.call('reset')
    assert response.success
    response, _ = graph.call('complete')
    assert not response.success and 'empty' in response.message
    assert restarted.stop() == 0
