"""
A small pure TF buffer: ``/tf`` + ``/tf_static`` transforms in, ``T_target_source`` out (no ROS).

Frames form a tree. Each child frame has one edge to its parent holding ``T_parent_child``: the
pose of the child in the parent frame, the (4, 4) float64 matrix that maps child-frame points into
the parent frame (translation in metres, quaternion ``(x, y, z, w)``), as in a
``geometry_msgs/TransformStamped`` from ``header.frame_id`` (parent) to ``child_frame_id``.

Semantics follow tf2's ``BufferCore``, with these choices:

- **Static** edges are valid at all times. **Dynamic** edges keep their stamps (nanoseconds)
  within ``cache_s`` behind the newest stamp of that edge; a lookup interpolates between the two
  bracketing stamps (linear translation, quaternion slerp). Outside an edge's range by at most
  ``extrapolation_tolerance_s`` it holds the nearest value; further out it raises
  :class:`TFExtrapolationError` (tf2 refuses any extrapolation; the tolerance absorbs small
  offsets between the stamps of different publishers).
- ``stamp_ns == 0`` in a lookup means the **latest common time** of the chain: the oldest of the
  newest stamps of its dynamic edges (tf2's ``getLatestCommonTime``; any time for a chain of
  static edges only). :meth:`TFBuffer.latest_common_time` tells which stamp that is.
- **Quaternions**: NaN / inf refused; ``abs(|q|^2 - 1) > 0.01`` refused, as tf2 refuses
  ``TF_DENORMALIZED_QUATERNION`` (a zero quaternion included); the rest is normalised.
- **Re-parenting**: a child has one edge at a time. A transform naming another parent, or switching
  the child between static and dynamic, replaces the child's edge and drops its history;
  :meth:`TFBuffer.set_transform` returns the notice ``'reparent'``. (tf2 stores the parent per
  stamp; one edge per child keeps lookups and the loop check simple, and real trees re-parent
  rarely.) An edge that would close a loop is refused (:class:`TFLoopError`).
- **Time jumps**: tf2 clears its buffer when the ROS clock jumps back. This buffer has no clock:
  the caller calls :meth:`TFBuffer.clear_dynamic` on a clock jump, and a dynamic stamp more than
  ``time_jump_s`` older than the newest stamp of its own edge (a bag loop, a simulator restart) is
  taken as one: every dynamic transform is dropped, the new one is stored and ``set_transform``
  returns the notice ``'time_jump'``. Smaller disorder (late messages) is inserted in order.
- A **repeated stamp** on an edge replaces the stored value (tf2 keeps the old one and warns
  ``TF_REPEATED_DATA``).
- **Frame names** lose their leading ``'/'`` characters (ROS 1 style names).
- **Memory**: at most ``max_frames`` frames (more are refused, :class:`TFCapacityError`); each
  dynamic edge holds ``cache_s`` of stamps.

Every refusal is a :class:`TFError` (a ValueError) whose ``cause`` is a short name from
:data:`SET_CAUSES` / :data:`LOOKUP_CAUSES`, for the node to count. Thread-safe: every method holds
one lock; a lookup costs ``O(chain length * log(stamps per edge))``.
"""

import bisect
from dataclasses import dataclass
import math
import threading

import numpy as np

from revealnet_core.settings import setting, validate

# tf2's QUATERNION_NORMALIZATION_TOLERANCE, on abs(x^2 + y^2 + z^2 + w^2 - 1)
QUATERNION_NORM_TOLERANCE = 1e-2

# causes of refused transforms (set_transform), of stored ones worth counting, of failed lookups
SET_CAUSES = ('bad_frame', 'bad_stamp', 'bad_transform', 'tf_loop', 'too_many_frames')
NOTICE_CAUSES = ('reparent', 'time_jump')
LOOKUP_CAUSES = ('bad_frame', 'bad_stamp', 'no_transform', 'extrapolation')


