"""Offline replay on small MCAP and sqlite3 bags written here with rosbags (no ROS graph)."""

import json
import os
import shutil

import numpy as np
import pytest
import trimesh

from msg_adapters.camera_info import camera_info_from_intrinsics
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


def write_bag(
    path, storage='mcap', color='rgb8', depth='16UC1', pose='PoseStamped', frames=FRAMES
):
    """A bag of ``frames`` rendered RGB-D frames around a box on a floor (poses in 'map')."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from revealnet_core.data.synthetic.render import render_depth

    types = rosbags_types()
    store = types.typestore
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    writer = Writer(path, version=9, storage_plugin=plugin)
    writer.open()
    pose_type = f'geometry_msgs/msg/{pose}'
    topics = {
        'depth': ('/camera/depth/image', 'sensor_msgs/msg/Image'),
        'info': ('/camera/color/camera_info', 'sensor_msgs/msg/CameraInfo'),
        'pose': ('/camera/pose', pose_type),
    }
    if color:
        topics['color'] = ('/camera/color/image', 'sensor_msgs/msg/Image')
    conns = {k: writer.add_connection(t, m, typestore=store) for k, (t, m) in topics.items()}
    scene = _scene()
    for i in range(frames):
        angle = -0.6 + 1.2 * i / max(frames - 1, 1)
        T = look_at(np.array([1.6 * np.cos(angle), 1.6 * np.sin(angle), 1.1]), [0, 0, 0.3])
        depth_m, face = render_depth(scene, K, T, H, W)
        rgb = np.where(face[..., None] >= 0, (face[..., None] * [37, 91, 53]) % 200 + 40, 0)
        rgb = rgb.astype(np.uint8)
        t = 1_000_000_000 + i * 100_000_000
        if pose == 'PoseStamped':
            pose_msg = pose_stamped_from_matrix(T, 'map', t, types=types)
        else:
            pose_msg = transform_stamped_from_matrix(T, 'map', 'camera', t, types=types)
        messages = [
            (
                'info',
                camera_info_from_intrinsics(K, W, H, frame_id='cam', stamp_ns=t, types=types),
            ),
            ('pose', pose_msg),
            ('depth', image_from_depth_m(depth_m, depth, 'cam', t, types=types)),
        ]
        if color:
            pixels = rgb if color == 'rgb8' else rgb[..., ::-1]
            messages.append(('color', image_from_array(pixels, color, 'cam', t, types=types)))
        for key, msg in messages:
            writer.write(conns[key], t + 1000, store.serialize_cdr(msg, topics[key][1]))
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
    }
    assert summary['run']['world_frame'] == 'map' and summary['run']['reader'] == 'rosbags'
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
def test_depth_only_bag_and_periodic_completion(predictor, tmp_path):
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
    completions = result.summary['run']['completions']
    assert [c['frames_fused'] for c in completions] == [2, 4]  # no duplicate at the end
    assert result.summary['volume']['keyframes'] == 0
    topics = _read_output_bag(out_bag)
    assert len(topics['/revealnet/objects/markers']) == 2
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
    from revealnet_ros.replay import _OutputBag

    out_bag = str(tmp_path / 'out_bag')
    crashed = _OutputBag(out_bag)  # a run that dies before closing its output bag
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
