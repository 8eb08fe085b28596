"""
Camera poses from tf: depth frames wait for ``T_world_cam`` at their stamp (pure, no ROS).

Real robots publish the camera pose only as a chain on ``/tf`` + ``/tf_static`` (``map -> odom ->
base_link -> camera_link -> camera_color_optical_frame``, the camera extrinsics static). The node
and ``revealnet replay`` share this stage: :class:`TFPoseSource` feeds every ``tf2_msgs/TFMessage``
into a :class:`~revealnet_core.geometry.tf_buffer.TFBuffer` and holds each depth frame until the
transform ``world_frame <- header.frame_id`` is known at its stamp (tf2's ``MessageFilter``). A
ready frame comes out as :class:`PoseFrame` ``(stamp_ns, item, T_world_cam)``: ``T_world_cam``
(4, 4) float64 maps points of the depth image's frame (the optical frame: x right, y down, z
forward, metres) into ``world_frame``. The caller hands it on to the ``FrameSynchronizer``
(``TFPoseUpdate.to_synchronizer``: ``sync.add_pose(stamp, T)`` then ``sync.add_depth(stamp,
item)``, keeping the frames both complete), so colour pairing is unchanged and the pose used is
exactly the one at the depth stamp.

Rules, with ``now`` = the stream time, the newest stamp seen on a depth frame or a dynamic
(``/tf``) transform (``/tf_static`` stamps are not times), and ``wait = TFPoseConfig.tf_wait_s``:

- a frame at ``t`` is released as soon as every dynamic transform of its chain has data at or
  after ``t`` (``TFBuffer.latest_common_time >= t``: the lookup interpolates, never holds a stale
  value); a chain of static transforms only is ready at once. A depth stamp of 0 looks up the
  latest common time, as tf2 does for ``Time(0)``.
- it waits while ``now <= t + wait``; then it is looked up once more, within the buffer's
  ``extrapolation_tolerance_s``, and dropped as ``no_transform`` if that fails too (the text says
  why: unknown frame, unconnected trees, extrapolation). ``flush()`` (the end of a bag) gives every
  waiting frame that last lookup.
- a depth image without ``frame_id`` is dropped at once (``no_transform``); more than
  ``tf_max_pending`` waiting frames drop the oldest (``queue_full``).
- a refused transform (NaN, an unnormalised quaternion, a loop, ...) is reported with its
  :class:`~revealnet_core.geometry.tf_buffer.TFError` (``cause``) and counted as ``bad_transform``;
  the other transforms of its message are stored.
- time jumps: a stamp more than ``tf.time_jump_s`` behind ``now`` (a bag looped, a simulator
  restarted) clears the dynamic transforms and drops the waiting frames (``time_jump``); static
  transforms stay. The synchroniser downstream sees the same jump in the released stamps and
  counts the event, so :meth:`TFPoseUpdate.report` counts only the drops.
- ``world_frame=None`` picks the world frame from the tree: ``'map'`` once the tree has it, else,
  when the first frame's wait is over, the root of that frame's tree if the chain holds a moving
  (dynamic) transform (``odom`` on a robot without localisation). Once picked it stays.

Every method returns a :class:`TFPoseUpdate` (frames ready, frames dropped with their cause,
refused transforms, notices); the class is thread-safe (one lock).
"""

from bisect import insort
from dataclasses import dataclass, field
import threading
from typing import Any, NamedTuple

import numpy as np

from msg_adapters.tf import feed
from msg_adapters.types import header_stamp_ns
from revealnet_core.geometry.tf_buffer import TFBuffer, TFBufferConfig, TFError
from revealnet_core.settings import group, setting, validate

DEFAULT_WORLD_FRAME = 'map'  # the world frame taken by world_frame=None when the tree has it
# where camera poses come from: a pose topic, tf, or auto (the topic when there is one, else tf)
POSE_SOURCES = ('auto', 'topic', 'tf')


@dataclass(frozen=True)
class TFPoseConfig:
    """Camera poses from ``/tf`` + ``/tf_static``: how long frames wait, the TF buffer."""

    tf_wait_s: float = setting(
        0.2,
        'Stream time (s) a depth frame waits for the transform world_frame <- its frame_id at its '
        'stamp; then it is dropped (no_transform).',
        low=0.0,
        high=10.0,
    )
    tf_max_pending: int = setting(
        30,
        'Depth frames waiting for their transform; beyond, the oldest is dropped (queue_full).',
        low=1,
        high=10000,
    )
    buffer: TFBufferConfig = group(TFBufferConfig, prefix='tf')

    def __post_init__(self):
        validate(self)
        if self.tf_wait_s >= self.buffer.time_jump_s:
            raise ValueError(
                f'tf_wait_s ({self.tf_wait_s}) must be below tf.time_jump_s '
                f'({self.buffer.time_jump_s}): a transform that late would count as a time jump'
            )


