"""Offline replay on small MCAP and sqlite3 bags written here with rosbags (no ROS graph)."""

import json
import os
import shutil

import numpy as np
import pytest
import trimesh

from msg_adapters.camera_info import camera_info_from_intrinsics
from msg_adapters.collision import ADD, object_id_of, operation_of, REMOVE
from msg_adapters.image import image_from_array, image_from_depth_m
from msg_adapters.objects import points_from_point_cloud
from msg_adapters.pose import pose_stamped_from_matrix, transform_stamped_from_matrix
from msg_adapters.types import rosbags_types
from revealnet_core.data.synthetic.trajectory import look_at
from revealnet_core.fusion import TSDFConfig
from revealnet_core.pipeline import SessionConfig
from revealnet_ros.bag_io import BagReadError, BagTopic, open_bag
from revealnet_ros.replay import OUTPUT_TOPICS, ReplayConfig, run_replay, select_topics

K = np.array([[40.0, 0, 31.5], [0, 40.0, 23.5], [0, 0, 1]])
H, W = 48, 64
FRAMES = 5


def _scene():
    return trimesh.util.concatenate(
        [
            trimesh.creation.box(
                extents=(0.6, 0.6, 0.6),
                transform=trimesh.transformations.translation_matrix([0, 0, 0.3]),
            ),
            trimesh.creation.box(extents=(1.4, 1.4, 0.02)),
        ]
    )


def _camera_pose(i, frames):
    """``T_map_cam`` of frame ``i`` of ``frames`` (an arc around the box); ``i`` may be a float."""
    angle = -0.6 + 1.2 * i / max(frames - 1, 1)
    return look_at(np.array([1.6 * np.cos(angle), 1.6 * np.sin(angle), 1.1]), [0, 0, 0.3])


def _matrix(t=(0.0, 0.0, 0.0), yaw=0.0):
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = t
    return T


# the camera on the robot: base_link -> camera_link (tilted 0.3 rad) -> cam, the optical frame
T_BASE_LINK = _matrix((0.05, 0.0, 0.3), 0.3)
T_LINK_CAM = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1.0]])
T_BASE_CAM = T_BASE_LINK @ T_LINK_CAM


def _map_odom(i):
    """The odometry drift: ``T_map_odom`` of frame ``i``."""
    return _matrix((0.02 * i, -0.01 * i, 0.0), 0.01 * i)


def _tf_message(types, transforms):
    return types.new(
        'tf2_msgs/msg/TFMessage',
        transforms=[
            transform_stamped_from_matrix(T, parent, child, stamp, types)
            for parent, child, stamp, T in transforms
        ],
    )


def _robot_tf(types, i, frames, stamp, world):
    """``[map -> odom,] odom -> base_link`` putting the camera at frame ``i``'s pose."""
    T_map_base = _camera_pose(i, frames) @ np.linalg.inv(T_BASE_CAM)
    if world == 'odom':  # no localisation: odom is the world
        return _tf_message(types, [('odom', 'base_link', stamp, T_map_base)])
    T_odom_base = np.linalg.inv(_map_odom(i)) @ T_map_base
    return _tf_message(
        types,
        [('map', 'odom', stamp, _map_odom(i)), ('odom', 'base_link', stamp, T_odom_base)],
    )


