"""
The ``revealnet`` ROS 2 node: fuses RGB-D frames into a TSDF and completes the scanned objects.

Inputs (relative names, remap them): ``color/image``, ``depth/image`` (16UC1 mm or 32FC1 m), or
with ``image_transport.color`` / ``image_transport.depth`` ``compressed`` image_transport's
``color/image/compressed`` (JPEG / PNG) / ``depth/image/compressedDepth`` (compressedDepth or a
16-bit PNG) ``CompressedImage`` topics (named after the remapped ``color/image`` /
``depth/image``), ``color/camera_info``, ``depth/camera_info``, and the camera pose: with
``pose_source`` ``tf`` (default) from ``/tf`` + ``/tf_static``, ``world_frame`` <- the depth
image's ``header.frame_id`` at its stamp (:class:`revealnet_ros.tf_poses.TFPoseSource`: a frame
waits up to ``tf_wait_s`` for its transform); with ``topic`` from ``pose`` (``T_world_cam`` of the
depth camera's optical frame in ``world_frame``; PoseStamped, TransformStamped or Odometry per
``pose_type``; a pose of another child frame is composed with the tf extrinsic). Colour must be
registered to depth (same size, e.g. RealSense ``aligned_depth_to_color``).
Depth intrinsics come from ``depth/camera_info`` when it has been received, otherwise from
``color/camera_info`` when its size matches the depth image; else the frame is dropped as
``missing_camera_info``. Depth without colour still fuses geometry.

Outputs, in ``world_frame`` and stamped with the newest fused frame's stamp: ``~/detections``
(vision_msgs/Detection3DArray, ``id`` = the persistent object id) and ``~/label_info`` (latched
class names), ``moveit_msgs/CollisionObject`` on ``collision_object_topic`` (``revealnet/<id>``:
ADD for new and changed objects, REMOVE for objects gone and on ``~/reset``), ``~/objects/markers``
(MarkerArray), ``~/objects/points`` (PointCloud2), ``~/scene/mesh`` (TRIANGLE_LIST Marker), and
``/diagnostics``. Object ids persist across completions (``tracking.*``) and across ``~/save`` and
a restart. Services (std_srvs/Trigger): ``~/complete`` (the response message is the JSON summary
of the objects), ``~/reset`` and ``~/save`` (writes ``volume_path`` and its object tracks; a node
started with an existing ``volume_path`` resumes).

The node is a thin adapter over :class:`revealnet_core.pipeline.ScanSession`: messages ->
arrays (``msg_adapters``) -> ``FrameSynchronizer`` -> :class:`~revealnet_core.pipeline.Frame` ->
``ScanSession.fuse``; ``~/complete`` -> ``ScanSession.complete`` -> messages. Every check of a
frame (camera, sizes, depth range, pose, memory cap) and every drop counter lives in the session,
shared with ``revealnet replay``.

Parameters (``revealnet_ros.node_config``): dotted names of the composed configs (``tsdf.*``,
``keyframes.*``, ``fusion.*``, ``sync.*``, ``inference.*``) and the node's own; each declared with
its range and read-only flag. The ``inference.*`` post-processing parameters are live (``ros2
param set`` applies them at the next completion), and so are ``complete_rate_hz``,
``periodic_completion`` and ``tsdf.min_depth_m`` / ``tsdf.max_depth_m``; the others are
read-only.

Threads: one SingleThreadedExecutor runs every ROS callback; subscription callbacks only convert
and queue (a bounded queue, the newest frames kept). Fusion runs in its own thread, woken when
frames are queued; completion, the mesh and ``~/save`` run in a second worker thread, and the
``~/complete`` / ``~/save`` callbacks are coroutines that await the worker's result, in their own
callback group (a pending coroutine holds its group; in the default one it would keep every
subscription waiting), so inputs keep flowing and services answer while frames are fused and
while the network runs; with ``network_process`` the network runs in a child process. (rclpy's
MultiThreadedExecutor spends a core on its own bookkeeping at 30 Hz RGB-D and drops most frames;
see bench/node.py.) The fusion kernels and torch release the GIL. The session's lock is held while
a frame is integrated and while the network input is copied, never while the network runs.
"""

