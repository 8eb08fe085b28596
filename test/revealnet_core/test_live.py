"""Live completion: only the tiles whose fused voxels changed are re-run, ids are kept."""

from dataclasses import replace

import numpy as np
import pytest

from revealnet_core.data.synthetic.trajectory import look_at
from revealnet_core.geometry.camera_model import CameraModel
from revealnet_core.geometry.grid import Grid
from revealnet_core.inference import InferenceConfig
from revealnet_core.objects import CompletedObject
from revealnet_core.pipeline import Frame, ScanSession, SessionConfig
from revealnet_core.pipeline.live import ChangeTracker, LiveConfig

H, W = 24, 32
K = np.array([[28.0, 0, 15.5], [0, 28.0, 11.5], [0, 0, 1.0]])
CAMERA = CameraModel(K, np.zeros(5), 'plumb_bob', W, H)
VOXEL = 0.05


def _frame(x_m: float, i: int = 0) -> Frame:
    """A frame at ``x_m`` looking along +y at a wall 1.5 m away (about 1.7 m of it wide)."""
    eye = np.array([x_m, 0.0, 1.2])
    return Frame(
        stamp_ns=1_000_000_000 + i,
        depth_m=np.full((H, W), 1.5, np.float32),
        T_world_cam=look_at(eye, eye + np.array([0.0, 1.0, 0.0])),
        camera=CAMERA,
        color_rgb=np.full((H, W, 3), (200, 40, 30), np.uint8),
    )


def _object(centre, class_id=1, score=0.9) -> CompletedObject:
    centre = np.asarray(centre, np.float64)
    occupancy = np.ones((4, 4, 4), bool)
    return CompletedObject(
        id=0,
        class_id=class_id,
        score=score,
        box_min_m=centre - 0.1,
        box_max_m=centre + 0.1,
        origin_m=centre - 0.1,
        voxel_size_m=VOXEL,
        occupancy=occupancy,
        observed=occupancy.copy(),
    )


class _WallPredictor:
    """Returns an object at each of ``centres`` whose (x, y) lies inside the grid it is given,
    and records the grids and pass counts it ran on."""

    def __init__(self, centres):
        self.centres = [np.asarray(c, np.float64) for c in centres]
        self.config = InferenceConfig()
        self.calls = []

    def predict(self, tsdf_vox, known, grid, keyframes, keep=None):
        assert tsdf_vox.shape == known.shape == tuple(grid.dims)
        self.calls.append((grid, self.config.augmentations, keep))
        lo, hi = np.asarray(grid.origin_m), grid.max_m
        return [
            _object(c)
            for c in self.centres
            if (c[:2] >= lo[:2]).all() and (c[:2] < hi[:2]).all() and known.any()
        ]


def _session(predictor, **live) -> ScanSession:
    config = SessionConfig()
    config = replace(
        config,
        tsdf=replace(config.tsdf, voxel_size_m=VOXEL),
        live=LiveConfig(**{'tile_m': 0.5, 'context_m': 0.5, **live}),
    )
    return ScanSession(config, predictor)


def test_change_tracker_finds_the_changed_tiles_only():
    grid = Grid((0.0, 0.0, 0.0), VOXEL, (40, 20, 10))
    tracker = ChangeTracker(LiveConfig(tile_m=0.5, min_changed_voxels=5), VOXEL)
    tsdf = np.full(grid.dims, 3.0, np.float32)
    known = np.zeros(grid.dims, bool)
    known[:, :, :2] = True  # a floor: every tile of the 4 x 2 floor plan is new
    tiles = tracker.changed_tiles(tsdf, known, grid)
    assert sorted(map(tuple, tiles)) == [(i, j) for i in range(4) for j in range(2)]
    tracker.mark_current(None, tsdf, known, grid)
    assert len(tracker.changed_tiles(tsdf, known, grid)) == 0
    tsdf2 = tsdf.copy()
    tsdf2[25:28, 12:15, 0] = 0.0  # 9 voxels moved by 3 in tile (2, 1)
    tsdf2[5, 5, 0] = 0.0  # a single voxel in tile (0, 0): below min_changed_voxels
    assert tracker.changed_tiles(tsdf2, known, grid).tolist() == [[2, 1]]
    region = tracker.region(np.array([[2, 1]]), grid)
    # tile (2, 1) is x 20..30, y 10..20 voxels, grown by 25 (context 1.25 m), clipped to grid
    assert region.grid.origin_m[:2] == pytest.approx((0.0, 0.0))
    assert region.grid.dims == (40, 20, 10)
    # marking that tile current leaves the single voxel of tile (0, 0) pending
    tracker.mark_current(np.array([[2, 1]]), tsdf2, known, grid)
    assert len(tracker.changed_tiles(tsdf2, known, grid)) == 0
    tsdf3 = tsdf2.copy()
    tsdf3[1:6, 1:6, 0] = 0.0
    assert tracker.changed_tiles(tsdf3, known, grid).tolist() == [[0, 0]]


