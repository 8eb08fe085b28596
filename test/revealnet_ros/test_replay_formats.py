"""
Replay of what people record: compressed images, ROS 1 bags, ScanNet ``.sens`` scans and bags of
several cameras, through the same Replayer / ScanSession path as raw rosbag2 bags.

The fast tests run a frame source into a session without the network (``voxel_size_m`` given,
no predictor); the end-to-end runs of ``revealnet replay`` are ``slow``.
"""

import functools
import json
import os
import struct

import numpy as np
import pytest
from test_replay import _camera_pose, _same_volume, _scene, FRAMES, H, K, W

from msg_adapters.camera_info import camera_info_from_intrinsics
from msg_adapters.compressed import (
    compressed_depth_from_depth_m,
    compressed_from_rgb,
    compressed_png_from_depth_m,
)
from msg_adapters.image import image_from_array, image_from_depth_m
from msg_adapters.pose import pose_stamped_from_matrix, transform_stamped_from_matrix
from msg_adapters.types import rosbags_types
from revealnet_core.fusion import TSDFConfig
from revealnet_core.pipeline import SessionConfig
from revealnet_ros.bag_io import BagReadError, BagTopic, open_bag
from revealnet_ros.frame_sources import BagFrames, SensFrames
from revealnet_ros.replay import camera_namespace, ReplayConfig, Replayer, select_topics

SESSION = SessionConfig(tsdf=TSDFConfig(max_depth_m=3.0))
VOXEL_M = 0.0469
T0 = 1_000_000_000
IMAGE, COMPRESSED = 'sensor_msgs/msg/Image', 'sensor_msgs/msg/CompressedImage'
INFO, POSE = 'sensor_msgs/msg/CameraInfo', 'geometry_msgs/msg/PoseStamped'
TF = 'tf2_msgs/msg/TFMessage'
STATUS = 'my_msgs/msg/Status'  # a type no typestore knows
# tf2_msgs/TFMessage as a ROS 1 recorder stores it: the type, then each dependency after '='s
TF_MSGDEF = '\n'.join(
    [
        'geometry_msgs/TransformStamped[] transforms',
        '=' * 80,
        'MSG: geometry_msgs/TransformStamped',
        'Header header',
        'string child_frame_id',
        'Transform transform',
        '=' * 80,
        'MSG: std_msgs/Header',
        'uint32 seq',
        'time stamp',
        'string frame_id',
        '=' * 80,
        'MSG: geometry_msgs/Transform',
        'Vector3 translation',
        'Quaternion rotation',
        '=' * 80,
        'MSG: geometry_msgs/Vector3',
        'float64 x',
        'float64 y',
        'float64 z',
        '=' * 80,
        'MSG: geometry_msgs/Quaternion',
        'float64 x',
        'float64 y',
        'float64 z',
        'float64 w',
        '',
    ]
)


@functools.lru_cache(maxsize=1)
def _rendered():
    """``(stamp_ns, depth_m, rgb, T_map_cam)`` of each frame of test_replay's box scene."""
    from revealnet_core.data.synthetic.render import render_depth

    scene = _scene()
    frames = []
    for i in range(FRAMES):
        T = _camera_pose(i, FRAMES)
        depth_m, face = render_depth(scene, K, T, H, W)
        rgb = np.where(face[..., None] >= 0, (face[..., None] * [37, 91, 53]) % 200 + 40, 0)
        frames.append((T0 + i * 100_000_000, depth_m, rgb.astype(np.uint8), T))
    return tuple(frames)


