"""
Counters, latency statistics and throttled warnings of a scan session.

``PipelineStats`` is plain thread-safe Python (no clock, no ROS): the session and its adapters
(the node's callbacks, the replay) count into it, ``snapshot()`` returns a ``StatsSnapshot``
(which the node publishes on ``/diagnostics`` and the replay writes to ``objects.json``).
Every dropped input is counted under exactly one cause of ``DROP_CAUSES``. ``WarnThrottle``
decides when a warning for a cause is logged: the first time, then at most once per period.
"""

from collections import deque
from dataclasses import dataclass, field
import threading

import numpy as np

# Why an input was dropped or a request refused (the keys of the drop counters).
DROP_CAUSES = (
    'bad_encoding',  # image encoding the adapters do not read
    'size_mismatch',  # depth vs camera info size, or colour vs depth size (colour dropped)
    'invalid_depth',  # no depth pixel inside [min_depth_m, max_depth_m]
    'missing_camera_info',  # no usable camera info for the depth image yet
    'bad_camera_info',  # camera info that cannot be read (K, distortion model)
    'no_pose',  # no pose within sync_slop_s of the depth stamp (missing or too old)
    'bad_pose',  # pose with NaN/inf or not a rigid transform
    'pose_frame_mismatch',  # pose not in world_frame, or of a child frame tf cannot link to depth
    'no_transform',  # no tf world_frame <- depth frame at the stamp in tf_wait_s, or no frame_id
    'bad_transform',  # a /tf or /tf_static transform refused (NaN, bad quaternion, loop, ...)
    'queue_full',  # fusion fell behind; the oldest queued frame was dropped
    'time_jump',  # pending when the stamps jumped back (bag looped, clock reset)
    'memory_cap',  # the frame would grow the volume beyond max_memory_mb
    'fusion_error',  # any other error while fusing a frame
    'internal_error',  # an unexpected exception in a callback (its traceback is logged once)
)

# Why a request (a completion) was refused: not dropped inputs, so counted apart.
REFUSAL_CAUSES = (
    'empty_volume',  # completion requested before anything was fused
    'model_unavailable',  # completion requested but the network could not be loaded
)


class LatencyWindow:
    """The last ``capacity`` samples of a duration (seconds) and their percentiles."""

    def __init__(self, capacity: int = 1000):
        if capacity <= 0:
            raise ValueError(f'capacity must be positive, got {capacity}')
        self._samples_s = deque(maxlen=capacity)
        self.count = 0

    def add(self, seconds: float) -> None:
        self._samples_s.append(float(seconds))
        self.count += 1

    def percentile_ms(self, q: float) -> float:
        """The ``q``-th percentile (0..100) in milliseconds; NaN when there is no sample."""
        if not self._samples_s:
            return float('nan')
        return float(np.percentile(np.fromiter(self._samples_s, float), q) * 1e3)

    def max_ms(self) -> float:
        return float(max(self._samples_s) * 1e3) if self._samples_s else float('nan')


@dataclass(frozen=True)
class StatsSnapshot:
    """A consistent copy of the session's counters at one moment."""

    depth_received: int
    color_received: int
    pose_received: int
    frames_fused: int
    dropped: dict[str, int]
    fusion_latency_p50_ms: float  # depth message arrival -> fused
    fusion_latency_p95_ms: float
    fusion_latency_max_ms: float
    integrate_p50_ms: float  # time inside TSDFVolume.integrate
    integrate_p95_ms: float
    completions: int
    completion_last_ms: float
    objects_last: int
    volume_memory_mb: float
    volume_min_m: tuple[float, float, float] | None
    volume_max_m: tuple[float, float, float] | None
    keyframes: int
    model_error: str = ''
    extra: dict = field(default_factory=dict)
    frames_fused_without_color: int = 0
    refused: dict[str, int] = field(default_factory=dict)  # requests refused, by cause
    time_jumps: int = 0  # clock jumps seen (each restarted the pairing; not an input)

    @property
    def dropped_total(self) -> int:
        return int(sum(self.dropped.values()))


