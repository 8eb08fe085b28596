"""
A scan session: frames in, a fused TSDF volume, colour keyframes and completed objects out.

:class:`ScanSession` is the one frame pipeline of the project (as nvblox's ``Mapper`` is shared by
its node and its offline fuser): the ROS node, the bag replay and the demo convert their messages
into :class:`~revealnet_core.pipeline.frame.Frame`\\ s and hand them to :meth:`ScanSession.fuse`,
then call :meth:`ScanSession.complete`. The session validates each frame, fuses it, keeps
keyframes, counts every dropped input under exactly one cause (``PipelineStats``), runs the
network and holds the last completion's objects, whose ids persist from one completion to the
next (:class:`~revealnet_core.tracking.ObjectTracker`; its tracks are saved beside the volume).

Threads: every method may be called from any thread. ``lock`` guards the volume and keyframes; it
is held while a frame is integrated and while the network input is copied, never while the
network runs, so frames keep fusing during a completion. One completion runs at a time.
"""

from dataclasses import dataclass, field, replace
import json
import logging
import os
import threading
import time

import numpy as np

from revealnet_core.fusion.keyframes import KeyframeConfig, KeyframeStore
from revealnet_core.fusion.mesh import mesh_from_crop
from revealnet_core.fusion.tsdf import TSDFConfig, TSDFVolume, VolumeMemoryError
from revealnet_core.geometry.camera_model import CameraModel, undistort_image
from revealnet_core.geometry.transforms import rigid_error
from revealnet_core.io.atomic import atomic_write
from revealnet_core.objects import CompletedObject
from revealnet_core.pipeline.frame import Frame, FrameRejected
from revealnet_core.pipeline.live import ChangeTracker, crop_to, LiveConfig, LiveRegion
from revealnet_core.pipeline.stats import PipelineStats, StatsSnapshot, WarnThrottle
from revealnet_core.settings import group, setting, validate
from revealnet_core.tracking import ObjectTracker, TrackerConfig, TrackUpdate

log = logging.getLogger('revealnet.pipeline')


@dataclass(frozen=True)
class FusionConfig:
    """How frames are prepared and where the volume lives."""

    integrate_stride_px: int = setting(
        1, 'Fuse every n-th depth pixel in each direction (1 = full resolution).', low=1, high=16
    )
    undistort: bool = setting(
        True,
        'Undistort images whose camera info has non-zero distortion coefficients (plumb_bob, '
        'rational_polynomial, equidistant) before fusing them.',
    )
    device: str = setting('cpu', 'Torch device of the TSDF volume (cpu, cuda, cuda:0, ...).')

    def __post_init__(self):
        validate(self)


@dataclass(frozen=True)
class SessionConfig:
    """A scan session: the volume, the keyframe store and the frame preparation."""

    tsdf: TSDFConfig = group(TSDFConfig)
    keyframes: KeyframeConfig = group(KeyframeConfig)
    fusion: FusionConfig = group(FusionConfig)
    tracking: TrackerConfig = group(TrackerConfig)
    live: LiveConfig = group(LiveConfig)
    warn_throttle_s: float = setting(
        10.0,
        'A warning for the same cause is repeated at most once per this period (s).',
        low=0.0,
        high=3600.0,
    )

    def __post_init__(self):
        validate(self)


@dataclass(frozen=True)
class Completion:
    """The result of one completion of the fused volume."""

    objects: list[CompletedObject]  # with persistent ids (the tracker's)
    frames_fused: int  # frames in the volume the network saw
    stamp_ns: int | None  # stamp of the newest frame fused then (the data's time); None: resumed
    seconds: float  # wall time of the completion
    tracks: TrackUpdate | None = field(default=None, repr=False)  # ids added / updated / removed
    region: LiveRegion | None = field(default=None, repr=False)  # a live completion's re-run

    def summary(self, frame_id: str) -> dict:
        """The JSON summary of ``~/complete`` (objects in ``frame_id``, metres)."""
        return {
            'frame_id': frame_id,
            'frames_fused': int(self.frames_fused),
            'completion_s': round(self.seconds, 4),
            'objects': [o.summary() for o in self.objects],
        }