from collections import deque
from dataclasses import dataclass
import json
import os
import queue
import sys
import threading
import time
import traceback

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TransformStamped
from moveit_msgs.msg import CollisionObject
from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage
import torch
from vision_msgs.msg import Detection3DArray, LabelInfo
from visualization_msgs.msg import Marker, MarkerArray

from msg_adapters import (
    camera_from_info,
    depth_m_from_image,
    header_stamp_ns,
    marker_array_from_objects,
    matrix_from_odometry,
    matrix_from_pose_stamped,
    matrix_from_transform_stamped,
    mesh_marker_from_trimesh,
    point_cloud_from_objects,
    rgb_from_image,
)
from msg_adapters.cdr import cdr_types, serialize
from msg_adapters.collision import collision_object_from_object, collision_remove
from msg_adapters.compressed import depth_m_from_compressed, rgb_from_compressed
from msg_adapters.detections import detection3d_array_from_objects, label_info_from_classes
from msg_adapters.image import decode_drop_cause
from revealnet_core.geometry.camera_model import CameraModel
from revealnet_core.pipeline import (
    Completion,
    CompletionError,
    Frame,
    ScanSession,
    SessionConfig,
)
from revealnet_ros.diagnostics import diagnostic_array_from_snapshot
from revealnet_ros.frame_sync import FrameSynchronizer, SyncedFrame
from revealnet_ros.node_config import (
    help_text,
    NodeConfig,
    parameter_descriptor,
    parameter_table,
)
from revealnet_ros.tf_poses import compose_pose_with_extrinsic, PoseFrameError, TFPoseSource

NODE_NAME = 'revealnet'


@dataclass
class DepthImage:
    """A converted depth image waiting in the synchroniser for its pose (and colour)."""

    stamp_ns: int
    depth_m: np.ndarray  # (H, W) float32 metres, 0 = invalid
    frame_id: str
    arrival_s: float  # time.monotonic() when the message arrived


def warm_up_fusion(config: SessionConfig) -> None:
    """Fuse a tiny frame into a throwaway session: loads (or compiles) the fusion kernels now."""
    K = np.array([[8.0, 0.0, 3.5], [0.0, 8.0, 3.5], [0.0, 0.0, 1.0]])
    tsdf = config.tsdf
    depth = np.full((8, 8), (tsdf.min_depth_m + tsdf.max_depth_m) / 2, np.float32)
    camera = CameraModel(K, np.zeros(5), 'plumb_bob', 8, 8)
    frame = Frame(0, depth, np.eye(4), camera, color_rgb=np.zeros((8, 8, 3), np.uint8))
    ScanSession(config).fuse(frame)  # a dropped warm-up frame (tiny memory cap) is harmless


def declare_config(node) -> NodeConfig:
    """Declare every parameter of the table (with its descriptor) and build the frozen config."""
    table = parameter_table()
    node.declare_parameters('', [(p.name, p.default, parameter_descriptor(p)) for p in table])
    return NodeConfig.from_values({p.name: node.get_parameter(p.name).value for p in table})


def build_predictor(config: NodeConfig):
    """
    The network predictor of ``config``; raises with the reason when it cannot be built.

    ``untrained_model`` gives the small seeded random network of ``untrained_predictor``;
    otherwise ``inference.weights_path`` ('' = shipped) is loaded. The model's voxel size must be
    the volume's, or every completion would fail: that is an error here, at start-up.
    """
    from revealnet_core import inference

    if config.network_process:  # the network's memory, threads and crashes stay out of the node
        from revealnet_core.inference.process import ProcessPredictor

        predictor = ProcessPredictor(
            config.inference, untrained=config.untrained_model, threads=config.torch_threads
        )
        model_voxel_m = predictor.voxel_size_m
    else:
        if config.untrained_model:
            predictor = inference.untrained_predictor(device=config.inference.device)
            predictor.config = config.inference
        else:
            predictor = inference.RevealNetPredictor(config.inference)
        model_voxel_m = float(predictor.model.config.voxel_size_m)
    voxel_m = config.session.tsdf.voxel_size_m
    if abs(model_voxel_m - voxel_m) > 0.01 * model_voxel_m:
        raise ValueError(
            f'the network works at voxel_size_m={model_voxel_m}, the node is set to {voxel_m}'
        )
    return predictor


