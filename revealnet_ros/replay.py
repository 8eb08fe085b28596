r"""
Offline replay of a recording: fuse, complete, export (``revealnet replay``; no ROS needed).

Recordings: rosbag2 bags (MCAP, sqlite3), ROS 1 bags and ScanNet ``.sens`` scans. A *frame
source* turns each into :class:`~revealnet_core.pipeline.Frame`\ s for one :class:`Replayer`:
a bag's messages are deserialised by the bag's source (CDR with the ROS 2 Jazzy types, or the
ROS 1 serialisation with the bag's own message definitions), paired by header stamp with the
node's :class:`FrameSynchronizer` and decoded (``sensor_msgs/Image`` or ``CompressedImage``:
JPEG / PNG colour, ``compressedDepth``, 16-bit PNG depth; :mod:`msg_adapters.compressed`); a
``.sens`` scan's frames are streamed with their poses and depth intrinsics. Either way the
frames go to the same :class:`~revealnet_core.pipeline.ScanSession` the node uses (validation,
fusion, keyframes, drop counters, completion), completed at the end (and every
``complete_every`` fused frames). Results go to files through :mod:`revealnet_core.io.results`
and, optionally, to an MCAP bag of the node's output topics (its typestore also holds the
project's interfaces, ``revealnet_ros.interfaces.register_bag_types``); with ``scan2cad`` a
report against the scan's Scan2CAD boxes (:mod:`revealnet_ros.scan2cad_report`).

Topics (:func:`select_topics`): found by type and name, raw images before compressed ones; a bag
with the depth images of several cameras needs ``camera`` (a namespace) or is an error listing
them.

Camera poses (``pose_source``): ``'topic'`` reads a pose topic (PoseStamped, TransformStamped or
Odometry of the camera in the world frame; a pose of another child frame, e.g. ``base_link``, is
composed with the tf extrinsic to the depth frame,
:func:`~revealnet_ros.tf_poses.compose_pose_with_extrinsic`, else dropped as
``pose_frame_mismatch``); ``'tf'`` looks ``world_frame <- depth frame_id`` up at each depth stamp
in ``/tf`` + ``/tf_static`` (:class:`~revealnet_ros.tf_poses.TFPoseSource`, the node's stage),
the frames waiting up to ``tf_wait_s`` of stream time for their transform. ``'auto'``
(the default) is ``'topic'`` when the bag has a pose topic, else ``'tf'``. Either way the tf
topics are read in bag order when the bag has them. With tf poses the world frame defaults to
``'map'`` when the tree has it, else the root of the depth frame's tree (e.g. ``'odom'``). A
``.sens`` scan carries its own poses (world frame ``'world'`` unless ``world_frame`` says).

A recording damaged part way is not fatal: the frames read before the damage are fused and
exported and the result carries an ``error`` naming the file and how much was read.
"""

from collections import Counter
from dataclasses import dataclass, field, replace
import logging
import os
import shutil

from msg_adapters.camera_info import camera_from_info
from msg_adapters.compressed import depth_m_from_message, rgb_from_message
from msg_adapters.image import decode_drop_cause
from msg_adapters.mesh import mesh_marker_from_trimesh
from msg_adapters.objects import marker_array_from_objects, point_cloud_from_objects
from msg_adapters.pose import POSE_READERS
from msg_adapters.types import header_stamp_ns
from revealnet_core.io.atomic import replaced_folder
from revealnet_core.io.results import RESULT_ENTRIES, write_results
from revealnet_core.pipeline import Frame, ScanSession, SessionConfig
from revealnet_ros.bag_io import BagReadError, open_bag
from revealnet_ros.frame_sync import FrameSynchronizer, SyncConfig
from revealnet_ros.tf_poses import (
    compose_pose_with_extrinsic,
    POSE_SOURCES,
    PoseFrameError,
    TFPoseConfig,
    TFPoseSource,
    TFPoseUpdate,
)

log = logging.getLogger('revealnet.replay')

IMAGE = 'sensor_msgs/msg/Image'
COMPRESSED_IMAGE = 'sensor_msgs/msg/CompressedImage'
IMAGE_TYPES = (IMAGE, COMPRESSED_IMAGE)
TRANSPORT_SUFFIXES = ('/compressedDepth', '/compressed')  # image_transport's topic names
CAMERA_INFO = 'sensor_msgs/msg/CameraInfo'
TF_MESSAGE = 'tf2_msgs/msg/TFMessage'
TF_TYPES = (TF_MESSAGE, 'tf/msg/tfMessage')  # ROS 2 and ROS 1 bags (ROS 1's tf2_msgs too)
POSE_TYPES = tuple(POSE_READERS)
ROLES = ('color', 'depth', 'camera_info', 'pose', 'tf', 'tf_static')
REPORT_ENTRIES = ('scan2cad_report.md', 'scan2cad_report.json')  # --scan2cad, in --out
OUTPUT_TOPICS = {
    'markers': ('/revealnet/objects/markers', 'visualization_msgs/msg/MarkerArray'),
    'points': ('/revealnet/objects/points', 'sensor_msgs/msg/PointCloud2'),
    'mesh': ('/revealnet/scene/mesh', 'visualization_msgs/msg/Marker'),
}