class CompletionError(RuntimeError):
    """A completion that could not run; ``cause`` says why (e.g. ``empty_volume``)."""

    def __init__(self, cause: str, message: str):
        super().__init__(message)
        self.cause = cause


def tracks_path(volume_path: str) -> str:
    """Where the object tracks of a saved volume are kept: ``<volume_path>.tracks.json``."""
    return os.fspath(volume_path) + '.tracks.json'


def strided_intrinsics(K: np.ndarray, stride: int) -> np.ndarray:
    """
    Intrinsics of ``image[::stride, ::stride]``.

    Pixel ``u'`` of the strided image is pixel ``stride * u'`` of the original, so
    ``fx' = fx / s`` and ``cx' = cx / s`` (likewise for y).
    """
    K = np.asarray(K, dtype=np.float64).copy()
    K[:2, :] /= stride
    return K


def depth_camera(
    shape: tuple[int, int], camera: CameraModel | None, color_camera: CameraModel | None
) -> CameraModel:
    """
    The camera of a depth image of ``shape`` (H, W): its own when known, else the colour camera
    when its size is the depth image's; raises :class:`FrameRejected` naming the problem.
    """
    height, width = shape
    for candidate, cause, which in (
        (camera, 'size_mismatch', 'its camera info'),
        (color_camera, 'missing_camera_info', 'no depth camera info, and the colour camera info'),
    ):
        if candidate is None:
            continue
        if (candidate.height, candidate.width) != (height, width):
            raise FrameRejected(
                cause,
                f'{which} is {candidate.width}x{candidate.height} but the depth image '
                f'{width}x{height}',
            )
        return candidate
    raise FrameRejected('missing_camera_info', 'no camera_info received yet')