# image_transport's sub-topic of each compressed stream: <base>/compressed, <base>/compressedDepth
COMPRESSED_SUFFIX = {'color': 'compressed', 'depth': 'compressedDepth'}


def image_input(node, stream: str, transport: str):
    """
    ``(message type, topic, decode)`` of the ``stream`` ('color' / 'depth') images for an
    ``image_transport.<stream>`` value: ``raw`` is ``sensor_msgs/Image`` on ``<stream>/image``,
    ``compressed`` a ``CompressedImage`` on image_transport's name for it,
    ``<stream>/image/compressed`` (colour) or ``<stream>/image/compressedDepth`` (depth), formed
    from the resolved (remapped) ``<stream>/image`` as image_transport does.
    """
    base = f'{stream}/image'
    if transport == 'raw':
        return Image, base, rgb_from_image if stream == 'color' else depth_m_from_image
    if transport != 'compressed':
        raise ValueError(f'image_transport.{stream} must be raw or compressed, got {transport!r}')
    topic = f'{node.resolve_topic_name(base)}/{COMPRESSED_SUFFIX[stream]}'
    return (
        CompressedImage,
        topic,
        rgb_from_compressed if stream == 'color' else depth_m_from_compressed,
    )


def pose_reader(pose_type: str):
    """``(message type, reader -> T_world_cam (4, 4))`` of a ``pose_type`` parameter value."""
    readers = {
        'pose_stamped': (PoseStamped, matrix_from_pose_stamped),
        'transform_stamped': (TransformStamped, matrix_from_transform_stamped),
        'odometry': (Odometry, matrix_from_odometry),
    }
    if pose_type not in readers:
        raise ValueError(f'pose_type must be one of {sorted(readers)}, got {pose_type!r}')
    return readers[pose_type]