@dataclass(frozen=True)
class ReplayConfig:
    """Replay of one bag (topics None = found by type and name)."""

    color_topic: str | None = None
    depth_topic: str | None = None
    camera_info_topic: str | None = None
    pose_topic: str | None = None
    tf_topic: str | None = None
    tf_static_topic: str | None = None
    pose_source: str = 'auto'  # 'topic', 'tf', or 'auto': topic when the bag has a pose topic
    tf: TFPoseConfig = field(default_factory=TFPoseConfig)  # tf poses: wait, TF buffer
    session: SessionConfig = field(default_factory=SessionConfig)  # fusion, keyframes
    sync: SyncConfig = field(default_factory=SyncConfig)
    voxel_size_m: float | None = None  # None: the predictor's voxel size (else session's tsdf)
    complete_every: int = 0  # also complete every N fused frames (0: only at the end)
    max_frames: int | None = None  # stop after this many fused frames
    world_frame: str | None = None  # None: the poses' frame id; tf: 'map', else the tree's root
    camera: str | None = None  # namespace of the camera to replay (a bag of several cameras)
    frame_step: int = 1  # fuse every N-th frame (synced frames of a bag, frames of a .sens)
    scan2cad: str | None = None  # Scan2CAD full_annotations.json: report against its boxes
    scan_id: str | None = None  # the scan's id in it (None: the file name, e.g. scene0000_00)
    out_bag: str | None = None  # MCAP bag of the output topics
    # entries of the --out folder that belong to the caller (e.g. the demo's bag and report):
    # allowed there, and carried into the new result folder when it is swapped in
    keep_entries: tuple[str, ...] = ()
    progress: bool = True

    def __post_init__(self):
        if self.pose_source not in POSE_SOURCES:
            raise ValueError(
                f'pose_source must be one of {POSE_SOURCES}, got {self.pose_source!r}'
            )
        if self.world_frame is not None and not self.world_frame.lstrip('/'):
            raise ValueError(f'world_frame must name a frame, got {self.world_frame!r}')
        if self.complete_every < 0:
            raise ValueError(f'complete_every must be >= 0, got {self.complete_every}')
        if self.max_frames is not None and self.max_frames < 1:
            raise ValueError(f'max_frames must be >= 1, got {self.max_frames}')
        if self.voxel_size_m is not None and not self.voxel_size_m > 0:
            raise ValueError(f'voxel_size_m must be positive, got {self.voxel_size_m}')
        if self.frame_step < 1:
            raise ValueError(f'frame_step must be >= 1, got {self.frame_step}')
        if self.camera is not None and not self.camera.strip('/'):
            raise ValueError(f'camera must name a namespace, got {self.camera!r}')


@dataclass
class ReplayResult:
    objects: list
    summary: dict  # what objects.json holds
    counts: Counter = field(default_factory=Counter)
    error: str | None = None  # damage met while reading the bag
    volume: object = None  # the fused TSDFVolume
    report: dict | None = None  # the Scan2CAD comparison (``scan2cad``)


def _has(name: str, *words: str) -> bool:
    name = name.lower()
    return any(word in name for word in words)


def _pick(role: str, candidates: list, prefer) -> str | None:
    if len(candidates) <= 1:
        return candidates[0].name if candidates else None
    preferred = [t for t in candidates if prefer(t.name)]
    if len(preferred) == 1:
        return preferred[0].name
    listing = ', '.join(f'{t.name} ({t.msgtype})' for t in candidates)
    raise ValueError(
        f'ambiguous {role} topic: candidates {listing}; choose one with '
        f'--{role.replace(" ", "-")}-topic'
    )


def base_topic(topic: str) -> str:
    """The image topic of an image_transport topic: ``/cam/image/compressed`` -> ``/cam/image``."""
    for suffix in TRANSPORT_SUFFIXES:
        if topic.endswith(suffix):
            return topic[: -len(suffix)]
    return topic


def _namespace(topic: str | None) -> str:
    return base_topic(topic).rsplit('/', 1)[0] if topic else ''


def camera_namespace(topic: str) -> str:
    """
    The camera an image topic belongs to: the namespace before its first name part that says
    depth / color / colour / rgb / image (``/robot/cam1/aligned_depth_to_color/image_raw`` ->
    ``/robot/cam1``), else the topic's own namespace.
    """
    parts = base_topic(topic).split('/')
    for i, part in enumerate(parts[1:], 1):
        if _has(part, 'depth', 'color', 'colour', 'rgb', 'image'):
            return '/'.join(parts[:i])
    return _namespace(topic)


def _under(topic: str, namespace: str) -> bool:
    namespace = '/' + namespace.strip('/')
    return namespace == '/' or topic == namespace or topic.startswith(namespace + '/')


