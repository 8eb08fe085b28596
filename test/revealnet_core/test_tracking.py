"""Persistent object ids across completions (revealnet_core.tracking)."""

import json

import numpy as np
import pytest

from revealnet_core.objects import CompletedObject
from revealnet_core.tracking import ObjectTracker, TrackerConfig


def _obj(centre, size=0.4, class_id=1, score=0.9, index=0) -> CompletedObject:
    """A cube of edge ``size`` (m) at ``centre`` (world, m) with a small occupancy grid."""
    centre = np.asarray(centre, np.float64)
    half = np.full(3, size / 2)
    occupancy = np.zeros((4, 4, 4), bool)
    occupancy[1:3, 1:3, 1:3] = True
    return CompletedObject(
        id=index,
        class_id=class_id,
        score=score,
        box_min_m=centre - half,
        box_max_m=centre + half,
        origin_m=centre - half,
        voxel_size_m=size / 4,
        occupancy=occupancy,
        observed=occupancy & (np.arange(4)[:, None, None] < 2),
    )


def _scene():
    return [
        _obj([0.0, 0.0, 0.5], index=0),
        _obj([2.0, 0.0, 0.5], class_id=5, index=1),
        _obj([0.0, 2.0, 0.3], size=0.6, class_id=6, index=2),
    ]


def _ids(update):
    return [o.id for o in update.objects]


def test_same_scene_twice_keeps_ids():
    tracker = ObjectTracker()
    first = tracker.update(_scene())
    assert _ids(first) == [0, 1, 2]
    assert first.added == [0, 1, 2] and first.updated == [] and first.removed == []
    # The next completion lists the objects in another order with other indices.
    scene = _scene()[::-1]
    for k, o in enumerate(scene):
        o.id = k
    second = tracker.update(scene)
    assert _ids(second) == [2, 1, 0]
    assert second.added == [] and second.updated == [0, 1, 2]
    assert second.missing == [] and second.removed == []
    assert [t.id for t in tracker.tracked] == [0, 1, 2]
    assert all(t.misses == 0 and t.object is not None for t in tracker.tracked)


def test_input_objects_are_not_mutated():
    tracker = ObjectTracker()
    tracker.update(_scene())
    scene = [_obj([2.0, 0.0, 0.5], class_id=5, index=0)]
    update = tracker.update(scene)
    assert update.objects[0].id == 1 and scene[0].id == 0
    assert update.objects[0] is not scene[0]
    assert update.objects[0].occupancy is scene[0].occupancy  # a shallow copy


def test_small_jitter_keeps_ids():
    tracker = ObjectTracker()
    tracker.update(_scene())
    rng = np.random.default_rng(0)
    for _ in range(5):
        jittered = [
            _obj(
                np.asarray(c) + rng.uniform(-0.05, 0.05, 3),
                size=s + rng.uniform(-0.03, 0.03),
                class_id=k,
            )
            for c, s, k in (([0, 0, 0.5], 0.4, 1), ([2, 0, 0.5], 0.4, 5), ([0, 2, 0.3], 0.6, 6))
        ]
        update = tracker.update(jittered)
        assert _ids(update) == [0, 1, 2]
        assert update.added == []


def test_thin_object_matches_on_centre_distance():
    # A 2 cm thick board shifted by 3 cm: no box overlap, but the centres are close.
    board = _obj([0.0, 0.0, 0.5], class_id=0)
    board.box_min_m[0], board.box_max_m[0] = -0.01, 0.01
    shifted = _obj([0.0, 0.0, 0.5], class_id=0)
    shifted.box_min_m[0], shifted.box_max_m[0] = 0.02, 0.04
    tracker = ObjectTracker()
    tracker.update([board])
    assert _ids(tracker.update([shifted])) == [0]
    iou_only = ObjectTracker(TrackerConfig(max_centre_distance_m=0.0))
    iou_only.update([board])
    assert _ids(iou_only.update([shifted])) == [1]


def test_new_object_gets_a_never_used_id():
    tracker = ObjectTracker()
    tracker.update(_scene())
    update = tracker.update(_scene() + [_obj([5.0, 5.0, 0.5], class_id=3)])
    assert _ids(update) == [0, 1, 2, 3]
    assert update.added == [3] and update.updated == [0, 1, 2]
    assert tracker.next_id == 4