def _frame_messages(types, i, color='raw', depth='raw', ns='/camera', pose='PoseStamped'):
    """``[(topic, msgtype, msg)]`` of frame ``i``; poses and images stamped alike."""
    stamp, depth_m, rgb, T = _rendered()[i]
    out = [
        (
            f'{ns}/color/camera_info',
            INFO,
            camera_info_from_intrinsics(K, W, H, frame_id='cam', stamp_ns=stamp, types=types),
        )
    ]
    if pose == 'PoseStamped':
        out.append((f'{ns}/pose', POSE, pose_stamped_from_matrix(T, 'map', stamp, types=types)))
    if depth == 'raw':
        msg = image_from_depth_m(depth_m, '16UC1', 'cam', stamp, types=types)
        out.append((f'{ns}/depth/image_raw', IMAGE, msg))
    elif depth == 'png':  # the compressed transport of a 16UC1 image
        msg = compressed_png_from_depth_m(depth_m, 'cam', stamp, types=types)
        out.append((f'{ns}/depth/image_raw/compressed', COMPRESSED, msg))
    else:  # compressedDepth of 16UC1 or 32FC1
        msg = compressed_depth_from_depth_m(depth_m, depth, 'cam', stamp, types=types)
        out.append((f'{ns}/depth/image_raw/compressedDepth', COMPRESSED, msg))
    if color == 'raw':
        msg = image_from_array(rgb, 'rgb8', 'cam', stamp, types=types)
        out.append((f'{ns}/color/image_raw', IMAGE, msg))
    elif color is not None:
        msg = compressed_from_rgb(rgb, color, 'cam', stamp, types=types)
        out.append((f'{ns}/color/image_raw/compressed', COMPRESSED, msg))
    if pose in ('tf', 'tfMessage'):  # after the images: they wait for it
        tf = transform_stamped_from_matrix(T, 'map', 'cam', stamp, types=types)
        out.append(('/tf', TF if pose == 'tf' else 'tf/msg/tfMessage', _tf(types, [tf])))
    return out


def _tf(types, transforms):
    return types.new(TF, transforms=transforms)


def _recording(frames=FRAMES, **kwargs):
    return [m for i in range(frames) for m in _frame_messages(rosbags_types(), i, **kwargs)]


def write_rosbag2(path, messages):
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = rosbags_types().typestore
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    connections = {}
    for n, (topic, msgtype, msg) in enumerate(messages):
        if topic not in connections:
            connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
        writer.write(connections[topic], T0 + n, store.serialize_cdr(msg, msgtype))
    writer.close()
    return str(path)


@functools.lru_cache(maxsize=1)
def _ros1_store():
    from rosbags.typesys import get_types_from_msg, get_typestore, Stores

    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(TF_MSGDEF, TF))
    store.register({'tf/msg/tfMessage': get_types_from_msg(TF_MSGDEF, TF)[TF]})
    store.register(get_types_from_msg('string text', STATUS))
    return store


def to_ros1(msg, msgtype=None):
    """A ROS 2 rosbags message as the ROS 1 type of that name (fields matched by name; ROS 1's
    extra ``header.seq`` is 0, CameraInfo's ``k`` becomes ``K``)."""
    store = _ros1_store()
    msgtype = msgtype or msg.__msgtype__
    values = {}
    for name, (kind, rest) in store.fielddefs[msgtype][1]:
        value = next((getattr(msg, a) for a in (name, name.lower()) if hasattr(msg, a)), 0)
        if int(kind) == 2:
            value = to_ros1(value, rest)
        elif int(kind) in (3, 4) and int(rest[0][0]) == 2:
            value = [to_ros1(v, rest[0][1]) for v in value]
        values[name] = value
    return store.types[msgtype](**values)


def write_ros1(path, messages, compression=None, chunk_bytes=None, bad_types=()):
    """A ROS 1 bag; ``bad_types``: topics whose connection carries a broken definition."""
    from rosbags.rosbag1 import Writer

    store = _ros1_store()
    writer = Writer(path)
    if compression:
        writer.set_compression(getattr(Writer.CompressionFormat, compression.upper()))
    if chunk_bytes:
        writer.chunk_threshold = chunk_bytes
    writer.open()
    connections = {}
    for n, (topic, msgtype, msg) in enumerate(messages):
        if topic not in connections:
            extra = {}
            if topic in bad_types:
                extra = {'msgdef': 'this is not a message definition ###', 'md5sum': '0' * 32}
            elif msgtype in (TF, 'tf/msg/tfMessage'):
                extra = {'msgdef': TF_MSGDEF, 'md5sum': store.generate_msgdef(TF)[1]}
            connections[topic] = writer.add_connection(topic, msgtype, typestore=store, **extra)
        ros1 = store.types[STATUS](text='ok') if msgtype == STATUS else to_ros1(msg, msgtype)
        raw = store.serialize_ros1(ros1, msgtype)
        writer.write(connections[topic], T0 + n, raw)
    writer.close()
    return str(path)