def _image_candidates(topics: list, depth: bool) -> list:
    """
    Depth (``depth``) or colour image topics: raw Image topics when there are any, else
    CompressedImage ones (depth: ``.../compressedDepth`` preferred over ``.../compressed`` of
    the same image; colour: never a ``compressedDepth`` topic). Names are judged without the
    transport suffix (``/cam/color/image_raw/compressedDepth`` is not a depth image).
    """

    def wanted(t) -> bool:
        return _has(base_topic(t.name), 'depth') == depth

    raw = [t for t in topics if t.msgtype == IMAGE and wanted(t)]
    if raw:
        return raw
    compressed = [
        t
        for t in topics
        if t.msgtype == COMPRESSED_IMAGE
        and wanted(t)
        and (depth or not t.name.endswith('/compressedDepth'))
    ]
    by_image = {}
    for t in compressed:
        held = by_image.get(base_topic(t.name))
        if held is None or t.name.endswith('/compressedDepth'):
            by_image[base_topic(t.name)] = t
    return list(by_image.values())


def _cameras_listing(topics: list, depths: list) -> str:
    colours = _image_candidates(topics, depth=False)
    parts = []
    for namespace in sorted({camera_namespace(t.name) for t in depths}):
        mine = [t.name for t in depths if camera_namespace(t.name) == namespace]
        colour = [t.name for t in colours if camera_namespace(t.name) == namespace]
        parts.append(
            f'{namespace or "/"} (depth {", ".join(mine)}'
            + (f'; color {", ".join(colour)}' if colour else '')
            + ')'
        )
    return ', '.join(parts)


def select_topics(topics: list, config: ReplayConfig = ReplayConfig()) -> dict[str, str | None]:
    """
    Map roles ``color``, ``depth``, ``camera_info``, ``pose``, ``tf``, ``tf_static`` to topics.

    Image topics with "depth" in the name are depth candidates, the other image topics colour
    candidates (several: the one of the depth image's camera, then the one named "color" or
    "rgb"); raw ``sensor_msgs/Image`` topics are taken when there are any, else
    ``CompressedImage`` ones (image_transport's ``.../compressed``, ``.../compressedDepth``).
    Depth images of several cameras (``camera_namespace``) are an error listing the cameras:
    ``config.camera`` (a namespace) keeps the image and camera-info topics under it. Several
    CameraInfo topics: the one next to the depth topic, else next to the colour topic; several
    pose topics (PoseStamped, TransformStamped, Odometry): the one under the camera, else the one
    named "pose"; TFMessage topics (``tf2_msgs`` or ROS 1 ``tf/tfMessage``) named "...tf_static"
    are ``tf_static`` candidates, the others ``tf`` candidates (several: ``/tf_static``,
    ``/tf``). Overrides in ``config`` win. Colour may be absent (geometry only), and so may tf.
    The pose follows ``config.pose_source``: ``'topic'`` needs a pose topic, ``'tf'`` ignores pose
    topics (``pose`` None) and needs a tf topic, ``'auto'`` takes a pose topic when there is one,
    else tf. Depth and camera info are required. Raises ValueError listing the candidates.
    """
    by_name = {t.name: t for t in topics}
    listing = ', '.join(f'{t.name} ({t.msgtype})' for t in topics) or 'none'
    if config.pose_source == 'tf' and config.pose_topic is not None:
        raise ValueError(f'--pose-topic {config.pose_topic} with --pose-source tf: choose one')
    roles = {
        'color': (config.color_topic, IMAGE_TYPES),
        'depth': (config.depth_topic, IMAGE_TYPES),
        'camera_info': (config.camera_info_topic, (CAMERA_INFO,)),
        'pose': (config.pose_topic, POSE_TYPES),
        'tf': (config.tf_topic, TF_TYPES),
        'tf_static': (config.tf_static_topic, TF_TYPES),
    }
    chosen = {}
    for role, (override, types) in roles.items():
        if override is None:
            continue
        if override not in by_name:
            raise ValueError(
                f'--{role.replace("_", "-")}-topic {override} is not in the bag; topics: {listing}'
            )
        if by_name[override].msgtype not in types:
            raise ValueError(
                f'{override} has type {by_name[override].msgtype}, expected {" or ".join(types)}'
            )
        chosen[role] = override
    camera = config.camera
    in_camera = [
        t
        for t in topics
        if t.name not in chosen.values()
        and (
            camera is None
            or t.msgtype not in IMAGE_TYPES + (CAMERA_INFO,)
            or _under(t.name, camera)
        )
    ]
    if camera is not None and not any(
        t.msgtype in IMAGE_TYPES and _under(t.name, camera) for t in topics
    ):
        raise ValueError(f'--camera {camera}: no image topic under it; topics: {listing}')
    if 'depth' not in chosen:
        depths = _image_candidates(in_camera, depth=True)
        cameras = {camera_namespace(t.name) for t in depths}
        if len(cameras) > 1:
            names = ', '.join(f'{t.name} ({t.msgtype})' for t in depths)
            raise ValueError(
                f'ambiguous depth topic: candidates {names} of {len(cameras)} cameras: '
                f'{_cameras_listing(in_camera, depths)}; choose one with --camera NAMESPACE '
                '(or --depth-topic)'
            )
        chosen['depth'] = _pick('depth', depths, lambda n: not _has(base_topic(n), 'color', 'rgb'))
    if 'color' not in chosen:
        colours = [
            t for t in _image_candidates(in_camera, depth=False) if t.name != chosen['depth']
        ]
        if len(colours) > 1 and chosen['depth']:
            near = [
                t for t in colours if camera_namespace(t.name) == camera_namespace(chosen['depth'])
            ]
            colours = near or colours
        chosen['color'] = _pick(
            'color', colours, lambda n: _has(base_topic(n), 'color', 'colour', 'rgb')
        )
    if 'camera_info' not in chosen:
        infos = [t for t in in_camera if t.msgtype == CAMERA_INFO]
        for anchor in (chosen['depth'], chosen['color']):
            near = [t for t in infos if _namespace(t.name) == _namespace(anchor)]
            if len(infos) > 1 and len(near) == 1:
                chosen['camera_info'] = near[0].name
                break
        else:
            chosen['camera_info'] = _pick('camera info', infos, lambda n: False)
    for role in ('depth', 'camera_info'):
        if chosen[role] is None:
            where = f' under --camera {camera}' if camera is not None else ' in the bag'
            raise ValueError(f'no {role.replace("_", " ")} topic{where}; topics: {listing}')
    tfs = [t for t in topics if t.msgtype in TF_TYPES and t.name not in chosen.values()]
    if 'tf_static' not in chosen:
        chosen['tf_static'] = _pick(
            'tf static',
            [t for t in tfs if t.name.rstrip('/').endswith('tf_static')],
            lambda n: n == '/tf_static',
        )
    if 'tf' not in chosen:
        chosen['tf'] = _pick(
            'tf',
            [t for t in tfs if not t.name.rstrip('/').endswith('tf_static')],
            lambda n: n == '/tf',
        )
    has_tf = chosen['tf'] is not None or chosen['tf_static'] is not None
    if config.pose_source == 'tf':
        chosen['pose'] = None
        if not has_tf:
            raise ValueError(
                f'--pose-source tf: no tf topic ({TF_MESSAGE}) in the bag; topics: {listing}'
            )
    elif 'pose' not in chosen:
        candidates = [t for t in topics if t.msgtype in POSE_TYPES]
        if camera is not None:  # not the poses of another camera; under this one if several
            others = {
                camera_namespace(t.name)
                for t in topics
                if t.msgtype in IMAGE_TYPES and not _under(t.name, camera)
            } - {''}
            candidates = [t for t in candidates if not any(_under(t.name, o) for o in others)]
            candidates = [t for t in candidates if _under(t.name, camera)] or candidates
        if candidates or config.pose_source == 'topic' or not has_tf:
            chosen['pose'] = _pick('pose', candidates, lambda n: n.rstrip('/').endswith('pose'))
        else:
            chosen['pose'] = None  # auto: poses from tf
        if chosen['pose'] is None and (config.pose_source == 'topic' or not has_tf):
            raise ValueError(
                'no pose topic in the bag (PoseStamped, TransformStamped or Odometry)'
                + ('' if config.pose_source == 'topic' else f' and no tf topic ({TF_MESSAGE})')
                + f'; topics: {listing}'
            )
    return {role: chosen.get(role) for role in ROLES}