def test_missing_once_is_kept_and_reappearing_keeps_its_id():
    tracker = ObjectTracker(TrackerConfig(keep_missing=2))
    tracker.update(_scene())
    scene = _scene()
    update = tracker.update([scene[0], scene[2]])
    assert _ids(update) == [0, 2]
    assert update.missing_ids == [1] and update.removed == []
    assert update.missing[0].object.id == 1 and update.missing[0].misses == 1
    assert [t.id for t in tracker.tracked] == [0, 1, 2]  # the missing one is still tracked
    again = tracker.update(_scene())
    assert _ids(again) == [0, 1, 2] and again.added == []
    assert all(t.misses == 0 for t in tracker.tracked)


def test_missing_twice_is_removed_and_a_similar_object_gets_a_new_id():
    tracker = ObjectTracker(TrackerConfig(keep_missing=2))
    tracker.update(_scene())
    scene = _scene()
    tracker.update([scene[0], scene[2]])
    update = tracker.update([scene[0], scene[2]])
    assert update.removed == [1] and update.missing == []
    assert [t.id for t in tracker.tracked] == [0, 2]
    back = tracker.update(_scene())
    assert _ids(back) == [0, 3, 2] and back.added == [3]


def test_keep_missing_one_removes_at_once():
    tracker = ObjectTracker(TrackerConfig(keep_missing=1))
    tracker.update(_scene())
    update = tracker.update(_scene()[:1])
    assert update.removed == [1, 2] and update.missing == []


def test_class_mismatch_does_not_match():
    tracker = ObjectTracker()
    tracker.update([_obj([0, 0, 0.5], class_id=1)])
    update = tracker.update([_obj([0, 0, 0.5], class_id=5)])
    assert _ids(update) == [1] and update.missing_ids == [0]
    across = ObjectTracker(TrackerConfig(match_across_classes=True))
    across.update([_obj([0, 0, 0.5], class_id=1)])
    update = across.update([_obj([0, 0, 0.5], class_id=5)])
    assert _ids(update) == [0] and across.tracked[0].class_id == 5


def test_optimal_assignment_beats_greedy():
    # Small cubes along x; tracks A at 0 and B at 0.35, detections at 0.1 and -0.25. Greedy
    # takes the cheapest pair (A, 0.1) first and leaves B with -0.25, 0.6 m away (gated): one
    # match and a new id. The optimal assignment matches both: A -> -0.25, B -> 0.1.
    config = TrackerConfig(min_iou=0.25, max_centre_distance_m=0.3)
    tracker = ObjectTracker(config)
    tracker.update([_obj([0.0, 0, 0.5], size=0.2), _obj([0.35, 0, 0.5], size=0.2)])
    update = tracker.update([_obj([0.1, 0, 0.5], size=0.2), _obj([-0.25, 0, 0.5], size=0.2)])
    assert _ids(update) == [1, 0]
    assert update.added == [] and update.updated == [0, 1]


def test_state_dict_round_trip_through_json():
    tracker = ObjectTracker()
    tracker.update(_scene())
    scene = _scene()
    tracker.update([scene[0], scene[2]])  # id 1 missing once
    state = tracker.state_dict()
    assert set(state) == {
        'version',
        'next_id',
        'ids',
        'class_ids',
        'box_min_m',
        'box_max_m',
        'misses',
        'scores',
    }
    assert state['box_min_m'].shape == (3, 3) and state['misses'].tolist() == [0, 1, 0]
    text = json.dumps(
        {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in state.items()}
    )

    restored = ObjectTracker()
    restored.load_state_dict(json.loads(text))
    assert restored.next_id == 3
    assert [(t.id, t.class_id, t.misses) for t in restored.tracked] == [
        (0, 1, 0),
        (1, 5, 1),
        (2, 6, 0),
    ]
    assert all(t.object is None for t in restored.tracked)
    np.testing.assert_allclose(restored.tracked[1].box_max_m, scene[1].box_max_m)

    # Matching after the restart uses the stored boxes and misses.
    update = restored.update([scene[0], _obj([9, 9, 0.5], class_id=2)])
    assert _ids(update) == [0, 3]
    assert update.removed == [1] and update.missing_ids == [2]
    assert restored.tracked[0].object is not None and restored.tracked[0].object.id == 0
    assert restored.tracked[1].object is None  # id 2: not matched since the restart


