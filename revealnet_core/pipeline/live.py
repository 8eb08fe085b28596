"""
Live completion: the network re-run only where the fused volume changed.

While a robot scans, the periodic completion should follow the region being scanned without
paying for the whole room each time. The floor plan is cut into square *tiles* of
``LiveConfig.tile_m`` on the voxel lattice (anchored at the world origin, so a tile stays the
same tile while the volume grows). :class:`ChangeTracker` keeps, per voxel, the TSDF and known
flag each tile had when its objects were last computed; a tile is *changed* once at least
``min_changed_voxels`` of its voxels were newly observed or moved by more than
``change_tsdf_vox`` since then. A live completion (:meth:`ScanSession.complete_live`):

1. finds the changed tiles (:meth:`ChangeTracker.changed_tiles`);
2. runs the predictor once on the bounding region of the changed tiles grown by
   ``context_m`` on every side (so an object whose centre lies in a changed tile, up to twice
   that in extent, is whole in it), clipped to the observed grid, with
   ``LiveConfig.augmentations`` passes;
3. replaces the objects whose box centre lies in a changed tile by the new objects whose centre
   lies in one, keeps every other object as it was, and marks the changed tiles current
   (:meth:`ChangeTracker.mark_current`).

The tracker then gives the merged objects their persistent ids; only the re-computed objects
count as updated. Frames never wait: the volume is copied under the session lock as for a full
completion. All regions are in lattice voxels (index ``i`` = world ``i * voxel_size_m``), floor
plan ``(x, y)``, z never split.
"""

from dataclasses import dataclass

import numpy as np

from revealnet_core.geometry.augmentation import AUGMENTATION_COUNTS
from revealnet_core.geometry.grid import Grid
from revealnet_core.objects import CompletedObject
from revealnet_core.settings import setting, validate


@dataclass(frozen=True)
class LiveConfig:
    """How the periodic (live) completion finds and re-runs what changed."""

    tile_m: float = setting(
        1.0,
        'Side of the floor-plan tiles whose change is tracked (m): a live completion re-runs the '
        'network on the changed tiles only (plus context_m around them).',
        low=0.1,
        high=100.0,
    )
    context_m: float = setting(
        1.25,
        'The network sees the changed tiles grown by this on every side (m): objects whose '
        'centre is in a changed tile and up to twice this in extent are seen whole.',
        low=0.0,
        high=100.0,
    )
    min_changed_voxels: int = setting(
        50,
        'A tile is re-run once at least this many of its voxels were newly observed or their '
        'TSDF moved by more than change_tsdf_vox since its last run.',
        low=1,
        high=10**9,
    )
    change_tsdf_vox: float = setting(
        0.5,
        'A known voxel whose TSDF moved by more than this (voxels) since its tile last ran '
        'counts as changed.',
        low=0.0,
        high=10.0,
    )
    augmentations: int = setting(
        1,
        'Network passes of a live completion (the ~/complete service uses '
        'inference.augmentations).',
        choices=AUGMENTATION_COUNTS,
    )

    def __post_init__(self):
        validate(self)


@dataclass(frozen=True)
class LiveRegion:
    """
    What one live completion re-runs: the changed tiles ``(T, 2)`` (tile indices ``(i, j)``:
    lattice voxels ``[i * tile_vox, (i + 1) * tile_vox)`` in x, the same in y), the grid the
    network runs on (None when nothing changed) and the lattice's voxel size.
    """

    tiles: np.ndarray
    tile_vox: int
    grid: Grid | None
    voxel_size_m: float

    def contains(self, objects: list[CompletedObject]) -> np.ndarray:
        """``(N,)`` bool: the object's box centre (x, y) lies in one of the changed tiles."""
        return self.contains_boxes(
            np.array([o.box_min_m for o in objects]).reshape(-1, 3),
            np.array([o.box_max_m for o in objects]).reshape(-1, 3),
        )

    def contains_boxes(self, box_min_m: np.ndarray, box_max_m: np.ndarray) -> np.ndarray:
        """``(N,)`` bool for world boxes ``(N, 3)`` corners: centre (x, y) in a changed tile."""
        n = len(box_min_m)
        if n == 0 or len(self.tiles) == 0:
            return np.zeros(n, bool)
        centres = (np.asarray(box_min_m)[:, :2] + np.asarray(box_max_m)[:, :2]) / 2
        tile = np.floor(centres / (self.voxel_size_m * self.tile_vox)).astype(np.int64)
        changed = {(int(i), int(j)) for i, j in self.tiles}
        return np.array([(int(i), int(j)) in changed for i, j in tile], bool)