class _OutputBag:
    """
    MCAP bag of the node's output topics, written with rosbags types.

    The bag is written in ``.<name>.partial/<name>`` beside ``path`` and moved to ``path`` when
    closed, so ``path`` only ever holds a finished bag; a crashed run leaves the partial folder,
    which the next run removes (it used to leave a 43-byte bag that blocked every later run).
    ``types`` is the Jazzy typestore plus the project's interfaces (``vision_msgs``,
    ``moveit_msgs``, ...: ``revealnet_ros.interfaces.register_bag_types``).
    """

    def __init__(self, path: str):
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import get_typestore, Stores

        from msg_adapters.types import RosbagsTypes
        from revealnet_ros.interfaces import register_bag_types

        self.path = os.path.abspath(path)
        if os.path.exists(self.path):
            raise ValueError(f'--out-bag {path} already exists')
        self._name = name = os.path.basename(self.path.rstrip(os.sep))
        self._partial = os.path.join(os.path.dirname(self.path), f'.{name}.partial')
        if os.path.isdir(self._partial):
            shutil.rmtree(self._partial)  # left by a run that crashed
        os.makedirs(self._partial)
        self.types = RosbagsTypes(register_bag_types(get_typestore(Stores.ROS2_JAZZY)))
        self._writer = Writer(
            os.path.join(self._partial, name), version=9, storage_plugin=StoragePlugin.MCAP
        )
        self._writer.open()
        self._connections = {
            key: self._writer.add_connection(topic, msgtype, typestore=self.types.typestore)
            for key, (topic, msgtype) in OUTPUT_TOPICS.items()
        }
        self.messages = 0

    def write(self, key: str, stamp_ns: int, msg) -> None:
        msgtype = OUTPUT_TOPICS[key][1]
        raw = self.types.typestore.serialize_cdr(msg, msgtype)
        self._writer.write(self._connections[key], int(stamp_ns), raw)
        self.messages += 1

    def close(self) -> None:
        """Finish the bag and move it to its path."""
        self._writer.close()
        os.replace(os.path.join(self._partial, self._name), self.path)
        os.rmdir(self._partial)