def test_state_dict_round_trip_through_npz(tmp_path):
    tracker = ObjectTracker()
    tracker.update(_scene())
    np.savez(tmp_path / 'tracks.npz', **tracker.state_dict())
    with np.load(tmp_path / 'tracks.npz') as data:
        restored = ObjectTracker()
        restored.load_state_dict(dict(data))
    assert restored.next_id == 3 and [t.id for t in restored.tracked] == [0, 1, 2]
    assert _ids(restored.update(_scene())) == [0, 1, 2]


def test_empty_state_round_trip():
    tracker = ObjectTracker()
    tracker.update(_scene())
    tracker.reset()
    state = json.loads(
        json.dumps(
            {
                k: v.tolist() if isinstance(v, np.ndarray) else v
                for k, v in tracker.state_dict().items()
            }
        )
    )
    restored = ObjectTracker()
    restored.load_state_dict(state)
    assert restored.next_id == 3 and restored.tracked == []
    assert _ids(restored.update(_scene()[:1])) == [3]


def _valid_state():
    tracker = ObjectTracker()
    tracker.update(_scene())
    return tracker.state_dict()


@pytest.mark.parametrize(
    'change, message',
    [
        (lambda s: s.pop('ids'), 'missing keys'),
        (lambda s: s.update(extra=1), 'unknown keys'),
        (lambda s: s.update(version=99), 'version'),
        (lambda s: s.update(next_id='3'), 'next_id'),
        (lambda s: s.update(next_id=2), 'ids must be in'),
        (lambda s: s.update(ids=np.array([0, 0, 1])), 'not unique'),
        (lambda s: s.update(class_ids=np.array([1, 5])), 'class_ids'),
        (lambda s: s.update(class_ids=np.array([1, 5, 99])), 'class_ids'),
        (lambda s: s.update(misses=np.array([0, -1, 0])), 'misses'),
        (lambda s: s.update(scores=np.array([0.9, np.nan, 0.9])), 'scores'),
        (lambda s: s.update(box_min_m=np.zeros((3, 2))), 'box_min_m'),
        (lambda s: s.update(box_max_m=s['box_min_m'] - 1), 'box_min_m must be <='),
    ],
)
def test_malformed_state_raises(change, message):
    state = _valid_state()
    change(state)
    tracker = ObjectTracker()
    tracker.update([_obj([7, 7, 0.5])])
    with pytest.raises(ValueError, match=message):
        tracker.load_state_dict(state)
    assert [t.id for t in tracker.tracked] == [0] and tracker.next_id == 1  # unchanged


def test_reset_lists_all_ids_and_never_reuses_them():
    tracker = ObjectTracker()
    tracker.update(_scene())
    scene = _scene()
    tracker.update([scene[0], scene[1]])  # id 2 missing but kept
    assert tracker.reset() == [0, 1, 2]
    assert tracker.tracked == [] and tracker.reset() == []
    assert _ids(tracker.update(_scene())) == [3, 4, 5]


def test_empty_completions():
    tracker = ObjectTracker()
    update = tracker.update([])
    assert update.objects == [] and update.added == [] and tracker.next_id == 0
    tracker.update(_scene())
    update = tracker.update([])
    assert update.missing_ids == [0, 1, 2]


def test_bad_box_raises_and_leaves_the_tracker_unchanged():
    tracker = ObjectTracker()
    tracker.update(_scene())
    bad = _obj([0, 0, 0.5])
    bad.box_max_m[2] = np.nan
    with pytest.raises(ValueError, match=r'objects \[1\]'):
        tracker.update([_scene()[0], bad])
    assert tracker.next_id == 3 and all(t.misses == 0 for t in tracker.tracked)


def test_config_ranges():
    with pytest.raises(ValueError, match='keep_missing'):
        TrackerConfig(keep_missing=0)
    with pytest.raises(ValueError, match='min_iou'):
        TrackerConfig(min_iou=1.5)