def write_bag(
    path,
    storage='mcap',
    color='rgb8',
    depth='16UC1',
    pose='PoseStamped',
    frames=FRAMES,
    child='cam',
    static_tf=False,
    world='map',
    tf_until=None,
    bad_tf=False,
    pose_at=None,
):
    """
    A bag of ``frames`` rendered RGB-D frames around a box on a floor (poses in 'map').

    ``pose``: 'PoseStamped' / 'TransformStamped' (of ``child``: 'cam' is the depth frame,
    'base_link' the robot) on /camera/pose, or 'tf': no pose topic, /tf at 20 Hz (``world`` ->
    odom -> base_link; odom drifts against map) written after each depth image, /tf_static
    (base_link -> camera_link -> cam) at the start, also written with ``static_tf``. Frames from
    ``tf_until`` on get no /tf; ``bad_tf`` adds a /tf message with a NaN quaternion.
    ``pose_at(i)``: ``T_map_cam`` of frame ``i`` instead of the arc (pose topics only).
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    from revealnet_core.data.synthetic.render import render_depth

    types = rosbags_types()
    store = types.typestore
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    writer = Writer(path, version=9, storage_plugin=plugin)
    writer.open()
    tf_type = 'tf2_msgs/msg/TFMessage'
    topics = {
        'depth': ('/camera/depth/image', 'sensor_msgs/msg/Image'),
        'info': ('/camera/color/camera_info', 'sensor_msgs/msg/CameraInfo'),
    }
    if pose == 'tf':
        topics['tf'] = ('/tf', tf_type)
    else:
        topics['pose'] = ('/camera/pose', f'geometry_msgs/msg/{pose}')
    if pose == 'tf' or static_tf:
        topics['tf_static'] = ('/tf_static', tf_type)
    if color:
        topics['color'] = ('/camera/color/image', 'sensor_msgs/msg/Image')
    conns = {k: writer.add_connection(t, m, typestore=store) for k, (t, m) in topics.items()}

    def write(key, log_ns, msg):
        writer.write(conns[key], log_ns, store.serialize_cdr(msg, topics[key][1]))

    scene = _scene()
    t0 = 1_000_000_000
    if 'tf_static' in topics:
        extrinsics = [
            ('base_link', 'camera_link', t0, T_BASE_LINK),
            ('camera_link', 'cam', t0, T_LINK_CAM),
        ]
        write('tf_static', t0, _tf_message(types, extrinsics))
    for i in range(frames):
        T = _camera_pose(i, frames) if pose_at is None else pose_at(i)
        depth_m, face = render_depth(scene, K, T, H, W)
        rgb = np.where(face[..., None] >= 0, (face[..., None] * [37, 91, 53]) % 200 + 40, 0)
        rgb = rgb.astype(np.uint8)
        t = t0 + i * 100_000_000
        messages = [
            (
                'info',
                camera_info_from_intrinsics(K, W, H, frame_id='cam', stamp_ns=t, types=types),
            ),
        ]
        if pose == 'PoseStamped':
            messages.append(('pose', pose_stamped_from_matrix(T, 'map', t, types=types)))
        elif pose == 'TransformStamped':
            T_child = T if child == 'cam' else T @ np.linalg.inv(T_BASE_CAM)
            messages.append(
                ('pose', transform_stamped_from_matrix(T_child, 'map', child, t, types=types))
            )
        messages.append(('depth', image_from_depth_m(depth_m, depth, 'cam', t, types=types)))
        if color:
            pixels = rgb if color == 'rgb8' else rgb[..., ::-1]
            messages.append(('color', image_from_array(pixels, color, 'cam', t, types=types)))
        for key, msg in messages:
            write(key, t + 1000, msg)
        if pose != 'tf' or (tf_until is not None and i >= tf_until):
            continue
        # /tf after the images (they wait for it), and half way to the next frame
        write('tf', t + 2000, _robot_tf(types, i, frames, t, world))
        if i + 1 < (frames if tf_until is None else tf_until):
            write('tf', t + 50_002_000, _robot_tf(types, i + 0.5, frames, t + 50_000_000, world))
        if bad_tf and i == 1:
            nan = transform_stamped_from_matrix(np.eye(4), 'odom', 'base_link', t + 1, types)
            nan.transform.rotation.x = float('nan')
            write('tf', t + 3000, types.new(tf_type, transforms=[nan]))
    writer.close()
    return path


@pytest.fixture(scope='module')
def predictor():
    import torch

    torch.set_num_threads(2)
    from revealnet_core.inference import untrained_predictor

    return untrained_predictor(max_objects=2)


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp('bags')
    return {
        'mcap': write_bag(str(root / 'mcap_bag'), 'mcap'),
        'sqlite3': write_bag(
            str(root / 'sqlite_bag'),
            'sqlite3',
            color='bgr8',
            depth='32FC1',
            pose='TransformStamped',
        ),
    }


def _read_output_bag(path):
    from rosbags.rosbag2 import Reader

    store = rosbags_types().typestore
    out = {}
    with Reader(path) as reader:
        for connection, _, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                store.deserialize_cdr(raw, connection.msgtype)
            )
    return out


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
@pytest.mark.slow
def test_replay_writes_everything(storage, bags, predictor, tmp_path):
    out_dir = str(tmp_path / 'out')
    out_bag = str(tmp_path / 'out_bag') if storage == 'mcap' else None
    result = run_replay(
        bags[storage],
        out_dir,
        predictor,
        ReplayConfig(
            progress=False,
            session=SessionConfig(tsdf=TSDFConfig(max_depth_m=3.0)),
            out_bag=out_bag,
        ),
    )
    assert result.error is None
    counts = result.counts
    assert counts['frames fused'] == FRAMES and counts['frames fused without color'] == 0
    assert counts['messages read'] == 4 * FRAMES
    assert not [k for k in counts if k.startswith('dropped')]

    with open(os.path.join(out_dir, 'objects.json')) as f:
        summary = json.load(f)
    assert summary['frames']['frames fused'] == FRAMES
    assert summary['run']['topics'] == {
        'color': '/camera/color/image',
        'depth': '/camera/depth/image',
        'camera_info': '/camera/color/camera_info',
        'pose': '/camera/pose',
        'tf': None,
        'tf_static': None,
    }
    assert summary['run']['world_frame'] == 'map' and summary['run']['reader'] == 'rosbags'
    assert summary['run']['pose_source'] == 'topic'
    assert summary['volume']['frames_integrated'] == FRAMES
    assert summary['volume']['keyframes'] >= 2
    assert len(summary['objects']) == len(result.objects) >= 1
    for obj, entry in zip(result.objects, summary['objects']):
        assert entry['voxels'] == obj.num_voxels and entry['class'] == obj.class_name
        assert os.path.getsize(os.path.join(out_dir, entry['mesh'])) > 0
        with np.load(os.path.join(out_dir, entry['grid']), allow_pickle=False) as grid:
            np.testing.assert_array_equal(grid['occupancy'], obj.occupancy)
    scene = trimesh.load(os.path.join(out_dir, 'scene_mesh.ply'), process=False)
    lo, hi = scene.bounds
    assert hi[2] == pytest.approx(0.6, abs=0.07)  # the top of the box was fused
    assert lo[2] == pytest.approx(0.0, abs=0.07) and len(scene.faces) > 500
    assert os.path.getsize(os.path.join(out_dir, 'preview.png')) > 10000

    if out_bag:
        assert open_bag(out_bag).topics[0].name in {t for t, _ in OUTPUT_TOPICS.values()}
        topics = _read_output_bag(out_bag)
        markers = topics['/revealnet/objects/markers'][-1].markers
        assert markers[0].action == 3 and markers[0].ns == ''
        n_voxel_markers = sum(1 for m in markers if m.type == 6)
        assert n_voxel_markers == sum(o.num_voxels > 0 for o in result.objects)
        assert markers[1].header.frame_id == 'map'
        cloud = points_from_point_cloud(topics['/revealnet/objects/points'][-1])
        assert len(cloud) == sum(o.num_voxels for o in result.objects)
        assert sorted(set(cloud['instance'].tolist())) == sorted(
            o.id for o in result.objects if o.num_voxels
        )
        mesh_marker = topics['/revealnet/scene/mesh'][-1]
        assert mesh_marker.type == 11 and len(mesh_marker.points) == 3 * len(scene.faces)


@pytest.mark.slow
def test_depth_only_bag_and_live_completions(predictor, tmp_path):
    bag = write_bag(str(tmp_path / 'bag'), 'mcap', color=None, frames=4)
    out_bag = str(tmp_path / 'out_bag')
    result = run_replay(
        bag,
        str(tmp_path / 'out'),
        predictor,
        ReplayConfig(progress=False, complete_every=2, out_bag=out_bag),
    )
    assert result.counts['frames fused'] == 4
    assert result.counts['frames fused without color'] == 4
    run = result.summary['run']
    live = run['live_completions']
    assert [c['frames_fused'] for c in live] == [2, 4]
    assert live[0]['tiles'] > 0 and live[0]['added'] == live[0]['ids']  # everything is new
    # the final full completion runs after them: ids persist, objects.json has its ids
    assert [c['frames_fused'] for c in run['completions']] == [4]
    assert run['completions'][-1]['ids'] == [o['id'] for o in result.summary['objects']]
    for c in live + run['completions']:
        assert len(set(c['ids'])) == len(c['ids'])
    assert result.summary['volume']['keyframes'] == 0
    topics = _read_output_bag(out_bag)
    written = 1 + sum(c['tiles'] > 0 for c in live)  # the final + the live ones that changed
    assert len(topics['/revealnet/objects/markers']) == written
    assert len(topics['/revealnet/detections']) == written
    # ADD per object added / updated, REMOVE per id removed (the final completion's too)
    collision = topics.get('/collision_object', [])
    added = [object_id_of(m) for m in collision if operation_of(m) == ADD]
    removed = [object_id_of(m) for m in collision if operation_of(m) == REMOVE]
    assert len(added) >= sum(len(c['added']) + len(c['updated']) for c in live if c['tiles'])
    assert set(sum((c['removed'] for c in live), [])) <= set(removed)
    final_ids = {o['id'] for o in result.summary['objects']}
    assert final_ids <= set(added) and not final_ids & set(removed)  # ids are never reused
    assert len(topics['/revealnet/scene/mesh']) == 1


def _truncate_copy(bag, dst, fraction):
    shutil.copytree(bag, dst)
    storage = [f for f in os.listdir(dst) if f.endswith(('.mcap', '.db3'))][0]
    path = os.path.join(dst, storage)
    with open(path, 'r+b') as f:
        f.truncate(int(os.path.getsize(path) * fraction))
    return dst, path


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
@pytest.mark.slow
def test_truncated_bag_uses_the_frames_before_the_damage(storage, bags, predictor, tmp_path):
    bag, storage_file = _truncate_copy(bags[storage], str(tmp_path / 'bag'), 0.6)
    result = run_replay(bag, str(tmp_path / 'out'), predictor, ReplayConfig(progress=False))
    assert result.error is not None and storage_file in result.error
    read = result.counts['messages read']
    assert 0 < read < 4 * FRAMES and f'read {read} messages' in result.error
    assert 0 < result.counts['frames fused'] < FRAMES
    assert result.summary['run']['error'] == result.error
    assert result.summary['run']['reader'] in ('mcap scan', 'sqlite3 scan')
    assert os.path.exists(tmp_path / 'out' / 'objects.json')


@pytest.mark.slow
def test_bad_out_is_refused_before_the_bag_is_read(bags, predictor, tmp_path):
    a_file = tmp_path / 'results.txt'
    a_file.write_text('x')
    for out in (a_file, a_file / 'under'):
        with pytest.raises(ValueError, match='--out'):
            run_replay(bags['mcap'], str(out), predictor, ReplayConfig(progress=False))
    assert a_file.read_text() == 'x'
    foreign = tmp_path / 'home'
    foreign.mkdir()
    (foreign / 'thesis.tex').write_text('x')
    with pytest.raises(ValueError, match='thesis.tex.*choose a new or empty folder'):
        run_replay(bags['mcap'], str(foreign), predictor, ReplayConfig(progress=False))
    with pytest.raises(ValueError, match='--out-bag .* must not be inside --out'):
        config = ReplayConfig(progress=False, out_bag=str(tmp_path / 'out' / 'bag'))
        run_replay(bags['mcap'], str(tmp_path / 'out'), predictor, config)
    assert (foreign / 'thesis.tex').read_text() == 'x'


def test_cli_replay_truncated_and_garbage(bags, predictor, tmp_path, capsys):
    from revealnet_core.model.checkpoint import save_checkpoint
    from revealnet_ros.cli import main

    weights = str(tmp_path / 'w.pt')
    save_checkpoint(weights, predictor.model, predictor.anchors_vox)
    bag, storage_file = _truncate_copy(bags['mcap'], str(tmp_path / 'bag'), 0.5)
    os.remove(os.path.join(bag, 'metadata.yaml'))  # a recorder killed before writing it
    out = str(tmp_path / 'out')
    status = main(
        [
            'replay',
            bag,
            '--out',
            out,
            '--weights',
            weights,
            '--no-progress',
            '--score-threshold',
            '0.999',
        ]
    )
    captured = capsys.readouterr()
    assert status == 1
    assert storage_file in captured.err and 'before the damage' in captured.err
    with open(os.path.join(out, 'objects.json')) as f:
        summary = json.load(f)
    assert summary['frames']['frames fused'] >= 1
    assert summary['run']['error'] and summary['run']['reader'] == 'mcap scan'

    garbage = tmp_path / 'garbage'
    garbage.mkdir()
    (garbage / 'garbage.mcap').write_bytes(b'\x00' * 100)
    status = main(
        [
            'replay',
            str(garbage),
            '--out',
            str(tmp_path / 'out2'),
            '--weights',
            weights,
            '--no-progress',
        ]
    )
    assert status == 2
    assert 'garbage.mcap' in capsys.readouterr().err
    assert not os.path.exists(tmp_path / 'out2')


def test_open_bag_errors(tmp_path):
    with pytest.raises(BagReadError, match='no such bag'):
        open_bag(str(tmp_path / 'missing'))
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagReadError, match='no metadata.yaml and no .mcap'):
        open_bag(str(tmp_path / 'empty'))
    bad_db = tmp_path / 'bad.db3'
    bad_db.write_bytes(b'SQLite format 3\x00' + b'\xff' * 50)
    with pytest.raises(BagReadError, match='bad.db3'):
        open_bag(str(bad_db))


def _topics(*items):
    return [BagTopic(name, f'{kind}', 1) for name, kind in items]


IMG, INFO = 'sensor_msgs/msg/Image', 'sensor_msgs/msg/CameraInfo'
POSE = 'geometry_msgs/msg/PoseStamped'


def test_select_topics_rules():
    topics = _topics(
        ('/cam/color/image_raw', IMG),
        ('/cam/depth/image_rect', IMG),
        ('/cam/color/camera_info', INFO),
        ('/cam/depth/camera_info', INFO),
        ('/slam/pose', POSE),
        ('/odom', 'nav_msgs/msg/Odometry'),
    )
    roles = select_topics(topics)
    assert roles == {
        'color': '/cam/color/image_raw',
        'depth': '/cam/depth/image_rect',
        'camera_info': '/cam/depth/camera_info',
        'pose': '/slam/pose',
        'tf': None,
        'tf_static': None,
    }
    roles = select_topics(
        topics, ReplayConfig(pose_topic='/odom', camera_info_topic='/cam/color/camera_info')
    )
    assert roles['pose'] == '/odom' and roles['camera_info'] == '/cam/color/camera_info'
    # depth-only bag
    assert (
        select_topics(_topics(('/d/depth', IMG), ('/d/info', INFO), ('/p', POSE)))['color'] is None
    )


def test_select_topics_errors():
    two_depths = _topics(
        ('/a/depth/image', IMG), ('/b/depth/image', IMG), ('/info', INFO), ('/pose', POSE)
    )
    with pytest.raises(
        ValueError,
        match=r'ambiguous depth topic: candidates /a/depth/image '
        r'\(sensor_msgs/msg/Image\), /b/depth/image',
    ):
        select_topics(two_depths)
    assert (
        select_topics(two_depths, ReplayConfig(depth_topic='/b/depth/image'))['depth']
        == '/b/depth/image'
    )
    with pytest.raises(ValueError, match='--pose-topic /nope is not in the bag'):
        select_topics(two_depths, ReplayConfig(pose_topic='/nope'))
    with pytest.raises(ValueError, match='/info has type sensor_msgs/msg/CameraInfo'):
        select_topics(two_depths, ReplayConfig(depth_topic='/info'))
    with pytest.raises(ValueError, match='no pose topic in the bag'):
        select_topics(_topics(('/depth', IMG), ('/info', INFO)))
    with pytest.raises(ValueError, match='ambiguous color topic'):
        select_topics(
            _topics(
                ('/depth', IMG), ('/left', IMG), ('/right', IMG), ('/info', INFO), ('/pose', POSE)
            )
        )


def test_mcap_scan_refuses_absurd_lengths(tmp_path):
    import struct

    from revealnet_ros.bag_io import _mcap_records, BagReadError, MCAP_MAGIC

    huge = tmp_path / 'huge.mcap'
    huge.write_bytes(MCAP_MAGIC + bytes([0x01]) + struct.pack('<Q', 2**62) + b'\x00' * 16)
    with pytest.raises(BagReadError, match='huge.mcap: truncated inside record 0x01'):
        list(_mcap_records(str(huge)))
    # a compressed chunk claiming 2^62 uncompressed bytes
    body = struct.pack('<QQQI', 0, 0, 2**62, 0) + struct.pack('<I', 4) + b'zstd'
    body += struct.pack('<Q', 4) + b'\x00' * 4
    chunk = tmp_path / 'chunk.mcap'
    chunk.write_bytes(MCAP_MAGIC + bytes([0x06]) + struct.pack('<Q', len(body)) + body)
    with pytest.raises(BagReadError, match='chunk.mcap: chunk at byte 8 claims'):
        list(_mcap_records(str(chunk)))


def test_a_crashed_out_bag_does_not_block_the_next_run(bags, predictor, tmp_path):
    from revealnet_ros.replay_output import OutputBag

    out_bag = str(tmp_path / 'out_bag')
    crashed = OutputBag(out_bag)  # a run that dies before closing its output bag
    empty = crashed.types.new('visualization_msgs/msg/MarkerArray', markers=[])
    crashed.write('markers', 1, empty)
    assert not os.path.exists(out_bag)  # the path never holds a partial bag
    result = run_replay(
        bags['mcap'],
        str(tmp_path / 'out'),
        predictor,
        ReplayConfig(progress=False, out_bag=out_bag, max_frames=2),
    )
    assert result.error is None
    assert sorted(os.listdir(tmp_path)) == ['out', 'out_bag']  # the partial folder is gone
    assert open_bag(out_bag).topics


TF = 'tf2_msgs/msg/TFMessage'


def test_select_topics_with_tf():
    camera = (('/cam/depth/image', IMG), ('/cam/color/image', IMG), ('/cam/info', INFO))
    tf_only = _topics(*camera, ('/tf', TF), ('/tf_static', TF))
    roles = select_topics(tf_only)
    assert roles['pose'] is None and roles['tf'] == '/tf' and roles['tf_static'] == '/tf_static'
    assert select_topics(_topics(*camera, ('/tf_static', TF)))['tf'] is None
    with_pose = _topics(*camera, ('/tf', TF), ('/tf_static', TF), ('/slam/pose', POSE))
    assert select_topics(with_pose)['pose'] == '/slam/pose'  # auto: the pose topic wins
    assert select_topics(with_pose, ReplayConfig(pose_source='tf'))['pose'] is None
    with pytest.raises(ValueError, match='no pose topic in the bag'):
        select_topics(tf_only, ReplayConfig(pose_source='topic'))
    with pytest.raises(ValueError, match='--pose-source tf: no tf topic'):
        select_topics(_topics(*camera, ('/slam/pose', POSE)), ReplayConfig(pose_source='tf'))
    with pytest.raises(ValueError, match='--pose-topic /slam/pose with --pose-source tf'):
        select_topics(with_pose, ReplayConfig(pose_source='tf', pose_topic='/slam/pose'))
    with pytest.raises(ValueError, match='no pose topic in the bag .* and no tf topic'):
        select_topics(_topics(*camera))
    # namespaced robots, several trees
    robots = _topics(
        *camera, ('/a/tf', TF), ('/a/tf_static', TF), ('/b/tf', TF), ('/b/tf_static', TF)
    )
    with pytest.raises(ValueError, match='ambiguous tf static topic.*--tf-static-topic'):
        select_topics(robots)
    roles = select_topics(robots, ReplayConfig(tf_topic='/b/tf', tf_static_topic='/b/tf_static'))
    assert (roles['tf'], roles['tf_static']) == ('/b/tf', '/b/tf_static')
    with pytest.raises(ValueError, match='/cam/info has type sensor_msgs/msg/CameraInfo'):
        select_topics(tf_only, ReplayConfig(tf_topic='/cam/info'))
    with pytest.raises(ValueError, match='pose_source must be one of'):
        ReplayConfig(pose_source='odom')


def _same_volume(a, b):
    """Two TSDF volumes hold the same fused scene (float tolerance)."""
    grid = a.observed_grid()
    assert grid is not None and grid == b.observed_grid()
    crop_a, crop_b = a.extract(grid), b.extract(grid)
    assert crop_a.known.sum() > 1000
    np.testing.assert_array_equal(crop_a.known, crop_b.known)
    np.testing.assert_allclose(crop_a.tsdf_vox, crop_b.tsdf_vox, atol=1e-4)
    np.testing.assert_allclose(crop_a.weight, crop_b.weight, atol=1e-5)
    np.testing.assert_array_equal(crop_a.color, crop_b.color)


TSDF_3M = SessionConfig(tsdf=TSDFConfig(max_depth_m=3.0))


@pytest.mark.slow
def test_poses_from_tf_fuse_the_same_volume_as_pose_stamped(bags, predictor, tmp_path):
    def replay(bag, name):
        config = ReplayConfig(progress=False, session=TSDF_3M)
        return run_replay(bag, str(tmp_path / name), predictor, config)

    reference = replay(bags['mcap'], 'pose_stamped')
    tf_bag = write_bag(str(tmp_path / 'tf_bag'), pose='tf')
    result = replay(tf_bag, 'tf')
    counts = result.counts
    assert counts['frames fused'] == FRAMES and counts['frames fused without color'] == 0
    assert not [k for k in counts if k.startswith('dropped')]
    assert counts['tf messages'] == 2 * FRAMES - 1 and counts['tf_static messages'] == 1
    run = result.summary['run']
    assert run['pose_source'] == 'tf' and run['world_frame'] == 'map'
    assert run['topics']['pose'] is None
    assert (run['topics']['tf'], run['topics']['tf_static']) == ('/tf', '/tf_static')
    _same_volume(reference.volume, result.volume)

    # a topic pose of base_link is composed with the camera extrinsic from /tf_static
    base_bag = write_bag(
        str(tmp_path / 'base_bag'), pose='TransformStamped', child='base_link', static_tf=True
    )
    result = replay(base_bag, 'base_link')
    assert result.counts['frames fused'] == FRAMES
    assert result.summary['run']['pose_source'] == 'topic'
    _same_volume(reference.volume, result.volume)


@pytest.mark.slow
def test_tf_drops_are_counted_and_the_world_frame_is_the_root_without_map(predictor, tmp_path):
    bag = write_bag(
        str(tmp_path / 'bag'), pose='tf', world='odom', tf_until=FRAMES - 1, bad_tf=True
    )
    result = run_replay(bag, str(tmp_path / 'out'), predictor, ReplayConfig(progress=False))
    counts = result.counts
    assert counts['frames fused'] == FRAMES - 1
    assert counts['dropped: no_transform'] == 1 and counts['dropped: bad_transform'] == 1
    assert sum(v for k, v in counts.items() if k.startswith('dropped')) == 2
    assert result.summary['run']['world_frame'] == 'odom'
    assert result.summary['frames']['dropped: no_transform'] == 1


def test_a_topic_pose_of_another_frame_without_extrinsic_is_refused(predictor, tmp_path):
    bag = write_bag(str(tmp_path / 'bag'), pose='TransformStamped', child='base_link', frames=2)
    with pytest.raises(
        BagReadError, match="no frame could be fused.*'dropped: pose_frame_mismatch': 2"
    ):
        run_replay(bag, str(tmp_path / 'out'), predictor, ReplayConfig(progress=False))


def test_the_output_bag_holds_the_project_interfaces(tmp_path):
    from revealnet_ros.replay_output import OutputBag

    out = OutputBag(str(tmp_path / 'out_bag'))
    store = out.types.typestore
    for msgtype in ('vision_msgs/msg/Detection3DArray', 'moveit_msgs/msg/CollisionObject'):
        msg = out.types.new(msgtype)
        assert store.deserialize_cdr(store.serialize_cdr(msg, msgtype), msgtype) is not None
    out.write('markers', 1, out.types.new('visualization_msgs/msg/MarkerArray', markers=[]))
    out.close()
    assert open_bag(str(tmp_path / 'out_bag')).topics


def test_cli_pose_source_options():
    from revealnet_ros.cli import build_parser
    from revealnet_ros.replay_cli import config_from_args

    parser = build_parser(['replay'])
    config = config_from_args(parser.parse_args(['replay', 'bag', '--out', 'o']))
    assert config.pose_source == 'auto' and config.tf.tf_wait_s == 0.2
    args = parser.parse_args(
        'replay bag --out o --pose-source tf --tf-wait-s 0.5 --tf-topic /r/tf '
        '--tf-static-topic /r/tf_static --world-frame odom'.split()
    )
    config = config_from_args(args)
    assert config.pose_source == 'tf' and config.tf.tf_wait_s == 0.5
    assert (config.tf_topic, config.tf_static_topic) == ('/r/tf', '/r/tf_static')
    assert config.world_frame == 'odom'
    with pytest.raises(SystemExit):
        parser.parse_args(['replay', 'bag', '--out', 'o', '--pose-source', 'gps'])