def _fuse(path, **config):
    """Run a recording's frame source into a session (no network); ``(replayer, source)``."""
    config = ReplayConfig(progress=False, session=SESSION, voxel_size_m=VOXEL_M, **config)
    source = SensFrames(path, config) if str(path).endswith('.sens') else BagFrames(path, config)
    try:
        replayer = Replayer(config, predictor=None, expect_color=source.expect_color)
        source.start(replayer)

        class Bar:
            def update(self, n):
                pass

        for frame in source.frames(replayer, Bar()):
            replayer.session.fuse(frame)
        source.finish(replayer)
    finally:
        source.close()
    return replayer, source


def _drops(replayer):
    return {k: v for k, v in replayer.frame_counts().items() if k.startswith('dropped')}


@pytest.fixture(scope='module')
def reference(tmp_path_factory):
    """The raw rosbag2 recording's volume."""
    bag = write_rosbag2(tmp_path_factory.mktemp('ref') / 'raw', _recording())
    replayer, _ = _fuse(bag)
    assert replayer.session.frames_fused == FRAMES and not _drops(replayer)
    return replayer.session.volume


def test_compressed_images_fuse_the_same_volume_as_raw_ones(reference, tmp_path):
    # lossless: PNG colour with compressedDepth 16UC1, or the compressed transport's PNG depth
    for name, color, depth in (('cd', 'png', '16UC1'), ('png', 'png', 'png')):
        bag = write_rosbag2(tmp_path / name, _recording(color=color, depth=depth))
        replayer, source = _fuse(bag)
        assert replayer.session.frames_fused == FRAMES and not _drops(replayer)
        assert replayer.frame_counts()['frames fused without color'] == 0
        assert source.roles['depth'].endswith(
            '/compressedDepth' if depth != 'png' else '/compressed'
        )
        assert source.roles['color'] == '/camera/color/image_raw/compressed'
        _same_volume(reference, replayer.session.volume)
    # lossy: JPEG colour, 32FC1 inverse depth (mm-level quantisation at these depths)
    bag = write_rosbag2(tmp_path / 'jpeg', _recording(color='jpeg', depth='32FC1'))
    replayer, _ = _fuse(bag)
    assert replayer.session.frames_fused == FRAMES and not _drops(replayer)
    grid = reference.observed_grid()
    a, b = reference.extract(grid), replayer.session.volume.extract(grid)
    both = a.known & b.known
    assert both.sum() > 0.97 * a.known.sum()
    assert np.abs(a.tsdf_vox[both] - b.tsdf_vox[both]).mean() < 0.05  # voxels


