"""
Pairs depth frames with colour and a camera pose by timestamp (no message_filters here).

Pure Python and thread-safe: the node's callbacks and the offline replay push messages in with
``add_depth`` / ``add_color`` / ``add_pose`` and get back the frames that became complete. Payloads
are opaque (arrays or messages); poses are ``T_world_cam`` (4, 4) float64.

Rules, with ``slop = SyncConfig.slop_s`` and ``now`` = the newest stamp seen on any stream:

- colour: the colour nearest in time within the slop. A depth frame stops waiting for colour and
  goes out depth-only (geometry is still fused) when no colour has ever arrived (unless
  ``expect_color``: a bag known to have colour), a colour newer than ``t + slop`` has arrived, or
  ``now > t + color_timeout_s``.
- pose: interpolated between the two poses bracketing ``t`` when both are within the slop
  (``interpolate_poses``), else the nearest pose within the slop. The frame waits while there is
  no pose on one side of ``t`` (at or before, at or after) and ``now <= t + pose_timeout_s`` (pose
  sources such as SLAM lag behind the images, or arrive out of order); then a frame without a
  usable pose is dropped as ``pose missing`` (no pose at or before ``t`` within reach), ``pose
  too old`` (newest pose older than ``t - slop``) or ``pose gap`` (poses on both sides, none
  within the slop).
- bounded queues keep the newest: pending depth over ``max_pending`` drops the oldest
  (``queue overflow``); colour and pose buffers forget their oldest entries.
- clock jumps: a stamp more than ``time_jump_s`` behind ``now`` (a bag looped back, a clock
  reset, or the return to normal stamps after an outlier stamped in the future) means time
  jumped. As tf2's buffer does, the synchroniser then forgets everything it holds (pending depth
  frames are dropped as ``time jump``) and starts over from that stamp; ``time_jumps`` counts the
  events. Without this, one future stamp would make every later frame wait "too long".
"""

from bisect import bisect_left, bisect_right, insort
from collections import Counter
from dataclasses import dataclass
import threading
from typing import Any

import numpy as np

from msg_adapters.pose import matrix_from_translation_quaternion, quaternion_from_matrix
from revealnet_core.settings import setting, validate

# The scan session's drop cause of each synchroniser drop reason, and what it means.
SYNC_DROP_CAUSES = {
    'queue overflow': ('queue_full', 'too many depth frames waiting for their pose / colour'),
    'pose missing': ('no_pose', 'no pose at or before the depth stamp within the slop'),
    'pose too old': ('no_pose', 'the newest pose is older than the depth stamp minus the slop'),
    'pose gap': ('no_pose', 'poses on both sides of the depth stamp, none within the slop'),
    'time jump': ('time_jump', 'stamps jumped back; the synchroniser started over'),
}


@dataclass(frozen=True)
class SyncConfig:
    """Timestamp pairing of depth, colour and pose."""

    slop_s: float = setting(
        0.02,
        'Largest stamp difference (s) between paired depth, colour and pose messages.',
        low=0.0,
        high=10.0,
    )
    max_pending: int = setting(
        30,
        'Depth frames waiting for their colour / pose; the oldest is dropped.',
        low=1,
        high=10000,
    )
    max_colors: int = setting(30, 'Colour frames kept for matching.', low=1, high=10000)
    max_poses: int = setting(
        400, 'Poses kept for matching (poses may come at a high rate).', low=1, high=100000
    )
    color_timeout_s: float = setting(
        0.2, 'Stream time (s) a depth frame waits for a late colour image.', low=0.0, high=60.0
    )
    pose_timeout_s: float = setting(
        0.5, 'Stream time (s) a depth frame waits for a late pose.', low=0.0, high=60.0
    )
    interpolate_poses: bool = setting(
        True, 'Interpolate the pose between the two poses bracketing the depth stamp.'
    )
    expect_color: bool = setting(
        False, 'Wait for colour even before the first colour image arrived.'
    )
    time_jump_s: float = setting(
        1.0,
        'A stamp this far (s) behind the newest one seen is a clock jump (bag looped, clock '
        'reset, or an earlier stamp far in the future): pending frames are dropped and pairing '
        'starts over. Must exceed the colour and pose timeouts.',
        low=0.01,
        high=3600.0,
    )

    def __post_init__(self):
        validate(self)
        if self.time_jump_s <= max(self.color_timeout_s, self.pose_timeout_s):
            raise ValueError(
                f'time_jump_s ({self.time_jump_s}) must exceed color_timeout_s '
                f'({self.color_timeout_s}) and pose_timeout_s ({self.pose_timeout_s})'
            )


