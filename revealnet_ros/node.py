"""
The ``revealnet`` ROS 2 node: fuses RGB-D frames into a TSDF and completes the scanned objects.

Inputs (relative names, remap them): ``color/image``, ``depth/image`` (16UC1 mm or 32FC1 m),
``color/camera_info``, ``depth/camera_info`` and ``pose`` (``T_world_cam`` of the depth camera's
optical frame in ``world_frame``; PoseStamped, TransformStamped or Odometry per ``pose_type``).
Colour must be registered to depth (same size, e.g. RealSense ``aligned_depth_to_color``).
Depth intrinsics come from ``depth/camera_info`` when it has been received, otherwise from
``color/camera_info`` when its size matches the depth image; else the frame is dropped as
``missing_camera_info``. Depth without colour still fuses geometry.

Outputs (private): ``~/objects/markers`` (MarkerArray), ``~/objects/points`` (PointCloud2),
``~/scene/mesh`` (TRIANGLE_LIST Marker), and ``/diagnostics``. Services (std_srvs/Trigger):
``~/complete`` (the response message is the JSON summary of the objects), ``~/reset`` and
``~/save`` (writes ``volume_path``; a node started with an existing ``volume_path`` resumes).

Threads: one SingleThreadedExecutor runs every ROS callback; subscription callbacks only convert
and queue (a bounded queue, the newest frames kept). Fusion runs in its own thread, woken when
frames are queued; completion, the mesh and ``~/save`` run in a second worker thread, and the
``~/complete`` / ``~/save`` callbacks are coroutines that await the worker's result, so inputs
keep flowing and services answer while frames are fused and while the network runs. (rclpy's
MultiThreadedExecutor spends a core on its own bookkeeping at 30 Hz RGB-D and drops most frames;
see bench/node.py.) The fusion kernels and torch release the GIL. The volume lock is held while
a frame is integrated and while the network input is copied, never while the network runs.
"""

from collections import deque
import dataclasses
from dataclasses import dataclass
import json
import os
import queue
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TransformStamped
from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_srvs.srv import Trigger
import torch
from visualization_msgs.msg import Marker, MarkerArray

from msg_adapters import (
    depth_m_from_image,
    intrinsics_from_camera_info,
    marker_array_from_objects,
    matrix_from_odometry,
    matrix_from_pose_stamped,
    matrix_from_transform_stamped,
    mesh_marker_from_trimesh,
    point_cloud_from_objects,
    rgb_from_image,
    undistort_image,
    undistortion_maps,
)
from msg_adapters.cdr import cdr_types, serialize
from revealnet_core.fusion import (
    KeyframeConfig,
    KeyframeStore,
    TSDFConfig,
    TSDFVolume,
    VolumeMemoryError,
)
from revealnet_core.fusion.mesh import mesh_from_tsdf
from revealnet_core.fusion.tsdf import MESH_MAX_STEP_VOXELS
from revealnet_ros.diagnostics import (
    diagnostic_array_from_snapshot,
    NodeStats,
    StatsSnapshot,
    WarnThrottle,
)
from revealnet_ros.frame_sync import FrameSynchronizer, SyncConfig, SyncedFrame
from revealnet_ros.node_config import NodeConfig, PARAMETERS

NODE_NAME = 'revealnet'


@dataclass
class DepthFrame:
    """A converted depth image waiting for its pose (and colour)."""

    stamp_ns: int
    depth_m: np.ndarray  # (H, W) float32 metres, 0 = invalid
    frame_id: str
    arrival_s: float  # time.monotonic() when the message arrived


@dataclass
class FusionFrame:
    """A synchronised frame ready to fuse."""

    stamp_ns: int
    depth_m: np.ndarray  # (H, W) float32 metres
    T_world_cam: np.ndarray  # (4, 4) float64
    color_rgb: np.ndarray | None  # (H', W', 3) uint8 or None
    arrival_s: float


