r"""
Offline replay of a recorded bag: fuse, complete, export (``revealnet replay``; no ROS needed).

Messages are deserialised with the rosbags ROS 2 Jazzy typestore, paired by header stamp with the
node's :class:`FrameSynchronizer`, converted into :class:`~revealnet_core.pipeline.Frame`\ s and
handed to the same :class:`~revealnet_core.pipeline.ScanSession` the node uses (validation,
fusion, keyframes, drop counters, completion), completed at the end (and every
``complete_every`` fused frames). Results go to files through :mod:`revealnet_core.io.results`
and, optionally, to an MCAP bag of the node's output topics (its typestore also holds the
project's interfaces, ``revealnet_ros.interfaces.register_bag_types``).

Camera poses (``pose_source``): ``'topic'`` reads a pose topic (PoseStamped, TransformStamped or
Odometry of the camera in the world frame; a pose of another child frame, e.g. ``base_link``, is
composed with the tf extrinsic to the depth frame,
:func:`~revealnet_ros.tf_poses.compose_pose_with_extrinsic`, else dropped as
``pose_frame_mismatch``); ``'tf'`` looks ``world_frame <- depth frame_id`` up at each depth stamp
in ``/tf`` + ``/tf_static`` (:class:`~revealnet_ros.tf_poses.TFPoseSource`, the node's stage),
the frames waiting up to ``tf_wait_s`` of stream time for their transform. ``'auto'``
(the default) is ``'topic'`` when the bag has a pose topic, else ``'tf'``. Either way the tf
topics are read in bag order when the bag has them. With tf poses the world frame defaults to
``'map'`` when the tree has it, else the root of the depth frame's tree (e.g. ``'odom'``).

A bag damaged part way is not fatal: the frames read before the damage are fused and exported and
the result carries an ``error`` naming the file and how much was read.
"""

from collections import Counter
from dataclasses import dataclass, field, replace
import logging
import os
import shutil

from msg_adapters.camera_info import camera_from_info
from msg_adapters.image import decode_drop_cause, depth_m_from_image, rgb_from_image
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
CAMERA_INFO = 'sensor_msgs/msg/CameraInfo'
TF_MESSAGE = 'tf2_msgs/msg/TFMessage'
POSE_TYPES = tuple(POSE_READERS)
ROLES = ('color', 'depth', 'camera_info', 'pose', 'tf', 'tf_static')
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


@dataclass
class ReplayResult:
    objects: list
    summary: dict  # what objects.json holds
    counts: Counter = field(default_factory=Counter)
    error: str | None = None  # damage met while reading the bag
    volume: object = None  # the fused TSDFVolume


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


def _namespace(topic: str | None) -> str:
    return topic.rsplit('/', 1)[0] if topic else ''