class PipelineStats:
    """Thread-safe counters of a scan session; every method may be called from any thread."""

    def __init__(self, latency_window: int = 1000):
        self._lock = threading.Lock()
        self._counts = {
            'depth': 0,
            'color': 0,
            'pose': 0,
            'fused': 0,
            'fused_without_color': 0,
            'completions': 0,
            'time_jumps': 0,
        }
        self._dropped = dict.fromkeys(DROP_CAUSES, 0)
        self._refused = dict.fromkeys(REFUSAL_CAUSES, 0)
        self._latency = LatencyWindow(latency_window)
        self._integrate = LatencyWindow(latency_window)
        self._completion_last_s = float('nan')
        self._objects_last = 0
        self._volume = (0.0, None, None, 0)
        self._model_error = ''

    def received(self, stream: str) -> None:
        """Count one message of ``stream`` ('depth', 'color' or 'pose')."""
        if stream not in ('depth', 'color', 'pose'):
            raise ValueError(f'unknown stream {stream!r}')
        with self._lock:
            self._counts[stream] += 1

    def dropped(self, cause: str, n: int = 1) -> None:
        if cause not in self._dropped:
            raise ValueError(f'unknown drop cause {cause!r}; known: {DROP_CAUSES}')
        with self._lock:
            self._dropped[cause] += n

    def refused(self, cause: str) -> None:
        """Count a refused request (e.g. a completion on an empty volume)."""
        if cause not in self._refused:
            raise ValueError(f'unknown refusal cause {cause!r}; known: {REFUSAL_CAUSES}')
        with self._lock:
            self._refused[cause] += 1

    def time_jumped(self, n: int = 1) -> None:
        """Count clock jumps (stamps going back): events, not dropped inputs."""
        with self._lock:
            self._counts['time_jumps'] += int(n)

    def fused(self, latency_s: float, integrate_s: float, with_color: bool = True) -> None:
        """Count a fused frame: arrival -> fused latency and time inside integrate (s)."""
        with self._lock:
            self._counts['fused'] += 1
            self._counts['fused_without_color'] += not with_color
            self._latency.add(latency_s)
            self._integrate.add(integrate_s)

    def completed(self, duration_s: float, num_objects: int) -> None:
        with self._lock:
            self._counts['completions'] += 1
            self._completion_last_s = float(duration_s)
            self._objects_last = int(num_objects)

    def set_volume(self, memory_bytes: int, min_m, max_m, keyframes: int) -> None:
        """Record the volume's memory and observed extent (``min_m``/``max_m`` None if empty)."""

        def to_tuple(v):
            return None if v is None else tuple(float(x) for x in v)

        with self._lock:
            self._volume = (memory_bytes / 2**20, to_tuple(min_m), to_tuple(max_m), int(keyframes))

    def set_model_error(self, message: str) -> None:
        with self._lock:
            self._model_error = message

    def snapshot(self) -> StatsSnapshot:
        with self._lock:
            memory_mb, vmin, vmax, keyframes = self._volume
            return StatsSnapshot(
                depth_received=self._counts['depth'],
                color_received=self._counts['color'],
                pose_received=self._counts['pose'],
                frames_fused=self._counts['fused'],
                dropped=dict(self._dropped),
                fusion_latency_p50_ms=self._latency.percentile_ms(50),
                fusion_latency_p95_ms=self._latency.percentile_ms(95),
                fusion_latency_max_ms=self._latency.max_ms(),
                integrate_p50_ms=self._integrate.percentile_ms(50),
                integrate_p95_ms=self._integrate.percentile_ms(95),
                completions=self._counts['completions'],
                completion_last_ms=self._completion_last_s * 1e3,
                objects_last=self._objects_last,
                volume_memory_mb=memory_mb,
                volume_min_m=vmin,
                volume_max_m=vmax,
                keyframes=keyframes,
                model_error=self._model_error,
                frames_fused_without_color=self._counts['fused_without_color'],
                refused=dict(self._refused),
                time_jumps=self._counts['time_jumps'],
            )


class WarnThrottle:
    """
    Decides when to log a warning for a cause: its first occurrence, then at most once per period.

    ``should_log(cause, now_s)`` returns ``(log_it, suppressed)`` where ``suppressed`` is how many
    occurrences were not logged since the last logged one (to say "... and 12 more").
    """

    def __init__(self, period_s: float):
        if period_s < 0:
            raise ValueError(f'period_s must be >= 0, got {period_s}')
        self.period_s = float(period_s)
        self._last_s: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}
        self._lock = threading.Lock()

    def should_log(self, cause: str, now_s: float) -> tuple[bool, int]:
        with self._lock:
            last = self._last_s.get(cause)
            if last is None or now_s - last >= self.period_s:
                self._last_s[cause] = now_s
                return True, self._suppressed.pop(cause, 0)
            self._suppressed[cause] = self._suppressed.get(cause, 0) + 1
            return False, 0
