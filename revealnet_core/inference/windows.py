"""
Large scenes in overlapping windows: a bounded network peak, objects neither cut nor doubled.

The network's peak memory grows with the voxels of its input (:func:`estimated_pass_mb`). When a
scene's estimate exceeds the budget, the predictor runs on windows of the floor plan (x, y; z is
never split) that fit it, overlapping by at least the largest object extent
(``InferenceConfig.window_overlap_m``), and merges their objects (:func:`merge_windows`). Each
window has a *core*: the window cut at the middle of its overlaps with its neighbours, so the
cores tile the scene. An object whose extent is at most the overlap and whose centre is in a
window's core lies whole in that window; the part of a cut object that a window sees has its
centre outside the core. So a window's object is kept when

- its box centre lies in the window's core grown by ``core_tolerance_vox`` (the centres that two
  windows estimate for one object differ a little), and
- its box keeps ``cut_margin_vox`` from every window face inside the scene (a *seam*);

and of objects of the same class from different windows whose boxes overlap by at least
``merge_iou``, only the one farthest from its window's seams (the most context) is kept.

Windows are in scene voxels ``[lo, hi)`` per axis.
"""

from dataclasses import dataclass, replace
import math

import numpy as np
import torch

from revealnet_core.geometry.boxes import box_iou
from revealnet_core.objects import CompletedObject

# Peak bytes per input voxel of a completion, per full-resolution feature channel (colour volume
# and F5 stage), and a fixed part. Fitted to bench/rooms.py (lite: 16 colour + 16 F5 channels,
# 8 passes, 20 keyframes, fp32): the process's peak RSS grew by 389, 1137 and 2333 MB above the
# loaded model on rooms of 0.55, 2.18 and 4.92 M voxels, i.e. about 470 bytes per voxel.
_BYTES_PER_VOXEL_CHANNEL = 15.0
_FIXED_MB = 150.0


def _bytes_per_voxel(color_channels: int, f5_channels: int, kept_f5: int = 0) -> float:
    # kept_f5: the F5 maps (fp32) kept for the completion after the passes are fused
    return _BYTES_PER_VOXEL_CHANNEL * (color_channels + f5_channels) + 4.0 * f5_channels * kept_f5


def estimated_pass_mb(dims, color_channels: int, f5_channels: int, kept_f5: int = 0) -> float:
    """
    Estimated peak MiB of the network on a scene of ``dims`` ``(X, Y, Z)`` voxels: one pass,
    plus ``kept_f5`` F5 maps kept for the completion of the fused objects.
    """
    voxels = float(np.prod([int(d) for d in dims]))
    return _FIXED_MB + voxels * _bytes_per_voxel(color_channels, f5_channels, kept_f5) / 2**20


def max_pass_voxels(
    budget_mb: float, color_channels: int, f5_channels: int, kept_f5: int = 0
) -> int:
    """The most input voxels whose :func:`estimated_pass_mb` stays within ``budget_mb`` (>= 1)."""
    per_voxel = _bytes_per_voxel(color_channels, f5_channels, kept_f5)
    return max(1, int((budget_mb - _FIXED_MB) * 2**20 / per_voxel))


@dataclass(frozen=True)
class Window:
    """A window ``[lo, hi)`` of the scene and its core ``[core_lo, core_hi)`` (scene voxels)."""

    lo: np.ndarray  # (3,) int64
    hi: np.ndarray  # (3,) int64
    core_lo: np.ndarray  # (3,) float64
    core_hi: np.ndarray  # (3,) float64