class PoseFrame(NamedTuple):
    """A depth frame whose pose is known: ``T_world_cam`` (4, 4) float64 at ``stamp_ns``."""

    stamp_ns: int
    item: Any  # the caller's payload (a message, a decoded image)
    T_world_cam: np.ndarray


class TFPoseDrop(NamedTuple):
    """A depth frame dropped: ``cause`` from ``DROP_CAUSES``, ``text`` says why."""

    cause: str  # 'no_transform', 'queue_full' or 'time_jump'
    text: str
    stamp_ns: int
    item: Any


@dataclass
class TFPoseUpdate:
    """What one call of :class:`TFPoseSource` did."""

    ready: list[PoseFrame] = field(default_factory=list)  # in stamp order
    dropped: list[TFPoseDrop] = field(default_factory=list)
    errors: list[TFError] = field(default_factory=list)  # refused transforms (``.cause``)
    notices: list[str] = field(default_factory=list)  # 'reparent' of stored transforms
    time_jump: bool = False  # the stamps jumped back: waiting frames dropped, /tf cleared

    def report(self, drop) -> None:
        """
        Count every dropped frame and refused transform once: ``drop(cause, text, n)`` (e.g.
        ``ScanSession.drop``); refused transforms go under ``bad_transform``.
        """
        for d in self.dropped:
            drop(d.cause, d.text, 1)
        for err in self.errors:
            drop('bad_transform', f'tf transform refused ({err.cause}): {err}', 1)

    def to_synchronizer(self, sync) -> list:
        """
        Hand the ready frames to ``sync`` (a ``FrameSynchronizer``): each pose, then its depth
        frame. Returns every ``SyncedFrame`` they completed; a pose can also complete an earlier
        frame (one whose wait for colour ran out), so neither call's frames may be ignored.
        """
        synced = []
        for stamp_ns, item, T_world_cam in self.ready:
            synced += sync.add_pose(stamp_ns, T_world_cam)
            synced += sync.add_depth(stamp_ns, item)
        return synced


class _Waiting:
    """A depth frame waiting for its transform."""

    __slots__ = ('stamp_ns', 'seq', 'frame_id', 'item', 'why')

    def __init__(self, stamp_ns: int, seq: int, frame_id: str, item):
        self.stamp_ns = stamp_ns
        self.seq = seq
        self.frame_id = frame_id
        self.item = item
        self.why = 'no transform tried yet'  # why the last lookup failed


def _order(w: _Waiting) -> tuple[int, int]:
    return w.stamp_ns, w.seq


def _dynamic_stamps(msg) -> list[int]:
    """The readable, non-negative stamps (ns) of a TFMessage's transforms."""
    stamps = []
    for ts in getattr(msg, 'transforms', ()):
        try:
            stamp = header_stamp_ns(ts)
        except (AttributeError, TypeError, ValueError):
            continue  # feed() reports it
        if stamp >= 0:
            stamps.append(stamp)
    return stamps