class Replayer:
    """
    Feeds one recording into a :class:`ScanSession`: bag messages through :meth:`add` /
    :meth:`flush` (synchroniser, tf poses) and :meth:`frame` (decoding), or ready frames (a
    ``.sens`` scan); :func:`run_replay` drives it with a frame source.
    """

    def __init__(self, config: ReplayConfig, predictor, expect_color: bool = True):
        self.config = config
        session = config.session
        voxel = config.voxel_size_m or float(predictor.model.config.voxel_size_m)
        device = str(getattr(predictor, 'device', session.fusion.device))
        session = replace(
            session,
            tsdf=replace(session.tsdf, voxel_size_m=voxel),
            fusion=replace(session.fusion, device=device),
        )
        self.session = ScanSession(session, predictor=predictor, warn=log.warning)
        self.sync = FrameSynchronizer(replace(config.sync, expect_color=expect_color))
        self.counts = Counter()  # messages per role, undecodable messages, messages read
        self.camera = None
        self.pose_source = 'topic'  # 'topic' or 'tf' (run_replay resolves 'auto')
        self.pose_type = None
        self.pose_child = ''  # child_frame_id of the topic poses ('' for PoseStamped)
        self.tf_poses = TFPoseSource(config.tf, world_frame=config.world_frame)
        self.world_frame = config.world_frame
        self.completions = []

    @property
    def objects(self) -> list:
        return self.session.objects

    def add(self, role: str, msg) -> list:
        """Feed one deserialised message; returns the synced frames it completed."""
        self.counts[f'{role} messages'] += 1
        if role in ('tf', 'tf_static'):
            return self._posed(self.tf_poses.add_tf(msg, static=role == 'tf_static'))
        if role in ('depth', 'color', 'pose'):
            self.session.received(role)
        stamp = header_stamp_ns(msg)
        if role == 'camera_info':
            try:
                self.camera = camera_from_info(msg)
            except ValueError as err:
                self.session.drop('bad_camera_info', f'camera info: {err}')
            return []
        if role == 'pose':
            try:
                T = self.session.valid_pose(POSE_READERS[self.pose_type](msg))
            except ValueError as err:
                self.session.drop('bad_pose', f'pose: {err}')
                return []
            if T is None:
                return []
            if self.world_frame is None and msg.header.frame_id:
                self.world_frame = str(msg.header.frame_id)
            self.pose_child = str(getattr(msg, 'child_frame_id', '') or '')
            return self._synced(self.sync.add_pose(stamp, T))
        if role == 'color':
            return self._synced(self.sync.add_color(stamp, msg))
        if self.pose_source == 'tf':
            return self._posed(self.tf_poses.add_depth(stamp, msg.header.frame_id, msg))
        return self._synced(self.sync.add_depth(stamp, msg))

    def _posed(self, update: TFPoseUpdate) -> list:
        """
        Count the drops and refused transforms of a tf update; its ready depth frames go to the
        synchroniser with their pose. Returns the synced frames completed.
        """
        update.report(self.session.drop)
        for notice in update.notices:
            self.counts[f'tf {notice}'] += 1
        if self.world_frame is None and self.tf_poses.world_frame and self.pose_source == 'tf':
            self.world_frame = self.tf_poses.world_frame
            log.info('world frame %r (from the tf tree)', self.world_frame)
        return self._synced(update.to_synchronizer(self.sync))

    def _synced(self, frames: list) -> list:
        """Count the synchroniser's new drops under the session's causes; pass ``frames`` on."""
        jumps = self.sync.report_drops(self.session.drop, log.warning)
        if jumps:
            self.session.stats.time_jumped(jumps)
        return frames

    def flush(self) -> list:
        """The frames still waiting (for tf, in the synchroniser), resolved (bag end)."""
        frames = self._posed(self.tf_poses.flush()) if self.pose_source == 'tf' else []
        return frames + self._synced(self.sync.flush())

    def frame(self, synced) -> Frame | None:
        """
        The :class:`Frame` of a synced frame, its images decoded (raw or compressed); None when
        it had to be dropped (counted). A colour image that does not decode is dropped alone.
        """
        T_world_cam = synced.T_world_cam
        if self.pose_source == 'topic' and self.pose_child:
            try:
                T_world_cam = compose_pose_with_extrinsic(
                    T_world_cam,
                    self.pose_child,
                    synced.depth.header.frame_id,
                    self.tf_poses.buffer,
                    synced.stamp_ns,
                )
            except PoseFrameError as err:
                self.session.drop(err.cause, str(err))
                return None
        try:
            depth_m = depth_m_from_message(synced.depth)
        except ValueError as err:
            self.session.drop(decode_drop_cause(err), f'depth image: {err}')
            return None
        rgb = None
        if synced.color is not None:
            try:
                rgb = rgb_from_message(synced.color)
            except ValueError as err:
                self.session.drop(
                    decode_drop_cause(err), f'colour image: {err}; fusing depth only'
                )
        return Frame(synced.stamp_ns, depth_m, T_world_cam, self.camera, color_rgb=rgb)

    def fuse(self, synced) -> bool:
        """Decode and fuse one synced frame; False (and counted) when it had to be dropped."""
        frame = self.frame(synced)
        return frame is not None and self.session.fuse(frame)

    def complete(self) -> list:
        completion = self.session.complete()
        self.completions.append(
            {
                'frames_fused': completion.frames_fused,
                'stamp_ns': completion.stamp_ns or 0,
                'objects': len(completion.objects),
                'ids': [int(o.id) for o in completion.objects],  # persistent across completions
                'seconds': round(completion.seconds, 3),
            }
        )
        return completion.objects

    @property
    def last_stamp_ns(self) -> int:
        return self.session.newest_stamp_ns or 0

    def frame_counts(self) -> Counter:
        """Messages read per role, frames fused (with / without colour) and drops by cause."""
        snapshot = self.session.snapshot()
        counts = Counter(self.counts)
        counts['frames fused'] = snapshot.frames_fused
        counts['frames fused without color'] = snapshot.frames_fused_without_color
        for cause, n in snapshot.dropped.items():
            if n:
                counts[f'dropped: {cause}'] = n
        if snapshot.time_jumps:
            counts['time jumps'] = snapshot.time_jumps
        return counts