def plan_windows(dims, max_voxels: int, overlap_vox: int) -> list[Window]:
    """
    Windows covering a scene of ``dims``, each at most ``max_voxels`` voxels, neighbours
    overlapping by at least ``overlap_vox`` in x and y (each window has the full z).

    Of the grids of ``nx x ny`` equal windows that fit the budget, the one with the fewest
    windows (then the fewest voxels in all); one window when the scene fits. ValueError when
    only windows at most twice as wide as the overlap would fit (mostly overlap).
    """
    X, Y, Z = (int(d) for d in dims)
    if X * Y * Z <= max_voxels:
        return [_window([(0, X)], [(0, Y)], Z, 0, 0)]
    best = None
    for nx in range(1, max(1, X // max(overlap_vox, 1)) + 2):
        wx = _side(X, nx, overlap_vox)
        if nx > 1 and wx <= 2 * overlap_vox:
            break
        for ny in range(1, max(1, Y // max(overlap_vox, 1)) + 2):
            wy = _side(Y, ny, overlap_vox)
            if ny > 1 and wy <= 2 * overlap_vox:
                break
            if wx * wy * Z <= max_voxels:
                key = (nx * ny, nx * ny * wx * wy)
                if best is None or key < best[0]:
                    best = (key, nx, ny, wx, wy)
                break  # more windows along y only cost more
    if best is None:
        raise ValueError(
            f'no windows of at most {max_voxels} voxels wider than twice the {overlap_vox}-voxel '
            f'overlap tile a scene of {X} x {Y} x {Z} voxels: raise inference.max_network_mb '
            'or lower inference.window_overlap_m'
        )
    _, nx, ny, wx, wy = best
    spans = [_spans(X, nx, wx), _spans(Y, ny, wy)]
    return [_window(spans[0], spans[1], Z, i, j) for i in range(nx) for j in range(ny)]


def _side(length: int, n: int, overlap: int) -> int:
    """The width of ``n`` equal windows over ``length`` voxels overlapping by ``overlap``."""
    return length if n == 1 else math.ceil((length + (n - 1) * overlap) / n)


def _spans(length: int, n: int, side: int) -> list[tuple[int, int]]:
    """``n`` spans ``[start, start + side)`` spread evenly over ``[0, length)``."""
    if n == 1:
        return [(0, length)]
    return [(s, s + side) for s in (round(i * (length - side) / (n - 1)) for i in range(n))]


def _window(x_spans, y_spans, Z: int, i: int, j: int) -> Window:
    """Window ``(i, j)`` of the span grid, its core cut at the middle of each overlap."""
    lo, hi, core_lo, core_hi = [], [], [], []
    for spans, k in ((x_spans, i), (y_spans, j)):
        start, end = spans[k]
        lo.append(start)
        hi.append(end)
        core_lo.append(0.5 * (start + spans[k - 1][1]) if k > 0 else float(start))
        core_hi.append(0.5 * (spans[k + 1][0] + end) if k + 1 < len(spans) else float(end))
    return Window(
        np.array([*lo, 0], np.int64),
        np.array([*hi, Z], np.int64),
        np.array([*core_lo, 0.0]),
        np.array([*core_hi, float(Z)]),
    )


@dataclass(frozen=True)
class WindowObjects:
    """The objects one window found (world frame)."""

    window: Window
    objects: list[CompletedObject]


def seam_clearance_vox(
    box_min_vox: np.ndarray, box_max_vox: np.ndarray, lo, hi, scene_dims
) -> float:
    """Voxels from a box to the nearest face of window ``[lo, hi)`` inside the scene (or inf)."""
    clearance = math.inf
    for axis in range(3):
        if lo[axis] > 0:
            clearance = min(clearance, float(box_min_vox[axis] - lo[axis]))
        if hi[axis] < scene_dims[axis]:
            clearance = min(clearance, float(hi[axis] - box_max_vox[axis]))
    return clearance


def merge_windows(
    windows: list[WindowObjects],
    scene_origin_m,
    voxel_size_m: float,
    scene_dims,
    merge_iou: float = 0.25,
    cut_margin_vox: float = 1.0,
    core_tolerance_vox: float = 5.0,
) -> list[CompletedObject]:
    """
    The objects of all windows as one scene's (see the module docstring), by decreasing score,
    ids 0..K-1, ``extra['offset_vox']`` in scene voxels, ``extra['window']`` the window index.
    """
    origin = np.asarray(scene_origin_m, np.float64)
    candidates = []  # (clearance, score, window index, object)
    for w, found in enumerate(windows):
        win = found.window
        for obj in found.objects:
            lo_vox = (np.asarray(obj.box_min_m) - origin) / voxel_size_m
            hi_vox = (np.asarray(obj.box_max_m) - origin) / voxel_size_m
            centre = 0.5 * (lo_vox + hi_vox)
            in_core = np.all(centre >= win.core_lo - core_tolerance_vox) and np.all(
                centre < win.core_hi + core_tolerance_vox
            )
            clearance = seam_clearance_vox(lo_vox, hi_vox, win.lo, win.hi, scene_dims)
            if in_core and clearance >= cut_margin_vox:
                candidates.append((clearance, obj.score, w, obj))
    candidates.sort(key=lambda c: (-c[0], -c[1]))
    kept: list[tuple[int, CompletedObject]] = []
    for _, _, w, obj in candidates:
        box = _box(obj)
        duplicate = any(
            kw != w
            and other.class_id == obj.class_id
            and float(box_iou(box, _box(other))[0, 0]) >= merge_iou
            for kw, other in kept
        )
        if not duplicate:
            kept.append((w, obj))
    kept.sort(key=lambda k: -k[1].score)
    merged = []
    for w, obj in kept:
        offset = np.rint((np.asarray(obj.origin_m) - origin) / voxel_size_m).astype(np.int64)
        extra = {**obj.extra, 'offset_vox': offset.tolist(), 'window': w}
        merged.append(replace(obj, id=len(merged), extra=extra))
    return merged


def _box(obj: CompletedObject) -> torch.Tensor:
    return torch.from_numpy(np.concatenate([obj.box_min_m, obj.box_max_m])[None])


__all__ = [
    'Window',
    'WindowObjects',
    'estimated_pass_mb',
    'max_pass_voxels',
    'merge_windows',
    'plan_windows',
    'seam_clearance_vox',
]