def stamp_to_ns(stamp) -> int:
    """Nanoseconds of a ``builtin_interfaces/Time``."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def is_rigid(T: np.ndarray, atol: float = 1e-3) -> bool:
    """True if ``T`` is a finite 4x4 rigid transform (orthonormal rotation, last row 0 0 0 1)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        return False
    R = T[:3, :3]
    return (
        np.allclose(R @ R.T, np.eye(3), atol=atol)
        and np.linalg.det(R) > 0
        and np.allclose(T[3], [0, 0, 0, 1], atol=atol)
    )


def strided_intrinsics(K: np.ndarray, stride: int) -> np.ndarray:
    """
    Intrinsics of ``image[::stride, ::stride]``.

    Pixel ``u'`` of the strided image is pixel ``stride * u'`` of the original, so
    ``fx' = fx / s`` and ``cx' = cx / s`` (likewise for y).
    """
    K = np.asarray(K, dtype=np.float64).copy()
    K[:2, :] /= stride
    return K


def warm_up_fusion(config: TSDFConfig, device: str) -> None:
    """Fuse a tiny frame into a throwaway volume: loads (or compiles) the fusion kernels now."""
    K = np.array([[8.0, 0.0, 3.5], [0.0, 8.0, 3.5], [0.0, 0.0, 1.0]])
    depth = np.full((8, 8), (config.min_depth_m + config.max_depth_m) / 2, np.float32)
    TSDFVolume(config, device=device).integrate(
        depth, K, np.eye(4), color=np.zeros((8, 8, 3), np.uint8)
    )


def declare_config(node) -> NodeConfig:
    """Declare every parameter of ``PARAMETERS`` in one call and build the frozen config."""
    node.declare_parameters(
        '',
        [
            (name, default, ParameterDescriptor(description=description))
            for name, default, description in PARAMETERS
        ],
    )
    values = {name: node.get_parameter(name).value for name, _, _ in PARAMETERS}
    return NodeConfig.from_values(values)