def test_undecodable_compressed_frames_are_dropped_and_counted(tmp_path):
    messages = _recording(color='jpeg', depth='16UC1')
    for topic, _, msg in messages:
        if msg.header.stamp.nanosec == 100_000_000 and topic.endswith('compressedDepth'):
            msg.data = msg.data[:10]  # a compressedDepth shorter than its 12-byte header
        if msg.header.stamp.nanosec == 200_000_000 and topic.endswith('/compressed'):
            msg.data = msg.data[: len(msg.data) // 3]  # a JPEG cut short
    replayer, _ = _fuse(write_rosbag2(tmp_path / 'bag', messages))
    assert replayer.session.frames_fused == FRAMES - 1
    assert _drops(replayer) == {'dropped: bad_encoding': 2}  # the depth frame and one colour
    assert replayer.frame_counts()['frames fused without color'] == 1


def _names(*items):
    return [BagTopic(name, kind, 1) for name, kind in items]


def test_compressed_topics_are_chosen_when_there_are_no_raw_ones():
    transports = _names(
        ('/camera/color/image_raw/compressed', COMPRESSED),
        ('/camera/color/image_raw/compressedDepth', COMPRESSED),  # `ros2 bag record -a` has it
        ('/camera/depth/image_raw/compressed', COMPRESSED),
        ('/camera/depth/image_raw/compressedDepth', COMPRESSED),
        ('/camera/color/camera_info', INFO),
        ('/camera/depth/camera_info', INFO),
        ('/camera/pose', POSE),
    )
    roles = select_topics(transports)
    assert roles['depth'] == '/camera/depth/image_raw/compressedDepth'
    assert roles['color'] == '/camera/color/image_raw/compressed'
    assert roles['camera_info'] == '/camera/depth/camera_info'
    raw = transports + _names(
        ('/camera/color/image_raw', IMAGE), ('/camera/depth/image_raw', IMAGE)
    )
    roles = select_topics(raw)
    assert (roles['depth'], roles['color']) == (
        '/camera/depth/image_raw',
        '/camera/color/image_raw',
    )
    mixed = transports + _names(('/camera/depth/image_raw', IMAGE))  # raw depth, compressed colour
    roles = select_topics(mixed)
    assert (roles['depth'], roles['color']) == (
        '/camera/depth/image_raw',
        '/camera/color/image_raw/compressed',
    )
    roles = select_topics(
        transports, ReplayConfig(depth_topic='/camera/depth/image_raw/compressed')
    )
    assert roles['depth'] == '/camera/depth/image_raw/compressed'


def test_several_cameras_need_a_namespace():
    assert camera_namespace('/robot/cam1/aligned_depth_to_color/image_raw') == '/robot/cam1'
    assert camera_namespace('/cam1/color/image_raw/compressed') == '/cam1'
    assert camera_namespace('/depth') == ''

    def camera(ns):
        return (
            (f'{ns}/color/image_raw', IMAGE),
            (f'{ns}/depth/image_rect_raw', IMAGE),
            (f'{ns}/color/camera_info', INFO),
            (f'{ns}/depth/camera_info', INFO),
        )

    topics = _names(*camera('/cam_left'), *camera('/cam_right'), ('/tf', TF), ('/tf_static', TF))
    with pytest.raises(
        ValueError,
        match=r'ambiguous depth topic: .* of 2 cameras: /cam_left \(depth '
        r'/cam_left/depth/image_rect_raw; color /cam_left/color/image_raw\), /cam_right .*'
        r'choose one with --camera NAMESPACE',
    ):
        select_topics(topics)
    roles = select_topics(topics, ReplayConfig(camera='/cam_right'))
    assert roles == {
        'color': '/cam_right/color/image_raw',
        'depth': '/cam_right/depth/image_rect_raw',
        'camera_info': '/cam_right/depth/camera_info',
        'pose': None,
        'tf': '/tf',
        'tf_static': '/tf_static',
    }
    with pytest.raises(ValueError, match='--camera /cam_up: no image topic under it'):
        select_topics(topics, ReplayConfig(camera='/cam_up'))
    # one depth camera and a second colour-only camera: the depth camera's colour is taken
    colour_only = _names(*camera('/a'), ('/b/color/image_raw', IMAGE), ('/tf', TF))
    assert select_topics(colour_only)['color'] == '/a/color/image_raw'


def test_ros1_bags_fuse_like_rosbag2(reference, tmp_path):
    bag = write_ros1(tmp_path / 'raw.bag', _recording())
    replayer, source = _fuse(bag)
    assert source.source.method == 'rosbag1' and source.roles['pose'] == '/camera/pose'
    assert replayer.session.frames_fused == FRAMES and not _drops(replayer)
    _same_volume(reference, replayer.session.volume)
    # compressed images, poses from /tf (tf2_msgs, its type from the connection), bz2 chunks
    bag = write_ros1(
        tmp_path / 'tf.bag', _recording(color='png', depth='16UC1', pose='tf'), compression='bz2'
    )
    replayer, source = _fuse(bag)
    assert source.roles['tf'] == '/tf' and replayer.pose_source == 'tf'
    assert replayer.session.frames_fused == FRAMES and not _drops(replayer)
    assert replayer.world_frame == 'map'
    _same_volume(reference, replayer.session.volume)
    # ROS 1's own tf/tfMessage, lz4 chunks
    bag = write_ros1(tmp_path / 'tfm.bag', _recording(pose='tfMessage'), compression='lz4')
    replayer, source = _fuse(bag)
    assert open_bag(bag).topics and replayer.session.frames_fused == FRAMES
    _same_volume(reference, replayer.session.volume)


def test_ros1_message_fields_are_read_by_name(tmp_path):
    bag = write_ros1(tmp_path / 'raw.bag', _recording(frames=1))
    source = open_bag(bag)
    try:
        topic, _, raw = next(source.messages(['/camera/color/camera_info']))
        info = source.deserialize(raw, INFO)
        assert info.header.seq == 0 and list(info.K) == list(K.reshape(-1))  # ROS 1 names
        from msg_adapters.camera_info import camera_from_info

        np.testing.assert_array_equal(camera_from_info(info).K, K)
    finally:
        source.close()


def test_a_truncated_ros1_bag_keeps_the_frames_before_the_damage(tmp_path):
    bag = write_ros1(tmp_path / 'full.bag', _recording(), chunk_bytes=20_000)
    data = open(bag, 'rb').read()
    cut = tmp_path / 'cut.bag'
    cut.write_bytes(data[: int(len(data) * 0.6)])  # the index is gone, a chunk is cut
    replayer, source = _fuse(str(cut))
    assert source.source.method == 'rosbag1 scan' and source.source.fallback_reason
    assert (
        source.error is not None
        and str(cut) in source.error
        and 'before the damage' in source.error
    )
    assert 0 < replayer.session.frames_fused < FRAMES
    # a recorder killed before writing the index: no index_pos at all, every frame readable
    unindexed = bytearray(data)
    header_at = unindexed.index(b'index_pos=') + len(b'index_pos=')
    unindexed[header_at : header_at + 8] = bytes(8)
    (tmp_path / 'unindexed.bag').write_bytes(bytes(unindexed))
    replayer, source = _fuse(str(tmp_path / 'unindexed.bag'))
    assert source.source.method == 'rosbag1 scan' and source.error is None
    assert replayer.session.frames_fused == FRAMES


def test_a_ros1_bag_with_an_unknown_definition_names_it(tmp_path):
    bag = write_ros1(tmp_path / 'bad.bag', _recording(frames=2), bad_types=('/camera/pose',))
    with pytest.raises(
        BagReadError,
        match=r'bad.bag: cannot read the message types of /camera/pose '
        r'\(geometry_msgs/msg/PoseStamped\): .*not the ROS 1 Noetic one',
    ):
        _fuse(bag)
    # an unusable type on a topic the replay does not read is harmless
    messages = _recording(frames=2) + [('/status', STATUS, None)]
    bag = write_ros1(tmp_path / 'other.bag', messages, bad_types=('/status',))
    replayer, source = _fuse(bag)
    assert replayer.session.frames_fused == 2
    assert set(source.source.type_errors) == {'/status'}


def _write_sens(path, frames=None):
    from revealnet_core.data.scannet import write_sens

    frames = frames or [(rgb, depth, T) for _, depth, rgb, T in _rendered()]
    write_sens(path, frames, K)
    return str(path)


def test_sens_scans_stream_through_the_same_session(reference, tmp_path):
    sens = _write_sens(tmp_path / 'scene0000_00.sens')
    replayer, source = _fuse(sens)
    assert replayer.session.frames_fused == FRAMES and not _drops(replayer)
    assert replayer.frame_counts()['sens frames read'] == FRAMES
    assert replayer.frame_counts()['frames fused without color'] == 0
    assert source.run_info(replayer)['frames_in_scan'] == FRAMES
    grid = reference.observed_grid()
    a, b = reference.extract(grid), replayer.session.volume.extract(grid)
    assert (a.known == b.known).mean() > 0.99  # float32 poses, millimetre depth
    replayer, _ = _fuse(sens, frame_step=2)
    assert replayer.session.frames_fused == 3 and replayer.frame_counts()['sens frames read'] == 3
    # ScanNet's colour is larger than its depth: resized to the depth image
    big = [(np.repeat(np.repeat(rgb, 2, 0), 2, 1), d, T) for _, d, rgb, T in _rendered()]
    replayer, _ = _fuse(_write_sens(tmp_path / 'big.sens', big))
    assert replayer.session.frames_fused == FRAMES and not _drops(replayer)
    assert replayer.frame_counts()['frames fused without color'] == 0


def test_bad_sens_frames_and_files(tmp_path):
    frames = [(rgb, depth, T) for _, depth, rgb, T in _rendered()]
    frames[2] = (frames[2][0], frames[2][1], np.full((4, 4), -np.inf))  # an invalid pose
    sens = _write_sens(tmp_path / 'a.sens', frames)
    data = open(sens, 'rb').read()
    replayer, _ = _fuse(sens)
    assert replayer.session.frames_fused == FRAMES - 1
    assert _drops(replayer) == {'dropped: bad_pose': 1}
    # a damaged zlib payload: that frame is dropped as bad_encoding, the others fuse
    from revealnet_core.data.scannet import iter_sens_frames

    second = [f for _, f in iter_sens_frames(sens)][1].depth_data
    at = data.index(second)
    (tmp_path / 'zlib.sens').write_bytes(data[:at] + b'\0' * 8 + data[at + 8 :])
    replayer, _ = _fuse(str(tmp_path / 'zlib.sens'))
    assert _drops(replayer) == {'dropped: bad_pose': 1, 'dropped: bad_encoding': 1}
    # truncated: the frames before the damage, and an error naming the file
    (tmp_path / 'cut.sens').write_bytes(data[: int(len(data) * 0.7)])
    replayer, source = _fuse(str(tmp_path / 'cut.sens'))
    assert 0 < replayer.session.frames_fused < FRAMES - 1
    assert 'cut.sens: truncated while reading frame' in source.error
    (tmp_path / 'v3.sens').write_bytes(struct.pack('<I', 3) + data[4:])
    with pytest.raises(ValueError, match='v3.sens: version is 3'):
        _fuse(str(tmp_path / 'v3.sens'))


EXAMPLE = os.path.join(
    os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
    'data',
    'scan2cad_example_annotation.json',
)


def test_scan2cad_report_matches_boxes():
    from revealnet_core.objects import CompletedObject
    from revealnet_ros.scan2cad_report import (
        compare_with_scan2cad,
        ground_truth_boxes,
        load_scan,
        report_table,
    )

    scan = load_scan(EXAMPLE, 'scene0470_00')
    gt = ground_truth_boxes(scan)
    assert [g['class_id'] for g in gt] == [3, 5, 5, 5, 5, 1, 5]
    for g in gt:
        size = g['box_m'][3:] - g['box_m'][:3]
        assert (size > 0.2).all() and (size < 3).all()

    def detection(i, class_id, box, score):
        grid = np.zeros((2, 2, 2), bool)
        return CompletedObject(i, class_id, score, box[:3], box[3:], box[:3], 0.05, grid, grid)

    chair, table = gt[1]['box_m'], gt[5]['box_m']
    objects = [
        detection(0, 5, chair, 0.9),  # a chair on a chair
        detection(1, 5, table, 0.8),  # a chair on the table: wrong class
        detection(2, 5, chair + [0.05, 0, 0, 0.05, 0, 0], 0.7),  # a duplicate of the first
    ]
    report = compare_with_scan2cad(objects, scan)
    assert report['scan'] == 'scene0470_00' and report['file'] == EXAMPLE
    s = report['summary']
    assert (s['ground_truth_objects'], s['detections']) == (7, 3)
    assert s['matched@0.5'] == 1 and s['recall@0.5'] == round(1 / 7, 3)
    assert s['precision@0.5'] == round(1 / 3, 3)
    rows = report['detections']
    assert rows[0]['gt_class'] == 'chair' and rows[0]['box_iou'] == 1.0
    assert rows[1]['gt_class'] == 'table'
    assert len(report['missed']) == 5
    table_md = report_table(report)
    assert '| 1 | chair | 0.80 | table (wrong class) | 1.00 |' in table_md
    with pytest.raises(ValueError, match="no scan 'scene9999_00' among its 1 scans"):
        load_scan(EXAMPLE, 'scene9999_00')


@pytest.fixture(scope='module')
def weights(tmp_path_factory):
    from revealnet_core.inference import untrained_predictor
    from revealnet_core.model.checkpoint import save_checkpoint

    predictor = untrained_predictor(max_objects=2)
    path = str(tmp_path_factory.mktemp('weights') / 'w.pt')
    save_checkpoint(path, predictor.model, predictor.anchors_vox)
    return path


def _cli(*args):
    from revealnet_ros.cli import main

    return main(['replay', *map(str, args), '--no-progress', '--augmentations', '1'])


@pytest.mark.slow
def test_cli_replays_a_sens_scan_with_its_scan2cad_report(weights, tmp_path, capsys):
    sens = _write_sens(tmp_path / 'scene0470_00.sens')
    out = tmp_path / 'out'
    status = _cli(
        sens, '--out', out, '--weights', weights, '--frame-step', 2, '--scan2cad', EXAMPLE
    )
    captured = capsys.readouterr()
    assert status == 0, captured.err
    assert '3 frames fused' in captured.out and 'Scan2CAD objects' in captured.out
    summary = json.loads((out / 'objects.json').read_text())
    run = summary['run']
    assert run['sens'] == sens and run['frame_step'] == 2 and run['pose_source'] == 'sens'
    assert run['scan2cad']['scan'] == 'scene0470_00' and run['stream_seconds'] > 0
    assert summary['frames']['frames fused'] == 3
    report = json.loads((out / 'scan2cad_report.json').read_text())
    assert report['summary']['ground_truth_objects'] == 7
    assert (out / 'scan2cad_report.md').read_text().startswith('# RevealNet on scene0470_00')
    # a second run into the same folder replaces it (the report files are result files)
    assert _cli(sens, '--out', out, '--weights', weights, '--scan2cad', EXAMPLE) == 0
    # a wrong scan id fails before anything is read
    status = _cli(
        sens,
        '--out',
        tmp_path / 'o2',
        '--weights',
        weights,
        '--scan2cad',
        EXAMPLE,
        '--scan-id',
        'x',
    )
    assert status == 2 and "no scan 'x'" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_replays_a_compressed_ros1_bag_of_two_cameras(weights, tmp_path, capsys):
    messages = _recording(color='jpeg', depth='16UC1', ns='/left', pose='tf')
    messages += [m for m in _recording(color='jpeg', depth='32FC1', ns='/right') if m[1] != TF]
    bag = write_ros1(tmp_path / 'two.bag', messages)
    out = tmp_path / 'out'
    assert _cli(bag, '--out', out, '--weights', weights) == 2
    err = capsys.readouterr().err
    assert '2 cameras: /left' in err and '/right' in err and '--camera' in err
    assert _cli(bag, '--out', out, '--weights', weights, '--camera', '/left') == 0
    summary = json.loads((out / 'objects.json').read_text())
    assert summary['run']['reader'] == 'rosbag1'
    assert summary['run']['topics']['depth'] == '/left/depth/image_raw/compressedDepth'
    assert summary['frames']['frames fused'] == FRAMES


def test_damaged_ros1_bags_raise_only_bag_read_errors(tmp_path):
    """Truncations, bit flips and rewritten length fields: BagReadError naming the file, or a
    clean read; never another exception, never more messages than were written."""
    bag = write_ros1(tmp_path / 'small.bag', _recording(frames=2), chunk_bytes=8_000)
    data = open(bag, 'rb').read()
    written = 2 * 4
    rng = np.random.default_rng(0)
    path = tmp_path / 'damaged.bag'
    for case in range(150):
        out = bytearray(data)
        what = case % 3
        at = int(rng.integers(13, len(out) - 4))
        if what == 0:
            del out[at:]
        elif what == 1:
            out[at] ^= 1 << int(rng.integers(0, 8))
        else:  # a 4-byte length field (or any 4 bytes) set to something large or small
            out[at : at + 4] = struct.pack('<I', int(rng.choice([0, 1, 2**31, 2**32 - 1, 47])))
        path.write_bytes(bytes(out))
        read = 0
        try:
            source = open_bag(str(path))
            try:
                names = [t.name for t in source.topics]
                for topic, stamp, raw in source.messages(names):
                    assert topic in names and isinstance(stamp, int) and len(raw) >= 0
                    read += 1
            finally:
                source.close()
        except BagReadError as err:
            assert 'damaged.bag' in str(err), err
        assert read <= written, case


def test_play_refuses_ros1_bags(tmp_path, capsys):
    from revealnet_ros.cli import main

    bag = write_ros1(tmp_path / 'raw.bag', _recording(frames=1))
    assert main(['play', bag]) == 2
    assert 'is a ROS 1 bag; play publishes rosbag2 bags only' in capsys.readouterr().err