def test_the_region_is_the_changed_tiles_grown_by_the_context_and_moves_with_the_lattice():
    tracker = ChangeTracker(LiveConfig(tile_m=0.5, context_m=0.25), VOXEL)
    grid = Grid((-1.0, 0.5, 0.0), VOXEL, (100, 60, 10))  # x -1..4 m, y 0.5..3.5 m
    region = tracker.region(np.array([[2, 3], [3, 3]]), grid)
    # tiles x 1.0..2.0 m, y 1.5..2.0 m, grown by 0.25 m
    assert region.grid.origin_m[0] == pytest.approx(0.75)
    assert region.grid.origin_m[1] == pytest.approx(1.25)
    assert region.grid.dims == (30, 20, 10)
    inside = region.contains([_object((1.2, 1.7, 0.5)), _object((2.2, 1.7, 0.5))])
    assert inside.tolist() == [True, False]
    assert tracker.region(np.zeros((0, 2)), grid).grid is None


def test_live_completion_reruns_only_where_the_scan_changed_and_keeps_ids():
    # objects on the wall (y 1.5 m) at x 0.2 m and 3.2 m: the first scan sees the first only
    predictor = _WallPredictor([(0.2, 1.45, 1.0), (3.2, 1.45, 1.0)])
    session = _session(predictor)
    for i in range(3):
        assert session.fuse(_frame(0.1 * i, i))
    first = session.complete_live()
    observed = session.volume.observed_grid()
    assert len(predictor.calls) == 1 and predictor.calls[0][1] == 1  # one pass by default
    assert predictor.calls[0][2].grid == predictor.calls[0][0]  # the changed tiles filter
    assert predictor.calls[0][0].dims[:2] == observed.dims[:2]  # everything was new
    assert [o.box_min_m[0] for o in first.objects] == [pytest.approx(0.1)]
    assert first.tracks.added == [first.objects[0].id]
    # nothing new fused: nothing re-run, the object and its id are kept, nothing to publish
    again = session.complete_live()
    assert len(predictor.calls) == 1 and len(again.region.tiles) == 0
    assert [o.id for o in again.objects] == [first.objects[0].id]
    assert again.tracks.added == again.tracks.updated == again.tracks.removed == []
    # the camera moves 3 m on: only the tiles it sees now are re-run
    for i in range(3, 6):
        assert session.fuse(_frame(3.0 + 0.1 * i, i))
    moved = session.complete_live()
    grid = predictor.calls[-1][0]
    assert len(predictor.calls) == 2
    assert grid.origin_m[0] > 1.0  # the first wall section (x < 1 m) is not in it
    ids = {round(float(o.box_min_m[0]), 1): o.id for o in moved.objects}
    assert ids[0.1] == first.objects[0].id  # kept, same id ...
    assert ids[0.1] not in moved.tracks.updated  # ... and not re-published
    assert moved.tracks.added == [ids[3.1]]
    # a full completion afterwards looks at everything and keeps both ids
    full = session.complete()
    assert predictor.calls[-1][2] is None  # no filter: every object
    assert predictor.calls[-1][1] == InferenceConfig().augmentations
    assert sorted(o.id for o in full.objects) == sorted(ids.values())


def test_an_object_gone_from_a_rerun_tile_is_removed_one_elsewhere_is_not_counted_missing():
    predictor = _WallPredictor([(0.2, 1.45, 1.0), (3.2, 1.45, 1.0)])
    session = _session(predictor)
    for i, x in enumerate((0.0, 0.1, 3.0, 3.1)):
        assert session.fuse(_frame(x, i))
    both = session.complete_live()
    assert len(both.objects) == 2
    near = next(o.id for o in both.objects if o.box_min_m[0] < 1)
    far = next(o.id for o in both.objects if o.box_min_m[0] > 1)
    predictor.centres = predictor.centres[1:]  # the object at x 0.2 m is gone ...
    session.fuse(_frame(0.05, 10))  # ... and its part of the wall is scanned again
    session.changes.reset()  # every tile changed: the near tile is re-run
    first_miss = session.complete_live()
    assert [o.id for o in first_miss.objects] == [far]
    assert first_miss.tracks.missing_ids == [near]
    # re-runs elsewhere do not count a miss for the near object
    for k in range(3):
        session.fuse(_frame(3.05 + 0.01 * k, 20 + k))
        predictor.centres = [(3.2 + 0.01 * k, 1.45, 1.0)]
        update = session.complete_live()
        if len(update.region.tiles):
            assert near in update.tracks.missing_ids and near not in update.tracks.removed
    session.changes.reset()
    gone = session.complete_live()
    assert gone.tracks.removed == [near]


def test_live_completion_without_a_model_or_data_is_refused():
    from revealnet_core.pipeline import CompletionError

    with pytest.raises(CompletionError, match='model unavailable'):
        _session(None).complete_live()
    with pytest.raises(CompletionError, match='empty'):
        _session(_WallPredictor([])).complete_live()