def select_topics(topics: list, config: ReplayConfig = ReplayConfig()) -> dict[str, str | None]:
    """
    Map roles ``color``, ``depth``, ``camera_info``, ``pose``, ``tf``, ``tf_static`` to topics.

    Image topics with "depth" in the name are depth candidates, the other Image topics colour
    candidates (several: the one named "color" or "rgb"); several CameraInfo topics: the one
    next to the depth topic, else next to the colour topic; several pose topics (PoseStamped,
    TransformStamped, Odometry): the one named "pose"; TFMessage topics named "...tf_static"
    are ``tf_static`` candidates, the others ``tf`` candidates (several: ``/tf_static``, ``/tf``).
    Overrides in ``config`` win. Colour may be absent (geometry only), and so may tf. The pose
    follows ``config.pose_source``: ``'topic'`` needs a pose topic, ``'tf'`` ignores pose topics
    (``pose`` None) and needs a tf topic, ``'auto'`` takes a pose topic when there is one, else
    tf. Depth and camera info are required. Raises ValueError listing the candidates.
    """
    by_name = {t.name: t for t in topics}
    listing = ', '.join(f'{t.name} ({t.msgtype})' for t in topics) or 'none'
    if config.pose_source == 'tf' and config.pose_topic is not None:
        raise ValueError(f'--pose-topic {config.pose_topic} with --pose-source tf: choose one')
    roles = {
        'color': (config.color_topic, (IMAGE,)),
        'depth': (config.depth_topic, (IMAGE,)),
        'camera_info': (config.camera_info_topic, (CAMERA_INFO,)),
        'pose': (config.pose_topic, POSE_TYPES),
        'tf': (config.tf_topic, (TF_MESSAGE,)),
        'tf_static': (config.tf_static_topic, (TF_MESSAGE,)),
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
    images = [t for t in topics if t.msgtype == IMAGE and t.name not in chosen.values()]
    if 'depth' not in chosen:
        chosen['depth'] = _pick(
            'depth',
            [t for t in images if _has(t.name, 'depth')],
            lambda n: not _has(n, 'color', 'rgb'),
        )
    if 'color' not in chosen:
        chosen['color'] = _pick(
            'color',
            [t for t in images if not _has(t.name, 'depth') and t.name != chosen['depth']],
            lambda n: _has(n, 'color', 'colour', 'rgb'),
        )
    if 'camera_info' not in chosen:
        infos = [t for t in topics if t.msgtype == CAMERA_INFO]
        for anchor in (chosen['depth'], chosen['color']):
            near = [t for t in infos if _namespace(t.name) == _namespace(anchor)]
            if len(infos) > 1 and len(near) == 1:
                chosen['camera_info'] = near[0].name
                break
        else:
            chosen['camera_info'] = _pick('camera info', infos, lambda n: False)
    for role in ('depth', 'camera_info'):
        if chosen[role] is None:
            raise ValueError(f'no {role.replace("_", " ")} topic in the bag; topics: {listing}')
    tfs = [t for t in topics if t.msgtype == TF_MESSAGE and t.name not in chosen.values()]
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
    """Feeds the messages of one bag into a :class:`ScanSession`; :func:`run_replay` drives it."""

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
        frames = []
        for stamp, depth, T_world_cam in update.ready:
            frames += self.sync.add_pose(stamp, T_world_cam)
            frames += self.sync.add_depth(stamp, depth)
        return self._synced(frames)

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

    def fuse(self, synced) -> bool:
        """Decode and fuse one synced frame; False (and counted) when it had to be dropped."""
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
                return False
        try:
            depth_m = depth_m_from_image(synced.depth)
        except ValueError as err:
            self.session.drop(decode_drop_cause(err), f'depth image: {err}')
            return False
        rgb = None
        if synced.color is not None:
            try:
                rgb = rgb_from_image(synced.color)
            except ValueError as err:
                self.session.drop(
                    decode_drop_cause(err), f'colour image: {err}; fusing depth only'
                )
        frame = Frame(synced.stamp_ns, depth_m, T_world_cam, self.camera, color_rgb=rgb)
        return self.session.fuse(frame)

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


def run_replay(
    bag_path: str, out_dir: str, predictor, config: ReplayConfig = ReplayConfig()
) -> ReplayResult:
    """
    Replay ``bag_path`` into ``out_dir`` (see the module docstring).

    Raises ValueError (``BagReadError`` included) when the bag cannot be opened, its topics
    cannot be chosen, or nothing could be fused; damage after some frames is returned in
    ``ReplayResult.error`` with the outputs written from the frames read before it.
    """
    from rosbags.typesys import get_typestore, Stores
    from tqdm import tqdm

    check_output_dir(out_dir, config.out_bag, config.keep_entries)
    source = open_bag(bag_path)
    if getattr(source, 'fallback_reason', None):
        log.warning(
            '%s: %s; scanning the storage files directly', bag_path, source.fallback_reason
        )
    try:
        roles = select_topics(source.topics, config)
        topic_role = {topic: role for role, topic in roles.items() if topic}
        msgtypes = {t.name: t.msgtype for t in source.topics}
        typestore = get_typestore(Stores.ROS2_JAZZY)
        replayer = Replayer(config, predictor, expect_color=roles['color'] is not None)
        replayer.pose_source = 'topic' if roles['pose'] else 'tf'
        replayer.pose_type = msgtypes[roles['pose']] if roles['pose'] else None
        out_bag = _OutputBag(config.out_bag) if config.out_bag else None
        counts = {t.name: t.count for t in source.topics}
        total = (
            sum(counts[t] or 0 for t in topic_role)
            if all(counts[t] is not None for t in topic_role)
            else None
        )
        read = 0
        error = None
        stop = False
        messages = source.messages(list(topic_role))
        with tqdm(total=total, unit='msg', desc='replay', disable=not config.progress) as bar:
            while not stop:
                try:
                    item = next(messages)
                except StopIteration:
                    break
                except Exception as err:  # damaged storage: keep what was read
                    error = (
                        f'{bag_path}: {err if isinstance(err, BagReadError) else repr(err)}'
                        f'; read {read} messages and fused '
                        f'{replayer.session.frames_fused} frames before the damage'
                    )
                    log.error('%s', error)
                    break
                read += 1
                bar.update(1)
                topic, _, raw = item
                try:
                    msg = typestore.deserialize_cdr(raw, msgtypes[topic])
                except Exception:
                    replayer.counts['undecodable messages'] += 1
                    continue
                for frame in replayer.add(topic_role[topic], msg):
                    stop = _fuse_one(replayer, frame, out_bag)
                    if stop:
                        break
            if not stop:
                for frame in replayer.flush():
                    if _fuse_one(replayer, frame, out_bag):
                        break
        replayer.counts['messages read'] = read
        counts = replayer.frame_counts()
        if replayer.session.frames_fused == 0:
            if out_bag is not None:
                out_bag.close()
            raise BagReadError(
                f'{bag_path}: no frame could be fused (read {read} messages; '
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
        run = {
            'bag': os.path.abspath(bag_path),
            'reader': source.method,
            'topics': roles,
            'pose_source': replayer.pose_source,
            'world_frame': replayer.world_frame or 'world',
            'completions': replayer.completions,
            'error': error,
            'out_bag': config.out_bag,
        }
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
            for name in config.keep_entries:
                if os.path.lexists(os.path.join(out_dir, name)):
                    os.rename(os.path.join(out_dir, name), os.path.join(new_dir, name))
        return ReplayResult(objects, summary, counts, error, replayer.session.volume)
    finally:
        source.close()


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
            if name not in RESULT_ENTRIES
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


def _fuse_one(replayer: Replayer, frame, out_bag) -> bool:
    """Fuse a frame, run the periodic completion; True when ``max_frames`` is reached."""
    config = replayer.config
    if not replayer.fuse(frame):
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
    return (
        f'{c["messages read"]} messages, {c["frames fused"]} frames fused '
        f'({c["frames fused without color"]} without colour), {drops} dropped, '
        f'{len(result.objects)} objects'
    )


__all__ = [
    'OUTPUT_TOPICS',
    'POSE_SOURCES',
    'ReplayConfig',
    'ReplayResult',
    'Replayer',
    'frame_stats',
    'run_replay',
    'select_topics',
]