def _write_outputs(out_bag: _OutputBag, replayer: Replayer, objects) -> None:
    frame = replayer.world_frame or 'world'
    stamp = replayer.last_stamp_ns
    types = out_bag.types
    out_bag.write('markers', stamp, marker_array_from_objects(objects, frame, stamp, types=types))
    out_bag.write('points', stamp, point_cloud_from_objects(objects, frame, stamp, types=types))


class _BagFrames:
    """
    The frame source of a bag (rosbag2 or ROS 1): messages -> :class:`Replayer` (synchroniser,
    tf poses) -> decoded frames. Damage while reading ends the stream with ``error``.
    """

    unit = 'msg'

    def __init__(self, path: str, config: ReplayConfig):
        self.path = path
        self.config = config
        self.source = open_bag(path)
        if getattr(self.source, 'fallback_reason', None):
            log.warning('%s: %s; scanning the file(s) directly', path, self.source.fallback_reason)
        try:
            self.roles = select_topics(self.source.topics, config)
            self.topic_role = {topic: role for role, topic in self.roles.items() if topic}
            self.msgtypes = {t.name: t.msgtype for t in self.source.topics}
            unusable = {
                t: why for t, why in self.source.type_errors.items() if t in self.topic_role
            }
            if unusable:
                raise BagReadError(
                    f'{path}: cannot read the message types of '
                    + '; '.join(f'{t} ({self.msgtypes[t]}): {why}' for t, why in unusable.items())
                )
        except BaseException:
            self.source.close()
            raise
        counts = {t.name: t.count for t in self.source.topics}
        self.total = (
            sum(counts[t] or 0 for t in self.topic_role)
            if all(counts[t] is not None for t in self.topic_role)
            else None
        )
        self.expect_color = self.roles['color'] is not None
        self.error = None
        self.read = 0
        self.synced = 0

    def start(self, replayer: Replayer) -> None:
        replayer.pose_source = 'topic' if self.roles['pose'] else 'tf'
        replayer.pose_type = self.msgtypes[self.roles['pose']] if self.roles['pose'] else None

    def frames(self, replayer: Replayer, bar):
        """The decoded frames, in stream order (the waiting ones flushed at the end)."""
        messages = self.source.messages(list(self.topic_role))
        while True:
            try:
                item = next(messages)
            except StopIteration:
                break
            except Exception as err:  # damaged storage: keep what was read
                self.error = (
                    f'{self.path}: {err if isinstance(err, BagReadError) else repr(err)}'
                    f'; read {self.read} messages and fused '
                    f'{replayer.session.frames_fused} frames before the damage'
                )
                log.error('%s', self.error)
                break
            self.read += 1
            bar.update(1)
            topic, _, raw = item
            try:
                msg = self.source.deserialize(raw, self.msgtypes[topic])
            except Exception:  # noqa: BLE001 - a damaged message: counted, the next one read
                replayer.counts['undecodable messages'] += 1
                continue
            yield from self._decoded(replayer, replayer.add(self.topic_role[topic], msg))
        yield from self._decoded(replayer, replayer.flush())

    def _decoded(self, replayer: Replayer, synced_frames):
        for synced in synced_frames:
            self.synced += 1
            if (self.synced - 1) % self.config.frame_step:
                replayer.counts['frames skipped (frame step)'] += 1
                continue
            frame = replayer.frame(synced)
            if frame is not None:
                yield frame

    def finish(self, replayer: Replayer) -> None:
        replayer.counts['messages read'] = self.read

    def what_was_read(self) -> str:
        return f'read {self.read} messages'

    def run_info(self, replayer: Replayer) -> dict:
        return {
            'bag': os.path.abspath(self.path),
            'reader': self.source.method,
            'topics': self.roles,
            'pose_source': replayer.pose_source,
        }

    def close(self) -> None:
        self.source.close()