@dataclass(frozen=True)
class TFBufferConfig:
    """How long and how far the TF buffer keeps and extends transforms."""

    cache_s: float = setting(
        10.0,
        'How long dynamic transforms are kept, behind the newest stamp of their edge (s).',
        low=0.1,
        high=3600.0,
    )
    extrapolation_tolerance_s: float = setting(
        0.05,
        'A lookup up to this far before the oldest / after the newest stamp of a dynamic '
        'transform holds that value; further out it is refused as extrapolation (s).',
        low=0.0,
        high=10.0,
    )
    time_jump_s: float = setting(
        1.0,
        'A dynamic transform this much older than the newest of its edge is a jump back in time '
        '(bag loop, simulator restart): all dynamic transforms are dropped first (s, '
        '<= cache_s).',
        low=0.001,
        high=3600.0,
    )
    max_frames: int = setting(
        1000,
        'The most frames the TF buffer holds; transforms adding more are refused.',
        low=2,
        high=1_000_000,
    )

    def __post_init__(self):
        validate(self)
        if self.time_jump_s > self.cache_s:
            raise ValueError(
                f'time_jump_s ({self.time_jump_s}) must be <= cache_s ({self.cache_s})'
            )


class TFError(ValueError):
    """A refused transform or a failed lookup; ``cause`` names why (snake_case)."""

    def __init__(self, cause: str, message: str):
        super().__init__(message)
        self.cause = cause


class TFInvalidError(TFError):
    """Bad input: ``bad_frame`` (empty / equal names), ``bad_stamp`` or ``bad_transform``."""


class TFLoopError(TFError):
    """An edge that would close a loop in the tree (``tf_loop``)."""

    def __init__(self, message: str):
        super().__init__('tf_loop', message)


class TFCapacityError(TFError):
    """A transform that would take the buffer past ``max_frames`` (``too_many_frames``)."""

    def __init__(self, message: str):
        super().__init__('too_many_frames', message)


class TFLookupError(TFError):
    """Frames unknown or not connected (``no_transform``)."""

    def __init__(self, message: str):
        super().__init__('no_transform', message)


class TFExtrapolationError(TFError):
    """
    A lookup outside an edge's stamps by more than the tolerance (``extrapolation``).

    ``parent`` / ``child`` name the edge, ``by_s`` how far outside (s, > 0).
    """

    def __init__(self, message: str, parent: str, child: str, by_s: float):
        super().__init__('extrapolation', message)
        self.parent = parent
        self.child = child
        self.by_s = by_s


@dataclass(frozen=True)
class StampedTransform:
    """One transform as read from a message: ``T_parent_child`` at ``stamp_ns``."""

    parent: str  # header.frame_id
    child: str  # child_frame_id
    stamp_ns: int  # header.stamp in nanoseconds
    translation: tuple[float, float, float]  # metres, child origin in the parent frame
    quaternion_xyzw: tuple[float, float, float, float]  # child orientation in the parent frame


def normalize_frame(name) -> str:
    """A frame name without its leading ``'/'``; raises TFInvalidError (bad_frame) when empty."""
    if not isinstance(name, str):
        raise TFInvalidError('bad_frame', f'frame name must be a string, got {name!r}')
    stripped = name.lstrip('/')
    if not stripped:
        raise TFInvalidError('bad_frame', f'empty frame name {name!r}')
    return stripped


def _check_stamp(stamp_ns) -> int:
    if isinstance(stamp_ns, bool) or not isinstance(stamp_ns, (int, np.integer)):
        raise TFInvalidError('bad_stamp', f'stamp_ns must be an integer, got {stamp_ns!r}')
    if stamp_ns < 0:
        raise TFInvalidError('bad_stamp', f'stamp_ns must be non-negative, got {stamp_ns}')
    return int(stamp_ns)