class ChangeTracker:
    """The fused voxels as each tile's last completion saw them (see the module docstring)."""

    def __init__(self, config: LiveConfig, voxel_size_m: float):
        self.config = config
        self.voxel_size_m = float(voxel_size_m)
        self.tile_vox = max(1, int(round(config.tile_m / voxel_size_m)))
        self.reset()

    def reset(self) -> None:
        """Forget every tile's reference: the next completion sees every tile as changed."""
        self._lo: np.ndarray | None = None  # (3,) lattice index of the reference's voxel 0
        self._tsdf: np.ndarray | None = None  # (X, Y, Z) float32, voxel units
        self._known: np.ndarray | None = None  # (X, Y, Z) bool

    def _lattice_lo(self, grid: Grid) -> np.ndarray:
        return np.rint(np.asarray(grid.origin_m) / self.voxel_size_m).astype(np.int64)

    def _reference_on(self, grid: Grid) -> tuple[np.ndarray, np.ndarray]:
        """The reference arrays placed on ``grid`` (unobserved where it had nothing)."""
        dims = tuple(int(n) for n in grid.dims)
        tsdf = np.zeros(dims, np.float32)
        known = np.zeros(dims, bool)
        if self._lo is not None:
            lo = self._lattice_lo(grid)
            a = np.maximum(lo, self._lo)
            b = np.minimum(lo + np.asarray(dims), self._lo + np.asarray(self._known.shape))
            if (b > a).all():
                dst = tuple(slice(int(x - o), int(y - o)) for x, y, o in zip(a, b, lo))
                src = tuple(slice(int(x - o), int(y - o)) for x, y, o in zip(a, b, self._lo))
                tsdf[dst] = self._tsdf[src]
                known[dst] = self._known[src]
        return tsdf, known

    def _tile_index(self, grid: Grid) -> tuple[np.ndarray, np.ndarray]:
        """Tile index of every x and every y column of ``grid``."""
        lo = self._lattice_lo(grid)
        tx = np.floor_divide(lo[0] + np.arange(grid.dims[0]), self.tile_vox)
        ty = np.floor_divide(lo[1] + np.arange(grid.dims[1]), self.tile_vox)
        return tx, ty

    def changed_tiles(self, tsdf_vox: np.ndarray, known: np.ndarray, grid: Grid) -> np.ndarray:
        """
        ``(T, 2)`` int64 tile indices (sorted) with at least ``min_changed_voxels`` voxels
        changed since their last run, for the fused volume ``tsdf_vox`` / ``known`` on ``grid``.
        """
        ref_tsdf, ref_known = self._reference_on(grid)
        moved = np.abs(tsdf_vox - ref_tsdf) > self.config.change_tsdf_vox
        changed = known & (~ref_known | moved)
        per_column = changed.sum(axis=2)  # (X, Y)
        tx, ty = self._tile_index(grid)
        ux, ix = np.unique(tx, return_inverse=True)
        uy, iy = np.unique(ty, return_inverse=True)
        counts = np.zeros((len(ux), len(uy)), np.int64)
        np.add.at(counts, (ix[:, None], iy[None, :]), per_column)
        i, j = np.nonzero(counts >= self.config.min_changed_voxels)
        return np.stack([ux[i], uy[j]], axis=1).astype(np.int64).reshape(-1, 2)

    def region(self, tiles: np.ndarray, grid: Grid) -> LiveRegion:
        """The grid a live completion of ``tiles`` runs on: their bounding box grown by
        ``context_m``, clipped to ``grid`` (the observed one), full height."""
        tiles = np.asarray(tiles, np.int64).reshape(-1, 2)
        if len(tiles) == 0:
            return LiveRegion(tiles, self.tile_vox, None, self.voxel_size_m)
        context = int(np.ceil(self.config.context_m / self.voxel_size_m))
        lo = self._lattice_lo(grid)
        hi = lo + np.asarray(grid.dims)
        r_lo = tiles.min(axis=0) * self.tile_vox - context
        r_hi = (tiles.max(axis=0) + 1) * self.tile_vox + context
        r_lo = np.maximum(r_lo, lo[:2])
        r_hi = np.minimum(r_hi, hi[:2])
        origin = (r_lo[0] * self.voxel_size_m, r_lo[1] * self.voxel_size_m, grid.origin_m[2])
        dims = (int(r_hi[0] - r_lo[0]), int(r_hi[1] - r_lo[1]), int(grid.dims[2]))
        return LiveRegion(
            tiles, self.tile_vox, Grid(origin, grid.voxel_size_m, dims), self.voxel_size_m
        )

    def mark_current(
        self, tiles: np.ndarray, tsdf_vox: np.ndarray, known: np.ndarray, grid: Grid
    ) -> None:
        """The voxels of ``tiles`` as in ``tsdf_vox`` / ``known`` on ``grid`` become their
        reference (all of ``grid`` with ``tiles`` None); other tiles keep theirs."""
        if tiles is None:
            ref_tsdf, ref_known = tsdf_vox.copy(), known.copy()
        else:
            ref_tsdf, ref_known = self._reference_on(grid)
            tx, ty = self._tile_index(grid)
            for i, j in np.asarray(tiles, np.int64).reshape(-1, 2):
                xs, ys = np.nonzero(tx == i)[0], np.nonzero(ty == j)[0]
                if len(xs) == 0 or len(ys) == 0:
                    continue
                sl = (slice(xs[0], xs[-1] + 1), slice(ys[0], ys[-1] + 1))
                ref_tsdf[sl] = tsdf_vox[sl]
                ref_known[sl] = known[sl]
        self._lo, self._tsdf, self._known = self._lattice_lo(grid), ref_tsdf, ref_known


def crop_to(tsdf_vox: np.ndarray, known: np.ndarray, grid: Grid, sub: Grid):
    """The arrays of ``sub`` (inside ``grid``, same lattice) cut from those of ``grid``."""
    lo = np.rint((np.asarray(sub.origin_m) - np.asarray(grid.origin_m)) / grid.voxel_size_m)
    lo = lo.astype(np.int64)
    sl = tuple(slice(int(a), int(a + n)) for a, n in zip(lo, sub.dims))
    return tsdf_vox[sl], known[sl]