class _SensFrames:
    """
    The frame source of a ScanNet ``.sens`` scan: its frames streamed one at a time
    (:func:`revealnet_core.data.scannet.iter_sens_frames`, every ``frame_step``-th), with the
    scan's poses and depth intrinsics; colour resized to the depth resolution (ScanNet's colour
    and depth are registered up to that approximation, as in ``scene_from_scannet``). A frame
    that does not decode is dropped and counted; truncation ends the stream with ``error``.
    """

    unit = 'frame'
    expect_color = True

    def __init__(self, path: str, config: ReplayConfig):
        from revealnet_core.data.scannet import read_sens_header

        self.path = path
        self.config = config
        self.header = read_sens_header(path)  # ValueError naming the file: wrong version, ...
        self.total = -(-self.header.num_frames // config.frame_step)
        self.error = None
        self.read = 0

    def start(self, replayer: Replayer) -> None:
        replayer.pose_source = 'sens'
        replayer.world_frame = replayer.world_frame or 'world'

    def frames(self, replayer: Replayer, bar):
        import cv2
        import numpy as np

        from revealnet_core.data.scannet import iter_sens_frames, orthonormalised, sens_drop_cause
        from revealnet_core.geometry.camera_model import CameraModel

        h = self.header
        camera = CameraModel(h.K_depth, np.zeros(5), 'plumb_bob', h.depth_width, h.depth_height)
        session = replayer.session
        frames = iter_sens_frames(self.path, self.config.frame_step)
        while True:
            try:
                _, sens = next(frames)
            except StopIteration:
                break
            except ValueError as err:  # truncated or corrupt past this point
                self.error = (
                    f'{err}; read {self.read} frames and fused {session.frames_fused} frames '
                    'before the damage'
                )
                log.error('%s', self.error)
                break
            self.read += 1
            bar.update(1)
            session.received('depth')
            session.received('color')
            if sens.T_world_cam is None:
                session.drop('bad_pose', f'frame {sens.index}: invalid pose (-inf) in the scan')
                continue
            T_world_cam = sens.T_world_cam.copy()
            T_world_cam[:3, :3] = orthonormalised(T_world_cam[:3, :3])  # float32 rounding
            try:
                depth_m = sens.depth_m(h)
            except ValueError as err:
                session.drop(sens_drop_cause(err), f'depth: {err}')
                continue
            rgb = None
            try:
                rgb = sens.color_rgb(h)
                if rgb.shape[:2] != depth_m.shape:
                    rgb = cv2.resize(rgb, depth_m.shape[::-1], interpolation=cv2.INTER_AREA)
            except ValueError as err:
                session.drop(sens_drop_cause(err), f'colour: {err}; fusing depth only')
            # .sens timestamps are microseconds; scans without them get 30 Hz stamps
            stamp_ns = sens.timestamp_depth * 1000 or sens.index * 33_333_333
            yield Frame(stamp_ns, depth_m, T_world_cam, camera, color_rgb=rgb)

    def finish(self, replayer: Replayer) -> None:
        replayer.counts['sens frames read'] = self.read

    def what_was_read(self) -> str:
        return f'read {self.read} frames'

    def run_info(self, replayer: Replayer) -> dict:
        h = self.header
        return {
            'sens': os.path.abspath(self.path),
            'reader': f'.sens version {h.version} ({h.sensor_name})',
            'frame_step': self.config.frame_step,
            'frames_in_scan': h.num_frames,
            'pose_source': 'sens',
        }

    def close(self) -> None:
        pass


def is_sens(path: str) -> bool:
    """Whether ``path`` is a ScanNet ``.sens`` file (by its name)."""
    return os.path.isfile(path) and path.lower().endswith('.sens')


def run_replay(
    bag_path: str, out_dir: str, predictor, config: ReplayConfig = ReplayConfig()
) -> ReplayResult:
    """
    Replay ``bag_path`` (a rosbag2 folder or file, a ROS 1 ``.bag``, a ScanNet ``.sens``) into
    ``out_dir`` (see the module docstring).

    Raises ValueError (``BagReadError`` included) when the input cannot be opened, its topics
    cannot be chosen, or nothing could be fused; damage after some frames is returned in
    ``ReplayResult.error`` with the outputs written from the frames read before it.
    """
    import time

    from tqdm import tqdm

    bag_path = os.fspath(bag_path)
    check_output_dir(out_dir, config.out_bag, config.keep_entries)
    scan = None
    if config.scan2cad:  # read before the scan: a wrong file or id fails now
        from revealnet_ros.scan2cad_report import load_scan

        scan = load_scan(config.scan2cad, config.scan_id or scan_id_of(bag_path))
    source = _SensFrames(bag_path, config) if is_sens(bag_path) else _BagFrames(bag_path, config)
    try:
        replayer = Replayer(config, predictor, expect_color=source.expect_color)
        source.start(replayer)
        out_bag = _OutputBag(config.out_bag) if config.out_bag else None
        started = time.perf_counter()
        with tqdm(
            total=source.total, unit=source.unit, desc='replay', disable=not config.progress
        ) as bar:
            for frame in source.frames(replayer, bar):
                if _fuse_one(replayer, frame, out_bag):
                    break
        stream_s = time.perf_counter() - started
        source.finish(replayer)
        error = source.error
        counts = replayer.frame_counts()
        if replayer.session.frames_fused == 0:
            if out_bag is not None:
                out_bag.close()
            raise BagReadError(
                f'{bag_path}: no frame could be fused ({source.what_was_read()}; '
                f'{dict(counts)})' + (f'; {error}' if error else '')
            )
        done = bool(replayer.completions) and (
            replayer.completions[-1]['frames_fused'] == replayer.session.frames_fused
        )
        objects = replayer.objects if done else replayer.complete()
        if out_bag is not None:
            if not done:
                _write_outputs(out_bag, replayer, objects)
            mesh = replayer.session.mesh()
            out_bag.write(
                'mesh',
                replayer.last_stamp_ns,
                mesh_marker_from_trimesh(
                    mesh,
                    replayer.world_frame or 'world',
                    replayer.last_stamp_ns,
                    types=out_bag.types,
                ),
            )
            out_bag.close()
        run = dict(
            source.run_info(replayer),
            world_frame=replayer.world_frame or 'world',
            completions=replayer.completions,
            error=error,
            out_bag=config.out_bag,
            # reading, decoding and fusing (periodic completions included), not the final one
            stream_seconds=round(stream_s, 3),
        )
        report = None
        if scan is not None:
            from revealnet_ros.scan2cad_report import compare_with_scan2cad

            report = compare_with_scan2cad(objects, scan)
            run['scan2cad'] = {k: report[k] for k in ('file', 'scan', 'summary')}
        counts = replayer.frame_counts()
        with replaced_folder(out_dir) as new_dir:  # the previous result stays until complete
            summary = write_results(
                new_dir,
                objects,
                replayer.session.volume,
                replayer.session.keyframe_store.keyframes(),
                frame_counts={k: int(v) for k, v in sorted(counts.items())},
                extra=run,
            )
            if report is not None:
                from revealnet_ros.scan2cad_report import write_report

                write_report(new_dir, report)
            for name in config.keep_entries:
                if os.path.lexists(os.path.join(out_dir, name)):
                    os.rename(os.path.join(out_dir, name), os.path.join(new_dir, name))
        return ReplayResult(objects, summary, counts, error, replayer.session.volume, report)
    finally:
        source.close()


def scan_id_of(path: str) -> str:
    """The ScanNet scan id of a recording's path: ``.../scene0000_00.sens`` -> ``scene0000_00``."""
    name = os.path.basename(os.path.normpath(path))
    return name.split('.', 1)[0] if name else name


def check_output_dir(
    out_dir: str, out_bag: str | None = None, keep_entries: tuple[str, ...] = ()
) -> None:
    """
    Raise ValueError naming the problem when ``out_dir`` cannot take the outputs (a file, under
    a file, not writable, or a folder holding files that are not a replay result, which the
    swap of the whole folder would delete); checked before the bag is read, so a long replay
    never fails at the end. Nothing is created here.
    """
    path = os.path.abspath(out_dir)
    if os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f'--out {out_dir} is a file, not a folder')
    existing = path
    while not os.path.exists(existing):
        existing = os.path.dirname(existing)
    if not os.path.isdir(existing):
        raise ValueError(f'--out {out_dir}: {existing} is a file, not a folder')
    parent = os.path.dirname(path) if existing == path else existing
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(
            f'--out {out_dir}: {parent} is not writable (the result is written beside '
            'the folder and swapped in when complete)'
        )
    if os.path.isdir(path):
        foreign = sorted(
            name
            for name in os.listdir(path)
            if name not in RESULT_ENTRIES + REPORT_ENTRIES
            and name not in keep_entries
            and not (name.startswith('.') and name.endswith('.tmp'))
        )
        if foreign:
            raise ValueError(
                f'--out {out_dir} holds files that are not a replay result '
                f'({", ".join(foreign[:5])}{", ..." if len(foreign) > 5 else ""}); the whole '
                'folder is replaced by the new result: choose a new or empty folder'
            )
    if out_bag:
        bag = os.path.abspath(out_bag)
        if os.path.commonpath([bag, path]) == path:
            raise ValueError(
                f'--out-bag {out_bag} must not be inside --out {out_dir} (the folder is '
                'replaced as a whole)'
            )


