"""
Object ids that persist across completions.

Each completion numbers its objects afresh (``CompletedObject.id`` is an index), so a consumer
(a grasp or motion planner, the marker publisher) could not follow an object from one completion
to the next nor remove one that is gone. :class:`ObjectTracker` matches every completion's
objects to the objects it tracks and gives them persistent ids:

- matching is an optimal assignment (``scipy.optimize.linear_sum_assignment``) on a cost from the
  3D axis-aligned box IoU and the box centre distance; a pair can only match when its classes
  agree (unless ``match_across_classes``) and it passes a gate: IoU >= ``min_iou`` or centre
  distance <= ``max_centre_distance_m`` (the fallback for thin objects, whose boxes barely
  overlap after a small shift). Among the assignments the one with the most admissible matches
  wins, then the lowest total cost;
- a matched object keeps its track's id; an unmatched object gets a fresh id. Ids increase
  monotonically from 0 and are never reused within a tracker's life, not even after a removal or
  a :meth:`~ObjectTracker.reset`;
- a track that no object matched is *missing*; one missing from ``keep_missing`` consecutive
  completions is removed. A missing track still takes part in matching, so an object that
  reappears within that time gets its old id back.

What is current: :attr:`TrackUpdate.objects` holds this completion's objects only (matched + new,
with their persistent ids); :attr:`ObjectTracker.tracked` holds every alive track, the missing
ones included, each with its last known box and object, so a planner can keep what the last
completion did not see.

All boxes are in the world frame (REP 103, z up), metres, like ``CompletedObject``'s.

Persistence: :meth:`~ObjectTracker.state_dict` is small (boxes and counters, no occupancy grids:
``next_id`` plus ``(T,)`` / ``(T, 3)`` arrays); after :meth:`~ObjectTracker.load_state_dict` the
restored tracks have no object (``Track.object is None``) until a completion matches them; they
are matched on their stored boxes and keep counting misses from their stored count.

Threads: not thread-safe; call it from one thread (one completion at a time).
"""

from dataclasses import dataclass, replace
import math

import numpy as np
from scipy.optimize import linear_sum_assignment
import torch

from revealnet_core.classes import NUM_CLASSES
from revealnet_core.geometry.boxes import box_iou
from revealnet_core.objects import CompletedObject
from revealnet_core.settings import setting, validate

STATE_VERSION = 1
_TRACK_ARRAYS = ('ids', 'class_ids', 'box_min_m', 'box_max_m', 'misses', 'scores')


@dataclass(frozen=True)
class TrackerConfig:
    """How completions' objects are matched to the tracked ones."""

    keep_missing: int = setting(
        2,
        'A tracked object missing from this many consecutive completions is removed '
        '(1 = as soon as a completion misses it).',
        low=1,
        high=1000,
    )
    min_iou: float = setting(
        0.25,
        'An object matches a tracked one when their 3D boxes overlap by at least this IoU '
        '(or their centres are close, see max_centre_distance_m).',
        low=0.0,
        high=1.0,
    )
    max_centre_distance_m: float = setting(
        0.3,
        'An object also matches a tracked one when their box centres are at most this far '
        'apart (m), whatever their IoU (thin objects); 0 = match on IoU only.',
        low=0.0,
        high=10.0,
    )
    match_across_classes: bool = setting(
        False, 'Let an object match a tracked one of another class (it then takes the new class).'
    )

    def __post_init__(self):
        validate(self)


@dataclass(frozen=True)
class Track:
    """
    One tracked object, as of the last completion.

    ``box_min_m`` / ``box_max_m``: ``(3,)`` float64, world frame, metres (its last matched box).
    ``misses``: consecutive completions that did not match it (0 = the last one did).
    ``object``: its last matched object with ``id`` set to the track's; None for a track restored
    by :meth:`ObjectTracker.load_state_dict` that no completion has matched since.
    """

    id: int
    class_id: int
    box_min_m: np.ndarray
    box_max_m: np.ndarray
    score: float
    misses: int
    object: CompletedObject | None


@dataclass(frozen=True)
class TrackUpdate:
    """
    What one :meth:`ObjectTracker.update` did.

    ``objects``: this completion's objects in their input order, copies with persistent ids
    (matched + new; a missing object is not among them). ``added``, ``updated`` (matched),
    ``removed``: ids, ascending. ``missing``: the tracks no object matched but kept (their last
    known box and object), by ascending id.
    """

    objects: list[CompletedObject]
    added: list[int]
    updated: list[int]
    missing: list[Track]
    removed: list[int]

    @property
    def missing_ids(self) -> list[int]:
        return [t.id for t in self.missing]


def _boxes(box_min_m: np.ndarray, box_max_m: np.ndarray) -> np.ndarray:
    """``(N, 6)`` float64 ``(min, max)`` boxes from ``(N, 3)`` corners."""
    return np.concatenate([box_min_m, box_max_m], axis=1).reshape(-1, 6)