class RevealNetNode(Node):
    """Thin ROS shell over a :class:`ScanSession` (see the module docstring)."""

    def __init__(self, **node_kwargs):
        super().__init__(NODE_NAME, **node_kwargs)
        self.config = cfg = declare_config(self)
        if cfg.torch_threads > 0:
            torch.set_num_threads(cfg.torch_threads)
        self._input_lock = threading.Lock()  # synchroniser, camera infos, queue
        self._queue: deque[Frame] = deque()
        self._frames_queued = threading.Condition(self._input_lock)  # wakes the fusion thread
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()  # for the worker thread
        self._jobs_pending: set[str] = set()  # periodic jobs queued (not queued twice)
        self._stopping = False
        self._camera_info: dict[str, CameraModel] = {}  # 'color' / 'depth'
        self._last_snapshot = None
        self._tracebacks_logged: set[tuple[str, str]] = set()
        self._unreadable_volume: str | None = None  # why volume_path failed to load
        self._last_input_s = time.monotonic()  # newest image / pose / tf arrival (wall time)

        warm_up_fusion(cfg.session)
        self.session = ScanSession(cfg.session, warn=self.get_logger().warning)
        self._resume()
        self._sync = FrameSynchronizer(cfg.sync)
        self._tf = TFPoseSource(cfg.tf, cfg.world_frame)  # poses (tf) and extrinsics (topic)
        self._depth_frame_id = ''  # the depth images' frame (to check topic poses against)
        try:
            self.session.predictor = build_predictor(cfg)
        except Exception as e:  # noqa: BLE001 - any load failure keeps the node fusing
            reason = f'{type(e).__name__}: {e}'
            self.session.stats.set_model_error(reason)
            self.get_logger().error(
                f'could not load the network ({reason}); fusing only, ~/complete will '
                'answer success=False until the node is restarted with usable weights'
            )
        self.add_on_set_parameters_callback(self._on_set_parameters)

        reliability = (
            ReliabilityPolicy.BEST_EFFORT
            if cfg.input_qos_reliability == 'best_effort'
            else ReliabilityPolicy.RELIABLE
        )
        input_qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=cfg.input_qos_depth,
            reliability=reliability,
            durability=DurabilityPolicy.VOLATILE,
        )
        latched = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        pose_msg_type, self._pose_reader = pose_reader(cfg.pose_type)
        # Creation order is the executor's order within one wait: poses and camera infos are
        # taken before the images of the same instant when callbacks lag behind.
        guard = self._guarded

        def sub(msg_type, topic, callback):
            self.create_subscription(msg_type, topic, guard(callback, topic), input_qos)

        tf_qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE
        )  # tf2_ros's listener QoS; /tf_static latched like its static broadcasters
        tf_static_qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=100,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.create_subscription(
            TFMessage, '/tf', guard(lambda m: self._on_tf(m, False), '/tf'), tf_qos
        )
        self.create_subscription(
            TFMessage,
            '/tf_static',
            guard(lambda m: self._on_tf(m, True), '/tf_static'),
            tf_static_qos,
        )
        if cfg.pose_source == 'topic':
            sub(pose_msg_type, 'pose', self._on_pose)
        sub(CameraInfo, 'color/camera_info', lambda m: self._on_camera_info(m, 'color'))
        sub(CameraInfo, 'depth/camera_info', lambda m: self._on_camera_info(m, 'depth'))
        transports = cfg.image_transport
        color_type, color_topic, self._decode_color = image_input(self, 'color', transports.color)
        depth_type, depth_topic, self._decode_depth = image_input(self, 'depth', transports.depth)
        sub(color_type, color_topic, self._on_color)
        sub(depth_type, depth_topic, self._on_depth)

        self._markers_pub = self.create_publisher(MarkerArray, '~/objects/markers', latched)
        self._points_pub = self.create_publisher(PointCloud2, '~/objects/points', latched)
        self._mesh_pub = self.create_publisher(Marker, '~/scene/mesh', latched)
        self._detections_pub = self.create_publisher(Detection3DArray, '~/detections', latched)
        self._label_info_pub = self.create_publisher(LabelInfo, '~/label_info', latched)
        self._collision_pub = None
        if cfg.collision_object_topic:
            self._collision_pub = self.create_publisher(
                CollisionObject,
                cfg.collision_object_topic,
                QoSProfile(
                    history=HistoryPolicy.KEEP_LAST,
                    depth=100,
                    reliability=ReliabilityPolicy.RELIABLE,
                ),
            )
        self._label_info_pub.publish(
            serialize(
                label_info_from_classes(
                    cfg.world_frame,
                    self.get_clock().now().nanoseconds,
                    threshold=cfg.inference.detection.score_threshold,
                    types=cdr_types(),
                )
            )
        )
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)

        # The awaiting service coroutines get their own group: a pending coroutine holds its
        # callback group, and in the node's default (mutually exclusive) group it would keep
        # every subscription from running until the network finished (frames lost by DDS).
        awaiting = ReentrantCallbackGroup()
        self.create_service(Trigger, '~/complete', self._on_complete, callback_group=awaiting)
        self.create_service(Trigger, '~/reset', guard(self._on_reset, '~/reset'))
        self.create_service(Trigger, '~/save', self._on_save, callback_group=awaiting)

        self._complete_timer = None
        self._set_complete_rate(cfg.complete_rate_hz)
        if cfg.mesh_rate_hz > 0:
            self.create_timer(
                1.0 / cfg.mesh_rate_hz,
                guard(lambda: self._submit(self.publish_mesh, 'mesh'), 'mesh timer'),
            )
        self.create_timer(
            1.0 / cfg.diagnostics_rate_hz, guard(self.publish_diagnostics, 'diagnostics timer')
        )
        if cfg.stream_idle_flush_s > 0:
            self.create_timer(
                min(0.25, cfg.stream_idle_flush_s / 2),
                guard(self._flush_if_idle, 'idle flush timer'),
            )

        self._threads = [
            threading.Thread(target=self._fusion_loop, name='revealnet-fusion', daemon=True),
            threading.Thread(target=self._worker_loop, name='revealnet-worker', daemon=True),
        ]
        for thread in self._threads:
            thread.start()
        self.get_logger().info(
            f'revealnet ready: voxel {cfg.session.tsdf.voxel_size_m} m, '
            f'fusion on {cfg.session.fusion.device}, network on {cfg.inference.device}, '
            f'model {"ok" if self.session.predictor is not None else "UNAVAILABLE"}, '
            f'{self.session.frames_fused} frames in the volume'
        )

    # ---------------------------------------------------------------- helpers
    def _drop(self, cause: str, text: str, n: int = 1) -> None:
        """Count a dropped input by cause and log it, throttled per cause."""
        self.session.drop(cause, text, n)

    def _guarded(self, callback, where: str):
        """
        ``callback`` behind a last-resort handler: an exception that escaped it is counted as
        ``internal_error`` (its traceback logged once per place and type), the input is dropped,
        and the executor, the volume and the node go on. A service callback answers
        success=False. A callback that fails once the node's context has shut down (a timer
        racing ``rclpy.shutdown``: "publisher's context is invalid") is no error and is dropped.
        """

        def guarded(*args):
            try:
                return callback(*args)
            except Exception as e:  # noqa: BLE001 - nothing may reach the executor
                if not self.context.ok():  # shutting down: nothing left to publish to
                    return None
                key = (where, type(e).__name__)
                if key not in self._tracebacks_logged:
                    self._tracebacks_logged.add(key)
                    self.get_logger().error(f'{where}: {traceback.format_exc()}')
                self._drop('internal_error', f'{where}: {type(e).__name__}: {e}')
                if len(args) == 2 and hasattr(args[1], 'success'):  # (request, response)
                    args[1].success, args[1].message = False, f'{type(e).__name__}: {e}'
                    return args[1]
                return None

        return guarded

    def _now_msg(self):
        return self.get_clock().now().to_msg()

    def _resume(self) -> None:
        path = self.config.volume_path
        if not path:
            return
        if not os.path.exists(path):
            self.get_logger().info(f'volume_path {path} does not exist yet; ~/save writes it')
            return
        try:
            frames, keyframes = self.session.resume(path)
        except Exception as e:  # noqa: BLE001 - a bad file must not kill the node
            self._unreadable_volume = f'{type(e).__name__}: {e}'
            self.get_logger().error(
                f'could not resume from {path}: {e}; starting empty, and ~/save will not '
                'overwrite that file (move it away or set another volume_path)'
            )
            return
        self.get_logger().info(f'resumed from {path}: {frames} frames, {keyframes} keyframes')

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Apply live parameters (read-only ones are refused by rclpy before this is called)."""
        values = self.config.values()
        values.update({p.name: p.value for p in params})
        try:
            config = NodeConfig.from_values(values)
        except ValueError as e:
            return SetParametersResult(successful=False, reason=str(e))
        old, self.config = self.config, config
        self.session.set_inference_config(config.inference)
        tsdf = config.session.tsdf
        if (tsdf.min_depth_m, tsdf.max_depth_m) != (
            old.session.tsdf.min_depth_m,
            old.session.tsdf.max_depth_m,
        ):
            self.session.set_depth_range(tsdf.min_depth_m, tsdf.max_depth_m)
        if config.complete_rate_hz != old.complete_rate_hz:
            self._set_complete_rate(config.complete_rate_hz)
        return SetParametersResult(successful=True)

    def _set_complete_rate(self, rate_hz: float) -> None:
        """(Re)start the periodic completion at ``rate_hz``; 0 stops it."""
        if self._complete_timer is not None:
            self.destroy_timer(self._complete_timer)
            self._complete_timer = None
        if rate_hz > 0:
            self._complete_timer = self.create_timer(
                1.0 / rate_hz,
                self._guarded(
                    lambda: self._submit(self._complete_if_ready, 'periodic completion'), 'timer'
                ),
            )

    # ---------------------------------------------------------------- callbacks
    def _on_camera_info(self, msg, which: str) -> None:
        try:
            camera = camera_from_info(msg)
        except ValueError as e:
            self._drop('bad_camera_info', f'{which}/camera_info: {e}')
            return
        with self._input_lock:
            self._camera_info[which] = camera

    def _decoded(self, stream: str, decode, msg):
        """Count a ``stream`` image and decode it; None (dropped, counted) on failure."""
        self._last_input_s = time.monotonic()
        self.session.received(stream)
        try:
            return decode(msg)
        except ValueError as e:
            self._drop(decode_drop_cause(e), f'{stream}/image: {e}')
        return None

    def _on_depth(self, msg) -> None:
        arrival_s = time.monotonic()
        depth_m = self._decoded('depth', self._decode_depth, msg)
        if depth_m is None:
            return
        image = DepthImage(header_stamp_ns(msg), depth_m, msg.header.frame_id, arrival_s)
        with self._input_lock:
            self._depth_frame_id = image.frame_id
            if self.config.pose_source == 'tf':  # wait for world <- frame_id at the stamp
                self._with_tf_poses(self._tf.add_depth(image.stamp_ns, image.frame_id, image))
            else:
                self._queue_synced(self._sync.add_depth(image.stamp_ns, image))

    def _on_tf(self, msg, static: bool) -> None:
        if not static:
            self._last_input_s = time.monotonic()
        with self._input_lock:
            self._with_tf_poses(self._tf.add_tf(msg, static))

    def _with_tf_poses(self, update) -> None:
        """Count the tf stage's drops; hand its ready frames with their pose to the
        synchroniser (``_input_lock`` held)."""
        update.report(self._drop)
        self._queue_synced(update.to_synchronizer(self._sync))

    def _on_color(self, msg) -> None:
        rgb = self._decoded('color', self._decode_color, msg)
        if rgb is not None:
            with self._input_lock:
                self._queue_synced(self._sync.add_color(header_stamp_ns(msg), rgb))

    def _on_pose(self, msg) -> None:
        self._last_input_s = time.monotonic()
        self.session.received('pose')
        frame_id = msg.header.frame_id
        if frame_id and frame_id.lstrip('/') != self.config.world_frame:
            self._drop(
                'pose_frame_mismatch',
                f'pose in frame {frame_id!r}, expected {self.config.world_frame!r} '
                '(publish the pose in world_frame, or use pose_source tf)',
            )
            return
        try:
            T = self.session.valid_pose(self._pose_reader(msg))
        except ValueError as e:
            self._drop('bad_pose', f'pose: {e}')
            return
        if T is None:
            return
        stamp_ns = header_stamp_ns(msg)
        with self._input_lock:
            try:  # a pose of another frame (e.g. base_link) composed with the tf extrinsic
                T = compose_pose_with_extrinsic(
                    T, getattr(msg, 'child_frame_id', ''), self._depth_frame_id, self._tf.buffer
                )
            except PoseFrameError as e:
                self._drop('pose_frame_mismatch', str(e))
                return
            self._queue_synced(self._sync.add_pose(stamp_ns, T))

    def _flush_if_idle(self) -> None:
        """
        Once no input has arrived for ``stream_idle_flush_s``, resolve the depth frames still
        waiting (stream time stopped, so their colour / pose / tf waits would never run out):
        the tf stage's last lookup, then the synchroniser's, as at the end of a bag.
        """
        if time.monotonic() - self._last_input_s < self.config.stream_idle_flush_s:
            return
        with self._input_lock:
            if not (self._sync.pending or self._tf.pending):
                return
            if self.config.pose_source == 'tf':
                self._with_tf_poses(self._tf.flush())
            self._queue_synced(self._sync.flush())

    def _queue_synced(self, frames: list[SyncedFrame]) -> None:
        """Count new synchroniser drops and queue its frames for fusion (``_input_lock`` held)."""
        jumps = self._sync.report_drops(self._drop, self.get_logger().warning)
        if jumps:
            self.session.stats.time_jumped(jumps)
        for synced in frames:
            depth: DepthImage = synced.depth
            if len(self._queue) >= self.config.queue_size:
                self._queue.popleft()
                self._drop('queue_full', 'fusion is behind; dropped the oldest frame')
            self._queue.append(
                Frame(
                    depth.stamp_ns,
                    depth.depth_m,
                    synced.T_world_cam,
                    color_rgb=synced.color,
                    arrival_s=depth.arrival_s,
                )
            )
        if frames:
            self._frames_queued.notify()

    # ---------------------------------------------------------------- threads
    def _fusion_loop(self) -> None:
        """The fusion thread: fuse queued frames, oldest first, until the node stops."""
        while True:
            with self._input_lock:
                while not self._queue and not self._stopping:
                    self._frames_queued.wait()
                if self._stopping:
                    return
                frame = self._queue.popleft()
                frame.camera = self._camera_info.get('depth')
                frame.color_camera = self._camera_info.get('color')
            self.session.fuse(frame)  # validates, counts and logs its own drops

    def _worker_loop(self) -> None:
        """The worker thread: completion, mesh and save jobs, in order, until the node stops."""
        while True:
            job = self._jobs.get()
            if job is None:
                return
            fn, key, future = job
            with self._input_lock:
                self._jobs_pending.discard(key)
                stopping = self._stopping
            try:
                result = (False, 'the node is shutting down') if stopping else fn()
            except Exception as e:  # noqa: BLE001 - report, keep the worker alive
                if not self.context.ok():  # shut down meanwhile: publishing fails
                    return
                self.get_logger().error(f'{key} failed: {type(e).__name__}: {e}')
                result = (False, f'{key} failed: {type(e).__name__}: {e}')
            if future is not None:
                future.set_result(result)

    def _submit(self, fn, key: str) -> None:
        """Queue a periodic job for the worker unless one of the same ``key`` is waiting."""
        with self._input_lock:
            if key in self._jobs_pending:
                return
            self._jobs_pending.add(key)
        self._jobs.put((fn, key, None))

    def _in_worker(self, fn, key: str) -> Future:
        """Run ``fn`` (returning (success, message)) in the worker; a Future of its result."""
        future = Future(executor=self.executor)
        future.add_done_callback(lambda _: None)  # setting the result wakes the executor
        self._jobs.put((fn, key, future))
        return future

    def destroy_node(self):
        """Stop the fusion and worker threads (a frame being fused is finished), then the node."""
        with self._input_lock:
            self._stopping = True
            self._frames_queued.notify_all()
        self._jobs.put(None)
        for thread in getattr(self, '_threads', ()):
            thread.join(timeout=30)
        predictor = getattr(getattr(self, 'session', None), 'predictor', None)
        if hasattr(predictor, 'close'):
            predictor.close()  # the network process
        return super().destroy_node()

    # ---------------------------------------------------------------- completion
    def complete(self, live: bool = False) -> tuple[bool, str]:
        """
        Run the network on the fused volume, publish the objects; (success, message).

        ``live``: only where the volume changed (``ScanSession.complete_live``); nothing is
        published when nothing changed, and the mesh is left to ``mesh_rate_hz``.
        """
        try:
            completion = self.session.complete_live() if live else self.session.complete()
        except CompletionError as e:
            if e.cause == 'completion_failed':
                self.get_logger().error(str(e))
            return False, str(e)
        if live and len(completion.region.tiles) == 0:
            return True, json.dumps(completion.summary(self.config.world_frame))
        self.publish_objects(completion)
        if not live:
            self._submit(self.publish_mesh, 'mesh')  # the surface follows, after this call
        return True, json.dumps(completion.summary(self.config.world_frame))

    def _data_stamp_ns(self, stamp_ns: int | None = None) -> int:
        """Outputs carry the stamp of the data they describe: ``stamp_ns``, else the newest
        fused frame's, else (a resumed volume, nothing fused since) now."""
        for candidate in (stamp_ns, self.session.newest_stamp_ns):
            if candidate is not None:
                return int(candidate)
        return self.get_clock().now().nanoseconds

    def publish_objects(self, completion) -> None:
        """The objects of ``completion`` on every output, stamped with its data's stamp."""
        objects = completion.objects
        stamp_ns = self._data_stamp_ns(completion.stamp_ns)
        frame = self.config.world_frame
        # CDR bytes from numpy: rclpy message objects would hold the GIL for every voxel.
        cdr = cdr_types()
        self._markers_pub.publish(
            serialize(marker_array_from_objects(objects, frame, stamp_ns, types=cdr))
        )
        self._points_pub.publish(
            serialize(point_cloud_from_objects(objects, frame, stamp_ns, types=cdr))
        )
        self._detections_pub.publish(
            serialize(detection3d_array_from_objects(objects, frame, stamp_ns, types=cdr))
        )
        tracks = completion.tracks
        if self._collision_pub is None or tracks is None:
            return
        changed = set(tracks.added) | set(tracks.updated)
        for obj in objects:  # ADD replaces an object of the same id in MoveIt's scene
            if obj.id in changed:
                self._collision_pub.publish(
                    serialize(
                        collision_object_from_object(
                            obj,
                            frame,
                            stamp_ns,
                            max_triangles=self.config.collision_mesh_max_triangles,
                            types=cdr,
                        )
                    )
                )
        self._remove_collision_objects(tracks.removed, stamp_ns)

    def _remove_collision_objects(self, ids, stamp_ns: int) -> None:
        if self._collision_pub is None:
            return
        for object_id in ids:
            self._collision_pub.publish(
                serialize(
                    collision_remove(
                        object_id, self.config.world_frame, stamp_ns, types=cdr_types()
                    )
                )
            )

    async def _on_complete(self, request, response):
        response.success, response.message = await self._in_worker(self.complete, 'complete')
        return response

    def _complete_if_ready(self) -> None:
        """The periodic completion: only once something is fused and the model loaded."""
        if self.session.frames_fused > 0 and self.session.predictor is not None:
            self.complete(live=self.config.periodic_completion == 'live')

    def publish_mesh(self) -> None:
        """Publish the fused surface (the session copies the volume under its lock)."""
        mesh = self.session.mesh(margin_voxels=1)
        if mesh is None or len(mesh.faces) == 0:
            return
        self._mesh_pub.publish(
            serialize(
                mesh_marker_from_trimesh(
                    mesh,
                    self.config.world_frame,
                    self._data_stamp_ns(),
                    max_triangles=self.config.mesh_max_triangles,
                    types=cdr_types(),
                )
            )
        )

    # ---------------------------------------------------------------- services
    def _on_reset(self, request, response):
        with self._input_lock:
            self._queue.clear()
            self._sync.reset()
            self._tf.reset()  # waiting frames and /tf history; /tf_static stays
        removed = self.session.reset()
        stamp_ns = self.get_clock().now().nanoseconds
        self.publish_objects(Completion([], 0, stamp_ns, 0.0))  # empty latched outputs
        self._remove_collision_objects(removed, stamp_ns)
        response.success = True
        response.message = (
            f'volume, keyframes and objects cleared ({len(removed)} objects removed)'
        )
        self.get_logger().info(f'reset: {response.message}')
        return response

    async def _on_save(self, request, response):
        response.success, response.message = await self._in_worker(self.save, 'save')
        return response

    def save(self) -> tuple[bool, str]:
        """Write the volume and keyframes to ``volume_path``; (success, message)."""
        path = self.config.volume_path
        if not path:
            return False, 'volume_path is empty; set it to save the volume'
        if self._unreadable_volume is not None and os.path.exists(path):
            return False, (
                f'not overwriting {path}: it could not be read at start-up '
                f'({self._unreadable_volume}); move it away or set another volume_path'
            )
        try:
            frames = self.session.save(path)
        except (OSError, ValueError) as e:
            message = f'could not save {path}: {e}'
            self.get_logger().error(message)
            return False, message
        return True, f'saved {frames} frames to {path}'

    # ---------------------------------------------------------------- diagnostics
    def publish_diagnostics(self) -> None:
        snapshot = self.session.snapshot()
        self._diag_pub.publish(
            diagnostic_array_from_snapshot(
                snapshot,
                self._now_msg(),
                name=f'{NODE_NAME}: fusion and completion',
                hardware_id=NODE_NAME,
                previous=self._last_snapshot,
            )
        )
        self._last_snapshot = snapshot


def print_help(out=sys.stdout) -> None:
    """What ``revealnet_node --help`` prints: usage and the parameter table."""
    print(
        'usage: revealnet_node [--ros-args -p NAME:=VALUE ... -r FROM:=TO ...]\n\n'
        'RevealNet ROS 2 node: fuses RGB-D frames and completes the scanned objects.\n'
        'Topics in: color/image, depth/image (or color/image/compressed,\n'
        'depth/image/compressedDepth with image_transport.* compressed), color/camera_info,\n'
        'depth/camera_info, /tf and /tf_static (pose_source tf) or pose (pose_source topic).\n'
        'Out: ~/detections, ~/label_info, /collision_object, ~/objects/markers,\n'
        '~/objects/points, ~/scene/mesh, /diagnostics.\n'
        'Services: ~/complete, ~/reset, ~/save (std_srvs/Trigger).\n\nparameters:',
        file=out,
    )
    print(help_text(), file=out)


def main(args=None) -> int:
    argv = sys.argv if args is None else args
    if any(a in ('-h', '--help') for a in remove_ros_args(argv)[1:]):
        print_help()
        return 0
    rclpy.init(args=argv)
    node = None
    try:
        node = RevealNetNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