def _fuse_one(replayer: Replayer, frame: Frame, out_bag) -> bool:
    """Fuse a frame, run the periodic completion; True when ``max_frames`` is reached."""
    config = replayer.config
    if not replayer.session.fuse(frame):
        return False
    fused = replayer.session.frames_fused
    if config.complete_every and fused % config.complete_every == 0:
        objects = replayer.complete()
        if out_bag is not None:
            _write_outputs(out_bag, replayer, objects)
    return config.max_frames is not None and fused >= config.max_frames


def frame_stats(result: ReplayResult) -> str:
    """One line for the terminal."""
    c = result.counts
    drops = sum(v for k, v in c.items() if k.startswith('dropped'))
    read = (
        f'{c["messages read"]} messages'
        if 'messages read' in c
        else f'{c["sens frames read"]} scan frames'
    )
    return (
        f'{read}, {c["frames fused"]} frames fused '
        f'({c["frames fused without color"]} without colour), {drops} dropped, '
        f'{len(result.objects)} objects'
    )


__all__ = [
    'base_topic',
    'camera_namespace',
    'is_sens',
    'OUTPUT_TOPICS',
    'POSE_SOURCES',
    'ReplayConfig',
    'ReplayResult',
    'Replayer',
    'frame_stats',
    'run_replay',
    'select_topics',
]