class TFPoseSource:
    """Depth frames wait for ``T_world_cam`` from ``/tf`` (see the module docstring)."""

    def __init__(self, config: TFPoseConfig = TFPoseConfig(), world_frame: str | None = 'map'):
        """
        Args:
            config: the wait, the bound on waiting frames and the TF buffer's settings.
            world_frame: the fixed frame of the poses; None picks it from the tree
                (``'map'``, else the root of the depth frame's tree).
        """
        self.config = config
        self.buffer = TFBuffer(config.buffer)
        if world_frame is not None and not str(world_frame).lstrip('/'):
            raise ValueError(f'world_frame must name a frame, got {world_frame!r}')
        self._world = None if world_frame is None else str(world_frame).lstrip('/')
        self._wait_ns = round(config.tf_wait_s * 1e9)
        self._jump_ns = round(config.buffer.time_jump_s * 1e9)
        self._lock = threading.Lock()
        self._waiting: list[_Waiting] = []  # sorted by (stamp, seq)
        self._seq = 0
        self._now_ns: int | None = None
        self.time_jumps = 0  # jumps back of the stamps seen (each dropped the waiting frames)

    @property
    def world_frame(self) -> str | None:
        """The world frame (None while ``world_frame=None`` has not picked one yet)."""
        return self._world

    @property
    def pending(self) -> int:
        """Depth frames waiting for their transform."""
        return len(self._waiting)

    # -- input ----------------------------------------------------------------------------------

    def add_tf(self, msg, static: bool) -> TFPoseUpdate:
        """
        Feed a ``tf2_msgs/TFMessage`` (``static``: from ``/tf_static``) and retry the waiting
        frames. Refused transforms are in ``errors``; the others are stored.
        """
        update = TFPoseUpdate()
        with self._lock:
            if not static:
                stamps = _dynamic_stamps(msg)
                if stamps:
                    self._advance(max(stamps), update)
            result = feed(self.buffer, msg, bool(static))
            update.errors.extend(result.errors)
            for notice in result.notices:
                if notice != 'time_jump':
                    update.notices.append(notice)
                elif not update.time_jump:
                    # one edge jumped back (the buffer cleared /tf) though the message's newest
                    # stamp did not: the waiting frames' transforms are gone all the same
                    self._jumped(update, clear_buffer=False)
            self._retry(update, final=False)
        return update

    def add_depth(self, stamp_ns: int, frame_id: str, item) -> TFPoseUpdate:
        """
        Queue a depth frame of ``frame_id`` (``header.frame_id``) at ``stamp_ns`` (ns); ready
        frames (this one, when its transform is known, or older ones whose wait ended) are in
        ``ready``.
        """
        stamp_ns = int(stamp_ns)
        update = TFPoseUpdate()
        with self._lock:
            self._advance(stamp_ns, update)
            frame = frame_id.lstrip('/') if isinstance(frame_id, str) else ''
            if not frame:
                update.dropped.append(
                    TFPoseDrop(
                        'no_transform',
                        f'depth image has no frame_id (stamp {stamp_ns} ns): its transform to '
                        f'{self._world or "the world frame"} cannot be looked up in tf',
                        stamp_ns,
                        item,
                    )
                )
            else:
                self._seq += 1
                insort(self._waiting, _Waiting(stamp_ns, self._seq, frame, item), key=_order)
                while len(self._waiting) > self.config.tf_max_pending:
                    w = self._waiting.pop(0)
                    update.dropped.append(
                        TFPoseDrop(
                            'queue_full',
                            f'more than {self.config.tf_max_pending} depth frames waiting for '
                            f'their transform; dropped the oldest ({w.frame_id!r} at '
                            f'{w.stamp_ns} ns; {w.why})',
                            w.stamp_ns,
                            w.item,
                        )
                    )
            self._retry(update, final=False)
        return update

    def flush(self) -> TFPoseUpdate:
        """Look every waiting frame up a last time (end of a bag); the rest is dropped."""
        update = TFPoseUpdate()
        with self._lock:
            self._retry(update, final=True)
        return update

    def reset(self, static: bool = False) -> None:
        """
        Forget the waiting frames (not counted, like ``FrameSynchronizer.reset``), the dynamic
        transforms and the stream time; ``static`` also the static transforms.
        """
        with self._lock:
            self._waiting.clear()
            self._now_ns = None
            if static:
                self.buffer.reset()
            else:
                self.buffer.clear_dynamic()

    # -- internals (lock held) ------------------------------------------------------------------

    def _advance(self, stamp_ns: int, update: TFPoseUpdate) -> None:
        """Move the stream time to ``stamp_ns``; a jump back beyond ``time_jump_s`` restarts."""
        if self._now_ns is not None and stamp_ns < self._now_ns - self._jump_ns:
            self._jumped(update, clear_buffer=True)
            self._now_ns = stamp_ns
        else:
            self._now_ns = stamp_ns if self._now_ns is None else max(self._now_ns, stamp_ns)

    def _jumped(self, update: TFPoseUpdate, clear_buffer: bool) -> None:
        jump_s = self.config.buffer.time_jump_s
        for w in self._waiting:
            update.dropped.append(
                TFPoseDrop(
                    'time_jump',
                    f'waiting for its transform when the stamps jumped back more than {jump_s} s '
                    '(bag looped, clock reset); the dynamic transforms were cleared',
                    w.stamp_ns,
                    w.item,
                )
            )
        self._waiting.clear()
        if clear_buffer:
            self.buffer.clear_dynamic()
        self.time_jumps += 1
        update.time_jump = True

    def _retry(self, update: TFPoseUpdate, final: bool) -> None:
        keep = []
        for w in self._waiting:
            expired = final or self._now_ns > w.stamp_ns + self._wait_ns
            T = self._lookup(w, expired)
            if T is not None:
                update.ready.append(PoseFrame(w.stamp_ns, w.item, T))
            elif expired:
                world = self._world or 'the world frame'
                when = 'by the end of the stream' if final else f'within {self.config.tf_wait_s} s'
                update.dropped.append(
                    TFPoseDrop(
                        'no_transform',
                        f'no transform {world!r} <- {w.frame_id!r} at {w.stamp_ns} ns {when}: '
                        f'{w.why}',
                        w.stamp_ns,
                        w.item,
                    )
                )
            else:
                keep.append(w)
        self._waiting = keep

    def _lookup(self, w: _Waiting, expired: bool) -> np.ndarray | None:
        """``T_world_frame`` at the frame's stamp, or None (``w.why`` says why)."""
        world = self._pick_world(w, expired)
        if world is None:
            return None
        try:
            latest = self.buffer.latest_common_time(world, w.frame_id)
            if 0 < latest < w.stamp_ns and not expired:
                w.why = f'the newest transforms of the chain are at {latest} ns, before the stamp'
                return None
            return self.buffer.lookup(world, w.frame_id, w.stamp_ns)
        except TFError as err:
            w.why = f'{err.cause}: {err}'
            return None

    def _pick_world(self, w: _Waiting, expired: bool) -> str | None:
        """The world frame; with ``world_frame=None`` chosen from the tree (module docstring)."""
        if self._world is not None:
            return self._world
        frames = self.buffer.frames()
        if DEFAULT_WORLD_FRAME in frames:
            self._world = DEFAULT_WORLD_FRAME
            return self._world
        if w.frame_id not in frames:
            w.why = f'frame {w.frame_id!r} is unknown (no transform names it)'
            return None
        root = w.frame_id
        while (parent := self.buffer.parent_of(root)) is not None:
            root = parent
        if self.buffer.latest_common_time(root, w.frame_id) == 0:
            w.why = (
                f'no world frame: the tree of {w.frame_id!r} (root {root!r}) has no '
                f'{DEFAULT_WORLD_FRAME!r} frame and no moving transform; name the world frame'
            )
            return None
        if not expired:
            w.why = f'waiting for a {DEFAULT_WORLD_FRAME!r} frame above {root!r}'
            return None
        self._world = root
        return root