def build_predictor(config: NodeConfig):
    """
    The network predictor of ``config``; raises with the reason when it cannot be built.

    ``untrained_model`` gives the small seeded random network of ``untrained_predictor``;
    otherwise ``weights_path`` ('' = shipped) is loaded. The model's voxel size must be the
    volume's, or every completion would fail: that is an error here, at start-up.
    """
    from revealnet_core import inference

    if config.untrained_model:
        predictor = inference.untrained_predictor(
            device=config.device, score_threshold=config.score_threshold
        )
        predictor.config = dataclasses.replace(
            predictor.config, max_views=config.max_views, augmentations=config.augmentations
        )
    else:
        predictor = inference.RevealNetPredictor(
            inference.InferenceConfig(
                weights_path=config.weights_path or None,
                device=config.device,
                score_threshold=config.score_threshold,
                max_views=config.max_views,
                augmentations=config.augmentations,
            )
        )
    model_voxel_m = float(predictor.model.config.voxel_size_m)
    if abs(model_voxel_m - config.voxel_size_m) > 0.01 * model_voxel_m:
        raise ValueError(
            f'the network works at voxel_size_m={model_voxel_m}, the node is set '
            f'to {config.voxel_size_m}'
        )
    return predictor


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
    """Thin shell over ``TSDFVolume``, ``KeyframeStore`` and ``RevealNetPredictor``."""

    def __init__(self, **node_kwargs):
        super().__init__(NODE_NAME, **node_kwargs)
        self.config = cfg = declare_config(self)
        if cfg.torch_threads > 0:
            torch.set_num_threads(cfg.torch_threads)
        self.stats = NodeStats(latency_window=4096)
        self._throttle = WarnThrottle(cfg.warn_throttle_s)
        self._volume_lock = threading.Lock()  # volume + keyframe store
        self._input_lock = threading.Lock()  # synchroniser, camera infos, queue
        self._completion_lock = threading.Lock()  # one completion at a time
        self._queue: deque[FusionFrame] = deque()
        self._frames_queued = threading.Condition(self._input_lock)  # wakes the fusion thread
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()  # for the worker thread
        self._jobs_pending: set[str] = set()  # periodic jobs queued (not queued twice)
        self._stopping = False
        self._camera_info = {}  # 'color'/'depth' -> (K, (H, W))
        self._last_snapshot: StatsSnapshot | None = None
        self._last_objects = []

        self._tsdf_config = TSDFConfig(
            voxel_size_m=cfg.voxel_size_m,
            truncation_voxels=cfg.truncation_voxels,
            min_depth_m=cfg.min_depth_m,
            max_depth_m=cfg.max_depth_m,
            max_weight=cfg.max_weight,
            max_memory_mb=cfg.max_memory_mb,
        )
        self.volume = TSDFVolume(self._tsdf_config, device=cfg.device)
        warm_up_fusion(self._tsdf_config, cfg.device)
        self.keyframe_store = KeyframeStore(
            KeyframeConfig(
                max_keyframes=cfg.max_keyframes,
                image_width=cfg.keyframe_width_px,
                image_height=cfg.keyframe_height_px,
                min_translation_m=cfg.keyframe_min_translation_m,
                min_rotation_deg=cfg.keyframe_min_rotation_deg,
            )
        )
        self._resume()
        self._sync = FrameSynchronizer(SyncConfig(slop_s=cfg.sync_slop_s))
        self._sync_drops_seen = {}

        self.predictor = None
        try:
            self.predictor = build_predictor(cfg)
        except Exception as e:  # noqa: BLE001 - any load failure keeps the node fusing
            reason = f'{type(e).__name__}: {e}'
            self.stats.set_model_error(reason)
            self.get_logger().error(
                f'could not load the network ({reason}); fusing only, ~/complete will '
                'answer success=False until the node is restarted with usable weights'
            )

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
        sub = self.create_subscription
        sub(pose_msg_type, 'pose', self._on_pose, input_qos)
        sub(CameraInfo, 'color/camera_info', lambda m: self._on_camera_info(m, 'color'), input_qos)
        sub(CameraInfo, 'depth/camera_info', lambda m: self._on_camera_info(m, 'depth'), input_qos)
        sub(Image, 'color/image', self._on_color, input_qos)
        sub(Image, 'depth/image', self._on_depth, input_qos)

        self._markers_pub = self.create_publisher(MarkerArray, '~/objects/markers', latched)
        self._points_pub = self.create_publisher(PointCloud2, '~/objects/points', latched)
        self._mesh_pub = self.create_publisher(Marker, '~/scene/mesh', latched)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)

        self.create_service(Trigger, '~/complete', self._on_complete)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(Trigger, '~/save', self._on_save)

        if cfg.complete_rate_hz > 0:
            self.create_timer(
                1.0 / cfg.complete_rate_hz,
                lambda: self._submit(self._complete_if_ready, 'periodic completion'),
            )
        if cfg.mesh_rate_hz > 0:
            self.create_timer(
                1.0 / cfg.mesh_rate_hz, lambda: self._submit(self.publish_mesh, 'mesh')
            )
        self.create_timer(1.0 / cfg.diagnostics_rate_hz, self.publish_diagnostics)

        self._threads = [
            threading.Thread(target=self._fusion_loop, name='revealnet-fusion', daemon=True),
            threading.Thread(target=self._worker_loop, name='revealnet-worker', daemon=True),
        ]
        for thread in self._threads:
            thread.start()
        self.get_logger().info(
            f'revealnet ready: voxel {cfg.voxel_size_m} m, device {cfg.device}, '
            f'model {"ok" if self.predictor is not None else "UNAVAILABLE"}, '
            f'{self.volume.frames_integrated} frames in the volume'
        )

    # ---------------------------------------------------------------- helpers
    def _drop(self, cause: str, text: str, n: int = 1) -> None:
        """Count a dropped input by cause and log it, throttled per cause."""
        self.stats.dropped(cause, n)
        log_it, suppressed = self._throttle.should_log(cause, time.monotonic())
        if log_it:
            more = f' ({suppressed} more since the last warning)' if suppressed else ''
            self.get_logger().warning(f'{cause}: {text}{more}')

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
            volume, keyframes = TSDFVolume.load(path, device=self.config.device)
        except Exception as e:  # noqa: BLE001 - a bad file must not kill the node
            self.get_logger().error(f'could not resume from {path}: {e}; starting empty')
            return
        self.volume = volume
        if keyframes is not None:
            for i in range(len(keyframes)):
                self.keyframe_store.add(
                    keyframes.images[i],
                    keyframes.depths_m[i],
                    keyframes.K[i],
                    keyframes.T_world_cam[i],
                )
        self.get_logger().info(
            f'resumed from {path}: {volume.frames_integrated} frames, '
            f'{0 if keyframes is None else len(keyframes)} keyframes'
        )

    # ---------------------------------------------------------------- callbacks
    def _on_camera_info(self, msg, which: str) -> None:
        try:
            camera = intrinsics_from_camera_info(msg)
            if camera.is_distorted:
                undistortion_maps(camera)  # unknown model / coefficient count -> ValueError
        except ValueError as e:
            self._drop('bad_camera_info', f'{which}/camera_info: {e}')
            return
        with self._input_lock:
            self._camera_info[which] = camera

    def _on_depth(self, msg) -> None:
        arrival_s = time.monotonic()
        self.stats.received('depth')
        try:
            depth_m = depth_m_from_image(msg)
        except ValueError as e:
            self._drop('bad_encoding', f'depth/image: {e}')
            return
        frame = DepthFrame(stamp_to_ns(msg.header.stamp), depth_m, msg.header.frame_id, arrival_s)
        with self._input_lock:
            self._queue_synced(self._sync.add_depth(frame.stamp_ns, frame))

    def _on_color(self, msg) -> None:
        self.stats.received('color')
        try:
            rgb = rgb_from_image(msg)
        except ValueError as e:
            self._drop('bad_encoding', f'color/image: {e}')
            return
        with self._input_lock:
            self._queue_synced(self._sync.add_color(stamp_to_ns(msg.header.stamp), rgb))

    def _on_pose(self, msg) -> None:
        self.stats.received('pose')
        frame_id = msg.header.frame_id
        if frame_id and frame_id.lstrip('/') != self.config.world_frame:
            self._drop(
                'pose_frame_mismatch',
                f'pose in frame {frame_id!r}, expected {self.config.world_frame!r} '
                '(there is no tf2 here; publish the pose in the world frame)',
            )
            return
        try:
            T = np.asarray(self._pose_reader(msg), dtype=np.float64)
        except ValueError as e:
            self._drop('bad_pose', f'pose: {e}')
            return
        if not is_rigid(T):
            self._drop('bad_pose', f'pose is not a finite rigid transform: {T.tolist()}')
            return
        with self._input_lock:
            self._queue_synced(self._sync.add_pose(stamp_to_ns(msg.header.stamp), T))

    def _queue_synced(self, frames: list[SyncedFrame]) -> None:
        """Count new synchroniser drops and queue its frames for fusion (``_input_lock`` held)."""
        for reason, total in self._sync.drops.items():
            new = total - self._sync_drops_seen.get(reason, 0)
            if new > 0:
                self._sync_drops_seen[reason] = total
                cause = 'queue_full' if reason == 'queue overflow' else 'no_pose'
                self._drop(
                    cause,
                    f'{reason}: depth frame without a pose within {self.config.sync_slop_s} s',
                    new,
                )
        for synced in frames:
            depth: DepthFrame = synced.depth
            if len(self._queue) >= self.config.queue_size:
                self._queue.popleft()
                self._drop('queue_full', 'fusion is behind; dropped the oldest frame')
            self._queue.append(
                FusionFrame(
                    depth.stamp_ns,
                    depth.depth_m,
                    synced.T_world_cam,
                    synced.color,
                    depth.arrival_s,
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
                infos = dict(self._camera_info)
            try:
                self._fuse(frame, infos)
            except Exception as e:  # noqa: BLE001 - a bad frame must not stop fusion
                self._drop('fusion_error', f'{type(e).__name__}: {e}')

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
        return super().destroy_node()

    @staticmethod
    def _depth_camera(depth_m: np.ndarray, infos: dict):
        """``(CameraModel, None, None)`` of the depth image, or ``(None, cause, text)``."""
        height, width = depth_m.shape
        depth_info, color_info = infos.get('depth'), infos.get('color')
        if depth_info is not None:
            if (depth_info.height, depth_info.width) != (height, width):
                return (
                    None,
                    'size_mismatch',
                    (
                        f'depth image {width}x{height} but depth/camera_info '
                        f'{depth_info.width}x{depth_info.height}'
                    ),
                )
            return depth_info, None, None
        if color_info is not None:
            if (color_info.height, color_info.width) != (height, width):
                return (
                    None,
                    'missing_camera_info',
                    (
                        f'no depth/camera_info, and color/camera_info is '
                        f'{color_info.width}x{color_info.height} but depth {width}x{height}'
                    ),
                )
            return color_info, None, None
        return None, 'missing_camera_info', 'no camera_info received yet'

    def _fuse(self, frame: FusionFrame, infos: dict) -> None:
        cfg = self.config
        depth_m = frame.depth_m
        camera, cause, text = self._depth_camera(depth_m, infos)
        if camera is None:
            self._drop(cause, text)
            return
        K = camera.K
        color = frame.color_rgb
        if color is not None and color.shape[:2] != depth_m.shape:
            self._drop(
                'size_mismatch',
                f'colour {color.shape[1]}x{color.shape[0]} is not registered to '
                f'depth {depth_m.shape[1]}x{depth_m.shape[0]}; fusing depth only',
            )
            color = None
        if camera.is_distorted:
            depth_m = undistort_image(depth_m, camera, interpolation='nearest')
            if color is not None:
                color = undistort_image(color, camera)
        valid = np.count_nonzero((depth_m >= cfg.min_depth_m) & (depth_m <= cfg.max_depth_m))
        if valid == 0:
            self._drop(
                'invalid_depth', f'no depth pixel in [{cfg.min_depth_m}, {cfg.max_depth_m}] m'
            )
            return
        s = cfg.integrate_stride_px
        depth_s = depth_m[::s, ::s] if s > 1 else depth_m
        color_s = color[::s, ::s] if (color is not None and s > 1) else color
        K_s = strided_intrinsics(K, s) if s > 1 else K
        try:
            with self._volume_lock:
                t0 = time.monotonic()
                self.volume.integrate(depth_s, K_s, frame.T_world_cam, color=color_s)
                t1 = time.monotonic()
                if color is not None:
                    self.keyframe_store.add(color, depth_m, K, frame.T_world_cam)
        except VolumeMemoryError as e:
            self._drop('memory_cap', f'{e}; keeping what was fused')
            return
        except (ValueError, RuntimeError) as e:
            self._drop('fusion_error', f'{type(e).__name__}: {e}')
            return
        self.stats.fused(time.monotonic() - frame.arrival_s, t1 - t0)

    # ---------------------------------------------------------------- completion
    def complete(self) -> tuple[bool, str]:
        """Run the network on the fused volume, publish the objects; (success, message)."""
        if self.predictor is None:
            self._drop('model_unavailable', self.stats.snapshot().model_error)
            return False, f'model unavailable: {self.stats.snapshot().model_error}'
        with self._completion_lock:
            t0 = time.monotonic()
            with self._volume_lock:
                grid = self.volume.observed_grid()
                if grid is not None:
                    crop = self.volume.extract(grid)
                    tsdf_vox = np.array(crop.tsdf_vox, dtype=np.float32, copy=True)
                    known = np.array(crop.known, dtype=bool, copy=True)
                    keyframes = self.keyframe_store.keyframes()
                frames = self.volume.frames_integrated
            if grid is None:
                self._drop('empty_volume', 'completion requested on an empty volume')
                return False, 'volume is empty: no frame fused yet'
            try:
                objects = self.predictor.predict(tsdf_vox, known, grid, keyframes)
            except Exception as e:  # noqa: BLE001 - report, keep running
                self.get_logger().error(f'completion failed: {type(e).__name__}: {e}')
                return False, f'completion failed: {type(e).__name__}: {e}'
            self._last_objects = objects
            self.publish_objects(objects)
            self._submit(self.publish_mesh, 'mesh')  # the surface follows, after this call
            duration_s = time.monotonic() - t0
            self.stats.completed(duration_s, len(objects))
        summary = {
            'frame_id': self.config.world_frame,
            'frames_fused': int(frames),
            'completion_s': round(duration_s, 4),
            'objects': [o.summary() for o in objects],
        }
        return True, json.dumps(summary)

    def publish_objects(self, objects) -> None:
        stamp_ns = self.get_clock().now().nanoseconds
        frame = self.config.world_frame
        # CDR bytes from numpy: rclpy message objects would hold the GIL for every voxel.
        cdr = cdr_types()
        self._markers_pub.publish(
            serialize(marker_array_from_objects(objects, frame, stamp_ns, types=cdr))
        )
        self._points_pub.publish(
            serialize(point_cloud_from_objects(objects, frame, stamp_ns, types=cdr))
        )

    async def _on_complete(self, request, response):
        response.success, response.message = await self._in_worker(self.complete, 'complete')
        return response

    def _complete_if_ready(self) -> None:
        """The periodic completion: only once something is fused and the model loaded."""
        with self._volume_lock:
            empty = self.volume.frames_integrated == 0
        if not empty and self.predictor is not None:
            self.complete()

    def publish_mesh(self) -> None:
        """Publish the fused surface; the volume is copied under the lock, meshed outside it."""
        with self._volume_lock:
            grid = self.volume.observed_grid(margin_voxels=1)
            crop = self.volume.extract(grid) if grid is not None else None
        if crop is None:
            return
        color = crop.color if crop.color.any() else None
        mesh = mesh_from_tsdf(
            crop.tsdf_vox,
            crop.known,
            color,
            grid.origin_m,
            grid.voxel_size_m,
            max_step=MESH_MAX_STEP_VOXELS,
        )
        if len(mesh.faces) == 0:
            return
        self._mesh_pub.publish(
            serialize(
                mesh_marker_from_trimesh(
                    mesh,
                    self.config.world_frame,
                    self.get_clock().now().nanoseconds,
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
        with self._volume_lock:
            self.volume.reset()
            self.keyframe_store.reset()
        self._last_objects = []
        response.success = True
        response.message = 'volume and keyframes cleared'
        self.get_logger().info('reset: volume and keyframes cleared')
        return response

    async def _on_save(self, request, response):
        response.success, response.message = await self._in_worker(self.save, 'save')
        return response

    def save(self) -> tuple[bool, str]:
        """Write the volume and keyframes to ``volume_path``; (success, message)."""
        path = self.config.volume_path
        if not path:
            return False, 'volume_path is empty; set it to save the volume'
        try:
            os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
            with self._volume_lock:
                self.volume.save(path, self.keyframe_store.keyframes())
                frames = self.volume.frames_integrated
        except (OSError, ValueError) as e:
            message = f'could not save {path}: {e}'
            self.get_logger().error(message)
            return False, message
        return True, f'saved {frames} frames to {path}'

    # ---------------------------------------------------------------- diagnostics
    def publish_diagnostics(self) -> None:
        with self._volume_lock:
            grid = self.volume.observed_grid()
            memory = self.volume.memory_bytes
            keyframes = len(self.keyframe_store.keyframes())
        self.stats.set_volume(
            memory,
            None if grid is None else grid.origin_m,
            None if grid is None else grid.max_m,
            keyframes,
        )
        snapshot = self.stats.snapshot()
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
        'Topics in: color/image, depth/image, color/camera_info, depth/camera_info, pose.\n'
        'Out: ~/objects/markers, ~/objects/points, ~/scene/mesh, /diagnostics.\n'
        'Services: ~/complete, ~/reset, ~/save (std_srvs/Trigger).\n\nparameters:',
        file=out,
    )
    for name, default, description in PARAMETERS:
        print(f'  {name} (default {default!r}): {description}', file=out)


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