class ScanSession:
    """Fuses frames into a TSDF volume and completes its objects (see the module docstring)."""

    def __init__(
        self,
        config: SessionConfig = SessionConfig(),
        predictor=None,
        warn=None,
        latency_window: int = 4096,
    ):
        """
        Args:
            config: the volume, keyframe and frame-preparation settings.
            predictor: a ``RevealNetPredictor`` (or None: fusion only; ``complete`` refuses).
            warn: ``warn(text)`` for throttled warnings (default: this module's logger).
            latency_window: latency samples kept for the percentiles.
        """
        self.config = config
        self.predictor = predictor
        self.stats = PipelineStats(latency_window=latency_window)
        self.lock = threading.Lock()  # volume + keyframe store
        self._completion_lock = threading.Lock()
        self._warn = warn or log.warning
        self._throttle = WarnThrottle(config.warn_throttle_s)
        self.volume = TSDFVolume(config.tsdf, device=config.fusion.device)
        self.keyframe_store = KeyframeStore(config.keyframes)
        self.tracker = ObjectTracker(config.tracking)  # ids that persist across completions
        self.changes = ChangeTracker(config.live, config.tsdf.voxel_size_m)  # live completion
        self.objects: list[CompletedObject] = []  # the last completion's
        self.last_completion: Completion | None = None
        self.newest_stamp_ns: int | None = None  # newest fused frame
        self._next_inference_config = None  # applied at the start of the next completion

    # ------------------------------------------------------------ counting
    def received(self, stream: str) -> None:
        """Count one input message of ``stream`` ('depth', 'color' or 'pose')."""
        self.stats.received(stream)

    def drop(self, cause: str, text: str, n: int = 1) -> None:
        """Count ``n`` dropped inputs under ``cause`` and warn, throttled per cause."""
        self.stats.dropped(cause, n)
        self._warn_throttled(cause, text)

    def refuse(self, cause: str, text: str) -> None:
        """Count a refused request under ``cause`` (not a dropped input) and warn, throttled."""
        self.stats.refused(cause)
        self._warn_throttled(cause, text)

    def _warn_throttled(self, cause: str, text: str) -> None:
        log_it, suppressed = self._throttle.should_log(cause, time.monotonic())
        if log_it:
            more = f' ({suppressed} more since the last warning)' if suppressed else ''
            self._warn(f'{cause}: {text}{more}')

    def valid_pose(self, T_world_cam) -> np.ndarray | None:
        """``T_world_cam`` as (4, 4) float64 when it is rigid; else None (dropped as bad_pose)."""
        reason = rigid_error(T_world_cam)
        if reason is not None:
            self.drop('bad_pose', f'pose is not a rigid transform ({reason})')
            return None
        return np.asarray(T_world_cam, dtype=np.float64)

    @property
    def frames_fused(self) -> int:
        return self.volume.frames_integrated

    # ------------------------------------------------------------ fusion
    def fuse(self, frame: Frame) -> bool:
        """
        Validate and fuse one frame; False when it was dropped (counted under one cause, logged).

        Never raises for a bad frame: what was fused before is kept.
        """
        try:
            depth_m, K, color = self._prepare(frame)
            stride = self.config.fusion.integrate_stride_px
            depth_s, color_s, K_s = depth_m, color, K
            if stride > 1:
                depth_s = depth_m[::stride, ::stride]
                color_s = None if color is None else color[::stride, ::stride]
                K_s = strided_intrinsics(K, stride)
            with self.lock:
                t0 = time.monotonic()
                self.volume.integrate(depth_s, K_s, frame.T_world_cam, color=color_s)
                integrate_s = time.monotonic() - t0
                if color is not None:
                    self.keyframe_store.add(color, depth_m, K, frame.T_world_cam)
                stamp = int(frame.stamp_ns)
                self.newest_stamp_ns = max(stamp, self.newest_stamp_ns or stamp)
        except FrameRejected as e:
            self.drop(e.cause, str(e))
            return False
        except VolumeMemoryError as e:
            self.drop('memory_cap', f'{e}; keeping what was fused')
            return False
        except Exception as e:  # noqa: BLE001 - a bad frame must never stop fusion
            self.drop('fusion_error', f'{type(e).__name__}: {e}')
            return False
        latency = integrate_s if frame.arrival_s is None else time.monotonic() - frame.arrival_s
        self.stats.fused(latency, integrate_s, with_color=color is not None)
        return True

    def _prepare(self, frame: Frame):
        """``(depth_m, K, colour or None)`` ready to integrate, or FrameRejected."""
        depth_m = np.asarray(frame.depth_m)
        if depth_m.ndim != 2 or min(depth_m.shape) == 0:
            raise FrameRejected('size_mismatch', f'depth must be (H, W), got {depth_m.shape}')
        reason = rigid_error(frame.T_world_cam)
        if reason is not None:
            raise FrameRejected('bad_pose', f'T_world_cam: {reason}')
        camera = depth_camera(depth_m.shape, frame.camera, frame.color_camera)
        undistort = self.config.fusion.undistort and camera.is_distorted
        if undistort:
            depth_m = undistort_image(depth_m, camera, interpolation='nearest')
        tsdf = self.config.tsdf
        in_range = (depth_m >= tsdf.min_depth_m) & (depth_m <= tsdf.max_depth_m)
        if not np.any(in_range):
            raise FrameRejected(
                'invalid_depth', f'no depth pixel in [{tsdf.min_depth_m}, {tsdf.max_depth_m}] m'
            )
        # The depth is usable: only now can a bad colour image be the frame's one dropped input.
        color = frame.color_rgb
        if color is not None and color.shape[:2] != depth_m.shape:
            self.drop(
                'size_mismatch',
                f'colour {color.shape[1]}x{color.shape[0]} is not registered to '
                f'depth {depth_m.shape[1]}x{depth_m.shape[0]}; fusing depth only',
            )
            color = None
        if undistort and color is not None:
            color = undistort_image(color, camera)
        return depth_m, camera.K, color

    # ------------------------------------------------------------ completion
    def set_depth_range(self, min_depth_m: float, max_depth_m: float) -> None:
        """Fuse only depth in ``[min_depth_m, max_depth_m]`` from the next frame on (live)."""
        tsdf = replace(self.config.tsdf, min_depth_m=min_depth_m, max_depth_m=max_depth_m)
        with self.lock:
            self.config = replace(self.config, tsdf=tsdf)
            self.volume.config = replace(
                self.volume.config, min_depth_m=min_depth_m, max_depth_m=max_depth_m
            )

    def set_inference_config(self, config) -> None:
        """Use ``config`` (an ``InferenceConfig``) from the next completion on (live settings)."""
        self._next_inference_config = config

    def complete(self) -> Completion:
        """
        Run the network on the fused volume and keep its objects.

        Raises :class:`CompletionError` (cause ``model_unavailable``, ``empty_volume`` or
        ``completion_failed``); the first two are counted as refused requests (``refuse``),
        apart from the dropped inputs.
        """
        return self._complete(live=False)

    def complete_live(self) -> Completion:
        """
        Re-run the network only where the fused volume changed since the last completion there
        (:mod:`revealnet_core.pipeline.live`) and merge its objects with the kept ones.

        ``Completion.region`` says what was re-run (no tiles: nothing changed, the objects are
        the last ones); ``tracks.updated`` holds only the re-computed objects' ids. Raises as
        :meth:`complete`.
        """
        return self._complete(live=True)

    def _complete(self, live: bool) -> Completion:
        if self.predictor is None:
            reason = self.stats.snapshot().model_error or 'no network loaded'
            self.refuse('model_unavailable', reason)
            raise CompletionError('model_unavailable', f'model unavailable: {reason}')
        with self._completion_lock:
            t0 = time.monotonic()
            if self._next_inference_config is not None:
                self.predictor.config = self._next_inference_config
                self._next_inference_config = None
            with self.lock:
                grid = self.volume.observed_grid()
                if grid is not None:
                    crop = self.volume.extract(grid)  # new arrays: the volume may fuse on
                    keyframes = self.keyframe_store.keyframes()
                frames = self.volume.frames_integrated
                stamp_ns = self.newest_stamp_ns
            if grid is None:
                self.refuse('empty_volume', 'completion requested on an empty volume')
                raise CompletionError('empty_volume', 'volume is empty: no frame fused yet')
            region, fresh = None, None
            try:
                if live:
                    region = self.changes.region(
                        self.changes.changed_tiles(crop.tsdf_vox, crop.known, grid), grid
                    )
                    objects, fresh = self._live_objects(crop, grid, keyframes, region)
                else:
                    objects = self.predictor.predict(crop.tsdf_vox, crop.known, grid, keyframes)
            except Exception as e:  # noqa: BLE001 - report, keep the session usable
                raise CompletionError(
                    'completion_failed', f'completion failed: {type(e).__name__}: {e}'
                ) from e
            with self.lock:  # reset() may clear the tracks meanwhile
                unseen = frozenset()
                if region is not None:  # live: tracks outside the re-run tiles were not looked at
                    alive = self.tracker.tracked
                    inside = region.contains_boxes(
                        np.array([t.box_min_m for t in alive]).reshape(-1, 3),
                        np.array([t.box_max_m for t in alive]).reshape(-1, 3),
                    )
                    unseen = frozenset(t.id for t, a in zip(alive, inside) if not a)
                tracks = self.tracker.update(objects, unseen)
                if fresh is not None:  # live: the kept objects are not updates
                    ids = {tracks.objects[k].id for k in fresh}
                    tracks = replace(tracks, updated=[i for i in tracks.updated if i in ids])
                tiles = region.tiles if region is not None else None
                self.changes.mark_current(tiles, crop.tsdf_vox, crop.known, grid)
            completion = Completion(
                tracks.objects,
                frames,
                stamp_ns,
                time.monotonic() - t0,
                tracks=tracks,
                region=region,
            )
            self.objects = tracks.objects
            self.last_completion = completion
            self.stats.completed(completion.seconds, len(objects))
        return completion

    def _live_objects(self, crop, grid, keyframes, region: LiveRegion):
        """The kept objects plus those re-computed in ``region``, by decreasing score, and the
        indices of the re-computed ones."""
        if region.grid is None:
            return list(self.objects), []
        tsdf_vox, known = crop_to(crop.tsdf_vox, crop.known, grid, region.grid)
        base = self.predictor.config
        self.predictor.config = replace(base, augmentations=self.config.live.augmentations)
        try:
            # only objects centred in a changed tile are completed (the others are kept)
            new = self.predictor.predict(tsdf_vox, known, region.grid, keyframes, keep=region)
        finally:
            self.predictor.config = base
        new = [o for o, inside in zip(new, region.contains(new)) if inside]
        kept = [o for o, inside in zip(self.objects, region.contains(self.objects)) if not inside]
        merged = sorted(
            [(o, False) for o in kept] + [(o, True) for o in new], key=lambda e: -e[0].score
        )
        return [o for o, _ in merged], [k for k, (_, is_new) in enumerate(merged) if is_new]

    # ------------------------------------------------------------ state
    def mesh(self, margin_voxels: int = 1):
        """The fused surface (``mesh_from_crop`` of a copy taken under the lock); None: empty."""
        with self.lock:
            grid = self.volume.observed_grid(margin_voxels=margin_voxels)
            crop = self.volume.extract(grid) if grid is not None else None
        return None if crop is None else mesh_from_crop(crop)

    def snapshot(self) -> StatsSnapshot:
        """The counters, with the volume's memory, extent and keyframe count of now."""
        with self.lock:
            grid = self.volume.observed_grid()
            memory = self.volume.memory_bytes
            keyframes = len(self.keyframe_store)
        self.stats.set_volume(
            memory,
            None if grid is None else grid.origin_m,
            None if grid is None else grid.max_m,
            keyframes,
        )
        return self.stats.snapshot()

    def reset(self) -> list[int]:
        """
        Clear the volume, the keyframes, the objects and their tracks (counters are kept; ids
        are never reused). Returns the ids of the objects that were tracked (to remove them).
        """
        with self.lock:
            self.volume.reset()
            self.keyframe_store.reset()
            self.objects = []
            self.last_completion = None
            self.newest_stamp_ns = None
            self.changes.reset()
            return self.tracker.reset()

    def save(self, path: str) -> int:
        """
        Write the volume and keyframes to ``path`` (.npz) and the object tracks to
        :func:`tracks_path` (JSON), each whole or not at all; the number of frames saved.
        """
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        with self.lock:
            self.volume.save(path, self.keyframe_store.keyframes())
            state = _jsonable(self.tracker.state_dict())
            with atomic_write(tracks_path(path), 'w') as f:
                json.dump(state, f)
            return self.volume.frames_integrated

    def resume(self, path: str) -> tuple[int, int]:
        """
        Replace the volume and keyframes by those saved at ``path``.

        Returns ``(frames, keyframes)``; raises (the file's errors) and keeps the current state
        when the file cannot be read, or when it was fused with another voxel size or truncation
        than this session's (the session's depth range and memory cap apply from now on).
        """
        volume, keyframes = TSDFVolume.load(
            path, device=self.config.fusion.device, config=self.config.tsdf
        )
        store = KeyframeStore(self.config.keyframes)
        if keyframes is not None:
            for i in range(len(keyframes)):
                store.add(
                    keyframes.images[i],
                    keyframes.depths_m[i],
                    keyframes.K[i],
                    keyframes.T_world_cam[i],
                )
        tracker = ObjectTracker(self.config.tracking)
        if os.path.exists(tracks_path(path)):
            try:
                with open(tracks_path(path)) as f:
                    tracker.load_state_dict(json.load(f))
            except (OSError, ValueError) as e:  # the volume is still good: fresh ids
                self._warn(f'{tracks_path(path)}: {e}; object ids start over')
                tracker = ObjectTracker(self.config.tracking)
        with self.lock:
            self.volume, self.keyframe_store, self.tracker = volume, store, tracker
            self.changes.reset()
        return volume.frames_integrated, len(store)


def _jsonable(state: dict) -> dict:
    """The tracker's ``state_dict`` with numpy arrays as lists."""
    return {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in state.items()}


__all__ = [
    'Completion',
    'CompletionError',
    'FusionConfig',
    'ScanSession',
    'SessionConfig',
    'depth_camera',
    'strided_intrinsics',
    'tracks_path',
]
