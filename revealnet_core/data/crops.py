"""
Training crops of scene samples (the paper's training setup) with consistent augmentation.

A crop is a lattice-aligned ``size_vox`` block of a scene (padded as unobserved where it leaves
the scene), placed around a random object with probability ``object_bias`` and anywhere
otherwise. It keeps the objects with at least ``min_inside_fraction`` of their complete voxels
inside (masks cut to the crop, boxes clipped to it) and up to ``max_views`` keyframes chosen
greedily (``fusion.select_keyframes``) to see the most complete-object voxels of the crop.

Augmentation: a flip of x (with probability 1/2) followed by ``k`` rotations of +90 degrees about
z, applied to the voxel arrays, masks and boxes, and to the world and its keyframes
(:mod:`revealnet_core.geometry.augmentation`).
"""

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from revealnet_core.data.sample import load_sample, SceneSample
from revealnet_core.geometry.augmentation import (
    augment_array,
    augment_boxes,
    augment_keyframes,
    augmentation_matrix_vox,
    world_matrix,
)
from revealnet_core.geometry.grid import Grid
from revealnet_core.objects import Keyframes


@dataclass(frozen=True)
class CropConfig:
    size_vox: tuple[int, int, int] = (96, 96, 48)
    min_inside_fraction: float = 0.5
    max_views: int = 5
    augment: bool = True
    object_bias: float = 0.9  # probability of centring the crop on an object
    depth_tolerance_vox: float = 1.0  # view selection: depth match within this many voxels
    max_view_points: int = 4000  # points used for view selection (subsampled)
    cache_scenes: int = 8  # loaded scenes kept in memory

    def __post_init__(self):
        if len(self.size_vox) != 3 or min(self.size_vox) < 1:
            raise ValueError(f'size_vox must be three positive ints, got {self.size_vox}')
        if not 0.0 < self.min_inside_fraction <= 1.0:
            raise ValueError(
                f'min_inside_fraction must be in (0, 1], got {self.min_inside_fraction}'
            )
        if self.max_views < 0:
            raise ValueError(f'max_views must be >= 0, got {self.max_views}')


@dataclass
class TrainingCrop:
    input: np.ndarray  # (2, X, Y, Z) float32 network input
    grid: Grid  # world grid of the crop (after augmentation: an augmented world)
    keyframes: Keyframes  # <= max_views, poses consistent with the augmented crop
    boxes_vox: np.ndarray  # (N, 6) float32 in crop voxel coordinates
    classes: np.ndarray  # (N,) int64
    complete: np.ndarray  # (N, X, Y, Z) bool
    observed: np.ndarray  # (N, X, Y, Z) bool
    scene_name: str = ''
    augmentation: tuple[bool, int] = (False, 0)  # (flip_x, quarter turns)
    A_aug_world: np.ndarray | None = None  # (4, 4) world -> augmented world


def _slice_padded(array: np.ndarray, start, size, fill) -> np.ndarray:
    """``array[start:start+size]`` over the last three axes, padding outside with ``fill``."""
    lead = array.shape[:-3]
    out = np.full(lead + tuple(size), fill, dtype=array.dtype)
    dims = np.asarray(array.shape[-3:])
    start = np.asarray(start, np.int64)
    lo = np.maximum(start, 0)
    hi = np.minimum(start + np.asarray(size), dims)
    if np.all(hi > lo):
        src = tuple(slice(int(a), int(b)) for a, b in zip(lo, hi))
        dst = tuple(slice(int(a - s), int(b - s)) for a, b, s in zip(lo, hi, start))
        out[(Ellipsis,) + dst] = array[(Ellipsis,) + src]
    return out


def make_crop(
    sample: SceneSample,
    start_vox,
    config: CropConfig = CropConfig(),
    flip_x: bool = False,
    quarter_turns: int = 0,
) -> TrainingCrop:
    """
    The crop of ``sample`` whose voxel (0, 0, 0) is scene voxel ``start_vox`` (may lie outside
    the scene), with the given augmentation (see the module docstring).
    """
    from revealnet_core.fusion import select_keyframes

    start = np.asarray(start_vox, np.int64).reshape(-1)
    if start.shape != (3,):
        raise ValueError(f'start_vox must have 3 entries, got {start_vox}')
    size = tuple(int(s) for s in config.size_vox)
    g = sample.grid
    v = g.voxel_size_m
    origin = tuple(float(o + s * v) for o, s in zip(g.origin_m, start))
    grid = Grid(origin, v, size)
    inp = _slice_padded(sample.network_input(), start, size, 0.0)
    inp[0][inp[1] == 0] = -3.0
    classes, boxes, complete, observed = [], [], [], []
    for o in sample.objects:
        total = int(o.complete.sum())
        if total == 0:
            continue
        local = o.offset_vox - start
        c = _slice_padded(o.complete, -local, size, False)
        if c.sum() < config.min_inside_fraction * total:
            continue
        classes.append(o.class_id)
        box = (np.asarray(o.box_m, np.float64) - np.tile(origin, 2)) / v
        boxes.append(np.clip(box, 0.0, np.tile(size, 2)))
        complete.append(c)
        observed.append(_slice_padded(o.observed, -local, size, False))
    n = len(classes)
    complete_a = np.stack(complete) if n else np.zeros((0,) + size, bool)
    observed_a = np.stack(observed) if n else np.zeros((0,) + size, bool)
    boxes_a = np.asarray(boxes, np.float64).reshape(-1, 6)
    # Views: greedy coverage of the complete object voxels (or the surface if no object).
    kf = sample.keyframes
    if config.max_views > 0 and len(kf):
        mask = complete_a.any(axis=0) if n else (inp[1] > 0) & (np.abs(inp[0]) < 1.0)
        pts = np.asarray(origin) + (np.argwhere(mask) + 0.5) * v
        if len(pts) > config.max_view_points:
            step = int(np.ceil(len(pts) / config.max_view_points))
            pts = pts[::step]
        chosen = (
            select_keyframes(kf, pts, config.max_views, config.depth_tolerance_vox * v)
            if len(pts)
            else np.zeros(0, np.int64)
        )
    else:
        chosen = np.zeros(0, np.int64)
    views = Keyframes(kf.images[chosen], kf.depths_m[chosen], kf.K[chosen], kf.T_world_cam[chosen])
    M, dims_aug = augmentation_matrix_vox(size, flip_x, quarter_turns)
    A = world_matrix(M, grid)
    if flip_x or quarter_turns % 4:
        inp = augment_array(inp, flip_x, quarter_turns)
        complete_a = augment_array(complete_a, flip_x, quarter_turns)
        observed_a = augment_array(observed_a, flip_x, quarter_turns)
        boxes_a = augment_boxes(boxes_a, M)
        views = augment_keyframes(views, A)
    return TrainingCrop(
        input=inp.astype(np.float32),
        grid=Grid(origin, v, tuple(dims_aug)),
        keyframes=views,
        boxes_vox=boxes_a.astype(np.float32),
        classes=np.asarray(classes, np.int64),
        complete=complete_a,
        observed=observed_a,
        scene_name=sample.name,
        augmentation=(bool(flip_x), int(quarter_turns) % 4),
        A_aug_world=A,
    )