@dataclass
class SyncedFrame:
    """One depth frame with its colour (or None) and its camera pose."""

    stamp_ns: int
    depth: Any
    T_world_cam: np.ndarray  # (4, 4) float64 at stamp_ns
    color: Any = None
    color_stamp_ns: int | None = None
    pose_stamp_ns: int | None = None  # the pose used; None when interpolated
    pose_interpolated: bool = False


def interpolate_pose(T_a: np.ndarray, T_b: np.ndarray, alpha: float) -> np.ndarray:
    """Pose a fraction ``alpha`` in [0, 1] from ``T_a`` to ``T_b`` (lerp + quaternion slerp)."""
    q_a = quaternion_from_matrix(T_a[:3, :3])
    q_b = quaternion_from_matrix(T_b[:3, :3])
    dot = float(np.dot(q_a, q_b))
    if dot < 0:
        q_b, dot = -q_b, -dot
    if dot > 0.9995:
        q = q_a + alpha * (q_b - q_a)
    else:
        theta = np.arccos(min(dot, 1.0))
        q = (np.sin((1 - alpha) * theta) * q_a + np.sin(alpha * theta) * q_b) / np.sin(theta)
    t = (1 - alpha) * T_a[:3, 3] + alpha * T_b[:3, 3]
    return matrix_from_translation_quaternion(t, q / np.linalg.norm(q))