def match_cost(
    boxes_a: np.ndarray, boxes_b: np.ndarray, min_iou: float, max_centre_distance_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """
    Matching cost and gate between ``(N, 6)`` and ``(M, 6)`` boxes (metres, ``(min, max)``).

    ``cost = (1 - IoU) + d / s`` with ``d`` the centre distance and ``s`` the mean of the two
    boxes' diagonals (so the cost has no unit and does not depend on the objects' size).

    Returns:
        ``(cost, admissible)``: ``(N, M)`` float64 and ``(N, M)`` bool, admissible where
        ``IoU >= min_iou`` or (``max_centre_distance_m > 0`` and ``d <= max_centre_distance_m``).
    """
    iou = box_iou(torch.from_numpy(boxes_a), torch.from_numpy(boxes_b)).numpy()
    centre_a = 0.5 * (boxes_a[:, :3] + boxes_a[:, 3:])
    centre_b = 0.5 * (boxes_b[:, :3] + boxes_b[:, 3:])
    dist = np.linalg.norm(centre_a[:, None] - centre_b[None], axis=-1)
    diag_a = np.linalg.norm(boxes_a[:, 3:] - boxes_a[:, :3], axis=-1)
    diag_b = np.linalg.norm(boxes_b[:, 3:] - boxes_b[:, :3], axis=-1)
    scale = np.maximum(0.5 * (diag_a[:, None] + diag_b[None]), 1e-6)
    admissible = iou >= min_iou
    if max_centre_distance_m > 0:
        admissible |= dist <= max_centre_distance_m
    return (1.0 - iou) + dist / scale, admissible


class ObjectTracker:
    """Persistent ids for the objects of successive completions (see the module docstring)."""

    def __init__(self, config: TrackerConfig | None = None):
        self.config = TrackerConfig() if config is None else config
        self._tracks: dict[int, Track] = {}
        self._next_id = 0

    @property
    def next_id(self) -> int:
        """The id the next new object gets."""
        return self._next_id

    @property
    def tracked(self) -> list[Track]:
        """Every alive track (seen in the last completion or missing but kept), by id."""
        return [self._tracks[i] for i in sorted(self._tracks)]

    def __len__(self) -> int:
        return len(self._tracks)

    def update(
        self, objects: list[CompletedObject], unseen_ids: frozenset[int] = frozenset()
    ) -> TrackUpdate:
        """
        Match one completion's ``objects`` (their ``id`` is ignored) to the tracks.

        ``unseen_ids``: tracks this completion did not look at (a live completion that re-ran
        another part of the scene): when no object matches one, it stays missing without
        counting a miss. The input is not modified: the returned objects are
        ``dataclasses.replace`` copies.
        Raises ValueError (tracker unchanged) when an object's box is not finite or inverted.
        """
        cfg = self.config
        tracks = self.tracked
        new_min = np.array([np.asarray(o.box_min_m, np.float64) for o in objects]).reshape(-1, 3)
        new_max = np.array([np.asarray(o.box_max_m, np.float64) for o in objects]).reshape(-1, 3)
        bad = ~(np.isfinite(new_min).all(1) & np.isfinite(new_max).all(1))
        bad |= (new_min > new_max).any(1)
        if bad.any():
            raise ValueError(
                f'objects {np.flatnonzero(bad).tolist()} have non-finite or inverted boxes'
            )
        pairs: list[tuple[int, int]] = []  # (track index, object index)
        if tracks and objects:
            cost, admissible = match_cost(
                _boxes(
                    np.array([t.box_min_m for t in tracks]),
                    np.array([t.box_max_m for t in tracks]),
                ),
                _boxes(new_min, new_max),
                cfg.min_iou,
                cfg.max_centre_distance_m,
            )
            if not cfg.match_across_classes:
                track_cls = np.array([t.class_id for t in tracks])
                object_cls = np.array([int(o.class_id) for o in objects])
                admissible &= track_cls[:, None] == object_cls[None, :]
            # A pair failing a gate costs more than all admissible pairs together: the solver
            # first maximises the number of admissible matches, then minimises their cost.
            gated_cost = 1.0 + cost[admissible].sum()
            rows, cols = linear_sum_assignment(np.where(admissible, cost, gated_cost))
            pairs = [(r, c) for r, c in zip(rows, cols, strict=True) if admissible[r, c]]

        matched = {c: tracks[r].id for r, c in pairs}
        out, added, updated = [], [], []
        for k, obj in enumerate(objects):
            if k in matched:
                tid = matched[k]
                updated.append(tid)
            else:
                tid = self._next_id
                self._next_id += 1
                added.append(tid)
            obj = replace(obj, id=tid)
            out.append(obj)
            self._tracks[tid] = Track(
                tid,
                int(obj.class_id),
                new_min[k].copy(),
                new_max[k].copy(),
                float(obj.score),
                0,
                obj,
            )

        seen = set(matched.values())
        missing, removed = [], []
        for t in tracks:
            if t.id in seen:
                continue
            if t.id not in unseen_ids:
                t = replace(t, misses=t.misses + 1)
            if t.misses >= cfg.keep_missing:
                del self._tracks[t.id]
                removed.append(t.id)
            else:
                self._tracks[t.id] = t
                missing.append(t)
        return TrackUpdate(out, sorted(added), sorted(updated), missing, removed)

    def reset(self) -> list[int]:
        """Forget every track; returns their ids, ascending. Ids are still not reused after."""
        removed = sorted(self._tracks)
        self._tracks.clear()
        return removed

    def state_dict(self) -> dict:
        """
        The tracker's state: ``version``, ``next_id`` (ints) and, for T tracks by id, ``ids``,
        ``class_ids``, ``misses`` ``(T,)`` int64, ``box_min_m``, ``box_max_m`` ``(T, 3)`` float64
        (world frame, metres) and ``scores`` ``(T,)`` float64. No occupancy grids.
        """
        tracks = self.tracked
        return {
            'version': STATE_VERSION,
            'next_id': self._next_id,
            'ids': np.array([t.id for t in tracks], np.int64),
            'class_ids': np.array([t.class_id for t in tracks], np.int64),
            'box_min_m': np.array([t.box_min_m for t in tracks], np.float64).reshape(-1, 3),
            'box_max_m': np.array([t.box_max_m for t in tracks], np.float64).reshape(-1, 3),
            'misses': np.array([t.misses for t in tracks], np.int64),
            'scores': np.array([t.score for t in tracks], np.float64),
        }

    def load_state_dict(self, state: dict) -> None:
        """
        Replace the tracker's state with ``state`` (from :meth:`state_dict`; arrays may be lists
        and scalars 0-d arrays, e.g. after JSON or ``np.savez``). The restored tracks have no
        object. Raises ValueError naming what is wrong; the tracker is unchanged then.

        A stored miss count at or above this config's ``keep_missing`` (the setting changed) is
        kept: such a track is removed when the next completion misses it.
        """
        if not isinstance(state, dict):
            raise ValueError(f'tracker state must be a dict, got {type(state).__name__}')
        expected = {'version', 'next_id', *_TRACK_ARRAYS}
        missing = sorted(expected - set(state))
        unknown = sorted(set(state) - expected)
        if missing or unknown:
            raise ValueError(f'tracker state: missing keys {missing}, unknown keys {unknown}')
        version = _scalar_int(state['version'], 'version')
        if version != STATE_VERSION:
            raise ValueError(f'tracker state: version {version} is not {STATE_VERSION}')
        next_id = _scalar_int(state['next_id'], 'next_id')
        if next_id < 0:
            raise ValueError(f'tracker state: next_id must be >= 0, got {next_id}')

        ids = _int_array(state['ids'], 'ids')
        T = ids.shape[0]
        class_ids = _int_array(state['class_ids'], 'class_ids', T)
        misses = _int_array(state['misses'], 'misses', T)
        scores = _float_array(state['scores'], 'scores', (T,))
        box_min = _float_array(state['box_min_m'], 'box_min_m', (T, 3))
        box_max = _float_array(state['box_max_m'], 'box_max_m', (T, 3))
        if len(set(ids.tolist())) != T:
            raise ValueError(f'tracker state: ids are not unique: {ids.tolist()}')
        if T and (ids.min() < 0 or ids.max() >= next_id):
            raise ValueError(f'tracker state: ids must be in [0, next_id={next_id}), got {ids}')
        if T and (class_ids.min() < 0 or class_ids.max() >= NUM_CLASSES):
            raise ValueError(
                f'tracker state: class_ids must be in [0, {NUM_CLASSES}), got {class_ids}'
            )
        if T and misses.min() < 0:
            raise ValueError(f'tracker state: misses must be >= 0, got {misses}')
        if np.any(box_min > box_max):
            raise ValueError('tracker state: box_min_m must be <= box_max_m')

        self._tracks = {
            int(ids[i]): Track(
                int(ids[i]),
                int(class_ids[i]),
                box_min[i].copy(),
                box_max[i].copy(),
                float(scores[i]),
                int(misses[i]),
                None,
            )
            for i in range(T)
        }
        self._next_id = next_id


def _scalar_int(value, name: str) -> int:
    a = np.asarray(value)
    if a.ndim != 0 or a.dtype.kind not in 'iu' or isinstance(value, bool):
        raise ValueError(f'tracker state: {name} must be an integer, got {value!r}')
    return int(a)


def _int_array(value, name: str, length: int | None = None) -> np.ndarray:
    a = np.asarray(value)
    if a.size == 0:
        a = a.astype(np.int64).reshape(0)
    if a.ndim != 1 or a.dtype.kind not in 'iu' or (length is not None and a.shape[0] != length):
        shape = '(T,)' if length is None else f'({length},)'
        raise ValueError(
            f'tracker state: {name} must be {shape} integers, got {a.dtype} {a.shape}'
        )
    return a.astype(np.int64)


def _float_array(value, name: str, shape: tuple) -> np.ndarray:
    a = np.asarray(value)
    if a.size == 0 and math.prod(shape) == 0:
        a = a.astype(np.float64).reshape(shape)
    if a.shape != shape or a.dtype.kind not in 'iuf':
        raise ValueError(f'tracker state: {name} must be {shape} numbers, got {a.dtype} {a.shape}')
    a = a.astype(np.float64)
    if not np.isfinite(a).all():
        raise ValueError(f'tracker state: {name} must be finite')
    return a