def _rotation(q: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation of a unit quaternion ``(x, y, z, w)`` (``matrix_from_quaternion``)."""
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _matrix(t: np.ndarray, q: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = _rotation(q)
    T[:3, 3] = t
    return T


def _invert(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    R = T[:3, :3].T
    out[:3, :3] = R
    out[:3, 3] = -R @ T[:3, 3]
    return out


def slerp(q0: np.ndarray, q1: np.ndarray, alpha: float) -> np.ndarray:
    """
    Unit quaternion ``alpha`` of the way from ``q0`` to ``q1`` (both unit, ``(4,)``) along the
    shorter arc; the angle is taken with ``atan2`` so that it is exact for small rotations too.
    """
    if np.dot(q0, q1) < 0:
        q1 = -q1
    theta = 2.0 * math.atan2(np.linalg.norm(q0 - q1), np.linalg.norm(q0 + q1))
    if theta < 1e-12:
        return q0.copy()
    s = math.sin(theta)
    q = (math.sin((1 - alpha) * theta) / s) * q0 + (math.sin(alpha * theta) / s) * q1
    return q / np.linalg.norm(q)


class _Edge:
    """The edge ``parent -> child``: one static value, or dynamic values at sorted stamps."""

    __slots__ = ('parent', 'static', 'stamps', 'values', 'matrices')

    def __init__(self, parent: str, static: bool):
        self.parent = parent
        self.static = static
        self.stamps: list[int] = []  # sorted, unique (static: one, unused)
        self.values: list[tuple[np.ndarray, np.ndarray]] = []  # (translation, unit quaternion)
        self.matrices: list[np.ndarray] = []  # T_parent_child at each stamp

    def insert(self, stamp_ns: int, t: np.ndarray, q: np.ndarray) -> None:
        value, T = (t, q), _matrix(t, q)
        if self.static:
            self.stamps, self.values, self.matrices = [stamp_ns], [value], [T]
            return
        i = bisect.bisect_left(self.stamps, stamp_ns)
        if i < len(self.stamps) and self.stamps[i] == stamp_ns:
            self.values[i], self.matrices[i] = value, T
        else:
            self.stamps.insert(i, stamp_ns)
            self.values.insert(i, value)
            self.matrices.insert(i, T)

    def prune(self, cache_ns: int) -> None:
        """Drop the stamps more than ``cache_ns`` behind the newest."""
        i = bisect.bisect_left(self.stamps, self.stamps[-1] - cache_ns)
        if i > 0:
            del self.stamps[:i], self.values[:i], self.matrices[:i]


class TFBuffer:
    """
    A tree of static and dynamic transforms with interpolated lookups (see the module docstring).

    ``set_transform`` stores ``T_parent_child``; ``lookup(target, source, stamp_ns)`` returns
    ``T_target_source`` (4, 4) float64, mapping source-frame points into the target frame.
    """

    def __init__(self, config: TFBufferConfig | None = None):
        self.config = TFBufferConfig() if config is None else config
        self._cache_ns = round(self.config.cache_s * 1e9)
        self._tolerance_ns = round(self.config.extrapolation_tolerance_s * 1e9)
        self._jump_ns = round(self.config.time_jump_s * 1e9)
        self._edges: dict[str, _Edge] = {}  # child -> its edge to the parent
        self._refs: dict[str, int] = {}  # frame -> number of edges naming it (the known frames)
        self._lock = threading.Lock()

    # -- input ----------------------------------------------------------------------------------

    def set_transform(
        self,
        parent: str,
        child: str,
        stamp_ns: int,
        translation,
        quaternion_xyzw,
        static: bool = False,
    ) -> str | None:
        """
        Store ``T_parent_child`` at ``stamp_ns`` (ns; ignored for a static edge).

        ``translation`` (3,) metres and ``quaternion_xyzw`` (4,): the child's pose in the parent
        frame. Returns None, or a notice from :data:`NOTICE_CAUSES` when the transform was stored
        after dropping data (``'reparent'``, ``'time_jump'``). Raises a :class:`TFError`
        (cause in :data:`SET_CAUSES`) and stores nothing when the transform is refused.
        """
        parent, child = normalize_frame(parent), normalize_frame(child)
        if parent == child:
            raise TFInvalidError('bad_frame', f'transform from {parent!r} to itself')
        stamp_ns = _check_stamp(stamp_ns)
        t, q = _check_values(parent, child, translation, quaternion_xyzw)
        static = bool(static)
        with self._lock:
            edge = self._edges.get(child)
            notice = None
            if edge is not None and (edge.parent != parent or edge.static != static):
                notice = 'reparent'
            elif edge is not None and not static and stamp_ns < edge.stamps[-1] - self._jump_ns:
                notice = 'time_jump'
            if edge is None or notice == 'reparent':
                self._check_new_edge(parent, child, edge)
                if edge is not None:
                    self._remove(child)
                edge = self._add(parent, child, static)
            elif notice == 'time_jump':
                self._clear_dynamic()
                edge = self._add(parent, child, static)
            edge.insert(stamp_ns, t, q)
            if not static:
                edge.prune(self._cache_ns)
            return notice

    def clear_dynamic(self) -> None:
        """Drop every dynamic transform (e.g. on a jump back of the clock); static ones stay."""
        with self._lock:
            self._clear_dynamic()

    clear = clear_dynamic  # tf2's name: its ``clear()`` keeps static transforms too

    def reset(self) -> None:
        """Drop every transform, static ones included."""
        with self._lock:
            self._edges.clear()
            self._refs.clear()

    # -- queries --------------------------------------------------------------------------------

    def frames(self) -> list[str]:
        """The known frames, sorted."""
        with self._lock:
            return sorted(self._refs)

    def parent_of(self, frame: str) -> str | None:
        """The parent of ``frame``, or None for a root or an unknown frame."""
        with self._lock:
            edge = self._edges.get(normalize_frame(frame))
            return None if edge is None else edge.parent

    def latest_common_time(self, target_frame: str, source_frame: str) -> int:
        """
        The newest stamp (ns) at which every dynamic edge between the frames has data: the
        oldest of their newest stamps; 0 when the chain is static only (or the frames equal).
        """
        with self._lock:
            return self._latest(self._chain(target_frame, source_frame))

    def lookup(self, target_frame: str, source_frame: str, stamp_ns: int) -> np.ndarray:
        """
        ``T_target_source`` (4, 4) float64 at ``stamp_ns`` (ns; 0 = the latest common time).

        Raises :class:`TFLookupError` (``no_transform``) for unknown or unconnected frames,
        :class:`TFExtrapolationError` (``extrapolation``) when ``stamp_ns`` lies outside a dynamic
        edge's stamps by more than ``extrapolation_tolerance_s``, :class:`TFInvalidError`
        (``bad_frame`` / ``bad_stamp``) for an empty name or a negative stamp.
        """
        stamp_ns = _check_stamp(stamp_ns)
        with self._lock:
            up_target, up_source = self._chain(target_frame, source_frame)
            if stamp_ns == 0:
                stamp_ns = self._latest((up_target, up_source))
            T_common_target = self._compose(up_target, stamp_ns)
            T_common_source = self._compose(up_source, stamp_ns)
        return _invert(T_common_target) @ T_common_source

    def lookup_or_none(
        self, target_frame: str, source_frame: str, stamp_ns: int
    ) -> np.ndarray | None:
        """:meth:`lookup`, or None where it would raise a :class:`TFError`."""
        try:
            return self.lookup(target_frame, source_frame, stamp_ns)
        except TFError:
            return None

    def can_transform(self, target_frame: str, source_frame: str, stamp_ns: int) -> bool:
        """Whether :meth:`lookup` would succeed."""
        return self.lookup_or_none(target_frame, source_frame, stamp_ns) is not None

    # -- internals (called with the lock held) --------------------------------------------------

    def _check_new_edge(self, parent: str, child: str, old: _Edge | None) -> None:
        """Refuse ``parent -> child`` when it closes a loop or adds frames beyond the cap."""
        frame = parent
        while frame in self._edges:
            if frame == child:
                break
            frame = self._edges[frame].parent
        if frame == child:
            raise TFLoopError(
                f'transform {parent!r} -> {child!r} refused: {child!r} is an ancestor of '
                f'{parent!r}, so it would close a loop'
            )
        added = len({parent, child} - self._refs.keys())
        # replacing the child's edge frees its old parent when nothing else names it
        freed = old is not None and old.parent != parent and self._refs[old.parent] == 1
        if len(self._refs) + added - freed > self.config.max_frames:
            raise TFCapacityError(
                f'transform {parent!r} -> {child!r} refused: the buffer holds '
                f'{len(self._refs)} frames, at most max_frames = {self.config.max_frames}'
            )

    def _add(self, parent: str, child: str, static: bool) -> _Edge:
        edge = self._edges[child] = _Edge(parent, static)
        for frame in (parent, child):
            self._refs[frame] = self._refs.get(frame, 0) + 1
        return edge

    def _remove(self, child: str) -> None:
        edge = self._edges.pop(child)
        for frame in (edge.parent, child):
            self._refs[frame] -= 1
            if self._refs[frame] == 0:
                del self._refs[frame]

    def _clear_dynamic(self) -> None:
        for child in [c for c, e in self._edges.items() if not e.static]:
            self._remove(child)

    def _up(self, frame: str) -> list[str]:
        """``[frame, parent, grandparent, ..., root]``."""
        chain = [frame]
        while frame in self._edges:
            frame = self._edges[frame].parent
            chain.append(frame)
        return chain

    def _chain(self, target_frame: str, source_frame: str) -> tuple[list[str], list[str]]:
        """The frames from target and from source up to (excluding) their common ancestor."""
        target, source = normalize_frame(target_frame), normalize_frame(source_frame)
        for frame in (target, source):
            if frame not in self._refs:
                raise TFLookupError(f'frame {frame!r} is unknown (no transform names it)')
        up_target, up_source = self._up(target), self._up(source)
        ancestors = set(up_source)
        for i, frame in enumerate(up_target):
            if frame in ancestors:
                return up_target[:i], up_source[: up_source.index(frame)]
        raise TFLookupError(
            f'frames {target!r} and {source!r} are not connected '
            f'(their roots are {up_target[-1]!r} and {up_source[-1]!r})'
        )

    def _latest(self, chains) -> int:
        newest = [
            self._edges[f].stamps[-1]
            for chain in chains
            for f in chain
            if not self._edges[f].static
        ]
        return min(newest) if newest else 0

    def _compose(self, chain: list[str], stamp_ns: int) -> np.ndarray:
        """``T_ancestor_frame`` of ``chain = [frame, ..., below the ancestor]`` at ``stamp_ns``."""
        T = np.eye(4)
        for child in chain:
            T = self._edge_matrix(child, stamp_ns) @ T
        return T

    def _edge_matrix(self, child: str, stamp_ns: int) -> np.ndarray:
        edge = self._edges[child]
        stamps = edge.stamps
        if edge.static:
            return edge.matrices[0]
        if stamp_ns <= stamps[0] or stamp_ns >= stamps[-1]:
            first = stamp_ns <= stamps[0]
            by_ns = (stamps[0] - stamp_ns) if first else (stamp_ns - stamps[-1])
            if by_ns > self._tolerance_ns:
                raise TFExtrapolationError(
                    f'lookup at {stamp_ns} ns is {by_ns / 1e9:.3f} s '
                    f'{"before the oldest" if first else "after the newest"} transform '
                    f'{edge.parent!r} -> {child!r} ({stamps[0 if first else -1]} ns; '
                    f'tolerance {self.config.extrapolation_tolerance_s:g} s)',
                    edge.parent,
                    child,
                    by_ns / 1e9,
                )
            return edge.matrices[0 if first else -1]
        i = bisect.bisect_left(stamps, stamp_ns)
        if stamps[i] == stamp_ns:
            return edge.matrices[i]
        s0, s1 = stamps[i - 1], stamps[i]
        alpha = (stamp_ns - s0) / (s1 - s0)
        (t0, q0), (t1, q1) = edge.values[i - 1], edge.values[i]
        return _matrix(t0 + alpha * (t1 - t0), slerp(q0, q1, alpha))


def _check_values(parent: str, child: str, translation, quaternion_xyzw):
    """``(t (3,), unit q (4,))`` float64, or TFInvalidError (bad_transform)."""
    where = f'transform {parent!r} -> {child!r}'
    try:
        t = np.array(translation, dtype=np.float64).reshape(-1)  # a copy: callers may reuse theirs
        q = np.array(quaternion_xyzw, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise TFInvalidError('bad_transform', f'{where}: values are not numbers') from None
    if t.shape != (3,) or q.shape != (4,):
        raise TFInvalidError(
            'bad_transform',
            f'{where}: need translation (3,), quaternion (4,), got {t.shape}, {q.shape}',
        )
    if not (np.isfinite(t).all() and np.isfinite(q).all()):
        raise TFInvalidError(
            'bad_transform', f'{where}: NaN or inf in {t.tolist()} / {q.tolist()}'
        )
    norm2 = float(q @ q)
    if abs(norm2 - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise TFInvalidError(
            'bad_transform',
            f'{where}: quaternion {q.tolist()} is not normalised (|q| = {math.sqrt(norm2):.6g})',
        )
    return t, q / math.sqrt(norm2)