class CropSampler:
    """Random training crops from a list of scene files (see the module docstring)."""

    def __init__(self, sample_paths: list[str], config: CropConfig = CropConfig(), seed: int = 0):
        if not sample_paths:
            raise ValueError('sample_paths is empty')
        self.sample_paths = [str(p) for p in sample_paths]
        self.config = config
        self.seed = seed
        self._cache: OrderedDict[str, SceneSample] = OrderedDict()

    def load(self, index: int) -> SceneSample:
        path = self.sample_paths[index]
        if path in self._cache:
            self._cache.move_to_end(path)
            return self._cache[path]
        sample = load_sample(path)
        self._cache[path] = sample
        while len(self._cache) > max(1, self.config.cache_scenes):
            self._cache.popitem(last=False)
        return sample

    def crop_start(self, sample: SceneSample, rng: np.random.Generator) -> np.ndarray:
        """
        A random crop start (scene voxel index): around a random object with probability
        ``object_bias``, kept inside the scene along axes where it fits (so a crop as tall as
        the scene keeps the floor at its bottom).
        """
        size = np.asarray(self.config.size_vox, np.int64)
        dims = np.asarray(sample.grid.dims, np.int64)
        lo, hi = np.minimum(0, dims - size), np.maximum(0, dims - size)
        if sample.objects and rng.random() < self.config.object_bias:
            o = sample.objects[int(rng.integers(len(sample.objects)))]
            a = o.offset_vox
            b = o.offset_vox + np.asarray(o.complete.shape)
            olo, ohi = np.minimum(b - size, a), np.maximum(b - size, a)
            # Intersect with the in-scene range where the two overlap.
            ilo, ihi = np.maximum(lo, olo), np.minimum(hi, ohi)
            ok = ilo <= ihi
            lo, hi = np.where(ok, ilo, olo), np.where(ok, ihi, ohi)
        return np.array([rng.integers(int(x), int(y) + 1) for x, y in zip(lo, hi)], np.int64)

    def sample(self, rng: np.random.Generator) -> TrainingCrop:
        sample = self.load(int(rng.integers(len(self.sample_paths))))
        start = self.crop_start(sample, rng)
        flip, turns = False, 0
        if self.config.augment:
            flip, turns = bool(rng.random() < 0.5), int(rng.integers(4))
        return make_crop(sample, start, self.config, flip, turns)


class CropDataset:
    """
    A map-style dataset (usable with ``torch.utils.data.DataLoader``) of ``length`` crops; item
    ``i`` of epoch ``epoch`` is drawn with ``np.random.default_rng([seed, epoch, i])``.
    """

    def __init__(
        self,
        sample_paths: list[str],
        length: int,
        config: CropConfig = CropConfig(),
        seed: int = 0,
    ):
        if length < 1:
            raise ValueError(f'length must be >= 1, got {length}')
        self.sampler = CropSampler(sample_paths, config, seed)
        self.length = int(length)
        self.seed = int(seed)
        self.epoch = 0

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> TrainingCrop:
        if not 0 <= index < self.length:
            raise IndexError(index)
        return self.sampler.sample(np.random.default_rng([self.seed, self.epoch, int(index)]))


def collate_crops(crops: list[TrainingCrop]) -> dict:
    """
    Batch crops: ``input`` ``(B, 2, X, Y, Z)`` float32 tensor; per-crop lists of tensors for
    ``boxes_vox`` ``(N, 6)``, ``classes`` ``(N,)``, ``complete`` and ``observed`` ``(N, X, Y, Z)``;
    lists of ``keyframes`` (``Keyframes``) and ``grid``.
    """
    import torch

    if not crops:
        raise ValueError('cannot collate an empty batch')
    shapes = {c.input.shape for c in crops}
    if len(shapes) != 1:
        raise ValueError(f'crops have different input shapes: {sorted(shapes)}')
    return {
        'input': torch.from_numpy(np.stack([c.input for c in crops])),
        'boxes_vox': [torch.from_numpy(c.boxes_vox) for c in crops],
        'classes': [torch.from_numpy(c.classes) for c in crops],
        'complete': [torch.from_numpy(c.complete) for c in crops],
        'observed': [torch.from_numpy(c.observed) for c in crops],
        'keyframes': [c.keyframes for c in crops],
        'grid': [c.grid for c in crops],
    }