class FrameSynchronizer:
    """Timestamp synchroniser of depth, colour and pose streams (see the module docstring)."""

    def __init__(self, config: SyncConfig = SyncConfig()):
        self.config = config
        self._slop_ns = int(round(config.slop_s * 1e9))
        self._color_timeout_ns = int(round(config.color_timeout_s * 1e9))
        self._pose_timeout_ns = int(round(config.pose_timeout_s * 1e9))
        self._jump_ns = int(round(config.time_jump_s * 1e9))
        self.time_jumps = 0  # clock jumps detected (each reset the synchroniser)
        self._lock = threading.Lock()
        self.drops = Counter()  # depth frames not emitted, by reason
        self._drops_reported = Counter()
        self._jumps_reported = 0
        self.counts = Counter()  # received / emitted per stream
        self._depth = []  # sorted (stamp_ns, seq, payload)
        self._colors = []  # sorted (stamp_ns, seq, payload)
        self._poses = []  # sorted (stamp_ns, seq, T_world_cam)
        self.reset()

    def reset(self) -> None:
        """Forget all queued messages (counters are kept)."""
        with self._lock:
            self._forget()

    def _forget(self) -> None:
        """Empty the queues in place (``_push`` may hold one of them), forget the stream time."""
        for queue in (self._depth, self._colors, self._poses):
            queue.clear()
        self._seq = 0
        self._now_ns = None

    def report_drops(self, drop, warn) -> int:
        """
        Hand the drops since the last call, each once, to ``drop(cause, text, n)`` under the
        scan session's causes (``SYNC_DROP_CAUSES``); ``warn(text)`` when the clock jumped since.
        Returns the number of clock jumps since the last call.
        """
        with self._lock:
            new = self.drops - self._drops_reported
            self._drops_reported = Counter(self.drops)
            jumps, self._jumps_reported = self.time_jumps - self._jumps_reported, self.time_jumps
        for reason, n in new.items():
            cause, why = SYNC_DROP_CAUSES[reason]
            drop(cause, f'{reason}: {why} (slop {self.config.slop_s} s)', n)
        if jumps:
            warn(
                f'time jump: a stamp more than {self.config.time_jump_s} s behind the newest '
                'one; pairing starts over (the volume is kept)'
            )
        return jumps

    @property
    def pending(self) -> int:
        """Depth frames waiting."""
        return len(self._depth)

    def add_depth(self, stamp_ns: int, depth) -> list[SyncedFrame]:
        """Queue a depth frame; returns the frames completed by it."""
        with self._lock:
            self.counts['depth'] += 1
            self._push(self._depth, stamp_ns, depth, None)
            while len(self._depth) > self.config.max_pending:
                self._depth.pop(0)
                self.drops['queue overflow'] += 1
            return self._resolve(final=False)

    def add_color(self, stamp_ns: int, color) -> list[SyncedFrame]:
        """Queue a colour frame; returns the frames completed by it."""
        with self._lock:
            self.counts['color'] += 1
            self._push(self._colors, stamp_ns, color, self.config.max_colors)
            return self._resolve(final=False)

    def add_pose(self, stamp_ns: int, T_world_cam: np.ndarray) -> list[SyncedFrame]:
        """Queue a camera pose ``(4, 4)``; returns the frames completed by it."""
        T_world_cam = np.asarray(T_world_cam, np.float64)
        if T_world_cam.shape != (4, 4) or not np.isfinite(T_world_cam).all():
            raise ValueError(
                f'T_world_cam must be a finite (4, 4) matrix, got shape {T_world_cam.shape}'
            )
        with self._lock:
            self.counts['pose'] += 1
            self._push(self._poses, stamp_ns, T_world_cam, self.config.max_poses)
            return self._resolve(final=False)

    def flush(self) -> list[SyncedFrame]:
        """Resolve every waiting depth frame with what has arrived (end of a bag)."""
        with self._lock:
            return self._resolve(final=True)

    def _push(self, queue: list, stamp_ns: int, payload, bound: int | None) -> None:
        stamp_ns = int(stamp_ns)
        if self._now_ns is not None and stamp_ns < self._now_ns - self._jump_ns:
            self._time_jump()
        self._seq += 1
        insort(queue, (stamp_ns, self._seq, payload), key=lambda item: (item[0], item[1]))
        if bound is not None and len(queue) > bound:
            del queue[: len(queue) - bound]
        self._now_ns = stamp_ns if self._now_ns is None else max(self._now_ns, stamp_ns)

    def _time_jump(self) -> None:
        """Drop the pending depth frames as ``time jump`` and forget every queued message."""
        self.drops['time jump'] += len(self._depth)
        self.time_jumps += 1
        self._forget()

    def _resolve(self, final: bool) -> list[SyncedFrame]:
        out, waiting = [], []
        for item in self._depth:
            frame = self._try_frame(item, final)
            if frame is None:
                waiting.append(item)
            elif frame is not False:
                out.append(frame)
        self._depth = waiting
        self.counts['emitted'] += len(out)
        self.counts['emitted without color'] += sum(f.color is None for f in out)
        return out

    def _try_frame(self, item, final: bool):
        """A SyncedFrame, None (keep waiting) or False (dropped, counted)."""
        t, _, depth = item
        slop, now = self._slop_ns, self._now_ns
        # colour
        color = color_t = None
        near = [c for c in self._colors if abs(c[0] - t) <= slop]
        if near:
            color_t, _, color = min(near, key=lambda c: abs(c[0] - t))
        elif not (
            final
            or (not self._colors and not self.config.expect_color)
            or (self._colors and self._colors[-1][0] > t + slop)
            or now > t + self._color_timeout_ns
        ):
            return None
        # pose
        poses = self._poses
        pose_wait_over = final or now > t + self._pose_timeout_ns
        if not poses:
            if pose_wait_over:
                self.drops['pose missing'] += 1
                return False
            return None
        i_before = bisect_right(poses, t, key=lambda p: p[0])  # poses[:i_before] are <= t
        i_after = bisect_left(poses, t, key=lambda p: p[0])  # poses[i_after:] are >= t
        p_before = poses[i_before - 1] if i_before > 0 else None
        p_after = poses[i_after] if i_after < len(poses) else None
        if (p_before is None or p_after is None) and not pose_wait_over:
            return None
        ok_before = p_before is not None and t - p_before[0] <= slop
        ok_after = p_after is not None and p_after[0] - t <= slop
        frame = SyncedFrame(
            stamp_ns=t, depth=depth, T_world_cam=None, color=color, color_stamp_ns=color_t
        )
        if ok_before and ok_after and p_before[0] != p_after[0] and self.config.interpolate_poses:
            alpha = (t - p_before[0]) / (p_after[0] - p_before[0])
            frame.T_world_cam = interpolate_pose(p_before[2], p_after[2], alpha)
            frame.pose_interpolated = True
        elif ok_before or ok_after:
            candidates = [p for p, ok in ((p_before, ok_before), (p_after, ok_after)) if ok]
            best = min(candidates, key=lambda p: abs(p[0] - t))
            frame.T_world_cam, frame.pose_stamp_ns = best[2].copy(), best[0]
        else:
            if p_after is None:
                self.drops['pose too old'] += 1
            else:
                self.drops['pose missing' if p_before is None else 'pose gap'] += 1
            return False
        return frame