class PoseFrameError(ValueError):
    """A topic pose that cannot be made the depth frame's pose (``pose_frame_mismatch``)."""

    cause = 'pose_frame_mismatch'


def compose_pose_with_extrinsic(
    T_world_child: np.ndarray,
    child_frame: str | None,
    depth_frame: str | None,
    buffer: TFBuffer,
    stamp_ns: int = 0,
) -> np.ndarray:
    """
    ``T_world_depth`` (4, 4) float64 from a topic pose of ``child_frame`` (pose_source=topic).

    ``T_world_child`` is the pose of ``child_frame`` (a TransformStamped's or an Odometry's
    ``child_frame_id``; a PoseStamped has none: pass '' or None) in the world frame. When the
    child frame is the depth image's frame (``depth_frame``, its ``header.frame_id``), or either
    name is empty (nothing to check), the pose is returned as it is. Otherwise it is composed with
    the extrinsic from tf, ``T_world_depth = T_world_child @ T_child_depth`` (``buffer.lookup(
    child, depth, stamp_ns)``: meant for static extrinsics, e.g. ``base_link -> camera_link ->
    camera_color_optical_frame`` on ``/tf_static``; ``stamp_ns`` 0 = the latest). Raises
    :class:`PoseFrameError` (``pose_frame_mismatch``) when tf has no such transform.
    """
    T_world_child = np.asarray(T_world_child, np.float64)
    child = (child_frame or '').lstrip('/')
    depth = (depth_frame or '').lstrip('/')
    if not child or not depth or child == depth:
        return T_world_child
    try:
        T_child_depth = buffer.lookup(child, depth, int(stamp_ns))
    except TFError as err:
        raise PoseFrameError(
            f'the pose is of frame {child!r} but the depth image is in {depth!r}, and tf has no '
            f'transform {child!r} <- {depth!r} ({err.cause}: {err}); publish that extrinsic on '
            '/tf_static or a pose of the depth frame'
        ) from None
    return T_world_child @ T_child_depth


__all__ = [
    'POSE_SOURCES',
    'PoseFrame',
    'PoseFrameError',
    'TFPoseConfig',
    'TFPoseDrop',
    'TFPoseSource',
    'TFPoseUpdate',
    'compose_pose_with_extrinsic',
]
