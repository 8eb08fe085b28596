"""
A bounded store of colour keyframes chosen for coverage, and view selection for a point set.

Keyframes are kept at a fixed low resolution (``KeyframeConfig.image_width`` x ``image_height``)
with the intrinsics scaled to it: pixel centres map as ``u' = (u + 0.5) * s - 0.5``, so
``fx' = fx * s`` and ``cx' = (cx + 0.5) * s - 0.5``.
"""

from dataclasses import dataclass

import numpy as np
import torch

from revealnet_core.geometry import check_intrinsics, check_rigid
from revealnet_core.objects import Keyframes
from revealnet_core.settings import setting, validate


@dataclass(frozen=True)
class KeyframeConfig:
    """Keyframe store parameters."""

    max_keyframes: int = setting(
        60, 'Colour keyframes kept for the network colour stream.', low=1, high=10000
    )
    image_width: int = setting(
        160, 'Keyframes are stored resized to this width (pixels; K is scaled).', low=8, high=8192
    )
    image_height: int = setting(
        120, 'Keyframes are stored resized to this height (pixels).', low=8, high=8192
    )
    min_translation_m: float = setting(
        0.25,
        'A frame becomes a keyframe when the camera moved at least this far (metres) ...',
        low=0.0,
        high=100.0,
    )
    min_rotation_deg: float = setting(
        15.0,
        '... or turned at least this much (degrees) from every kept keyframe.',
        low=0.0,
        high=180.0,
    )

    def __post_init__(self):
        validate(self)


def _to_numpy(x, name: str) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    if isinstance(x, np.ndarray):
        return x
    raise ValueError(f'{name} must be a numpy array or torch tensor, got {type(x).__name__}')


def pose_distances(T_a: np.ndarray, T_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Translation (m) and rotation angle (deg) between poses ``(A, 4, 4)`` and ``(B, 4, 4)``.

    Returns:
        two ``(A, B)`` arrays.
    """
    dt = np.linalg.norm(T_a[:, None, :3, 3] - T_b[None, :, :3, 3], axis=-1)
    # trace(R_a^T R_b) = sum of elementwise products.
    tr = np.einsum('aij,bij->ab', T_a[:, :3, :3], T_b[:, :3, :3])
    angle = np.degrees(np.arccos(np.clip((tr - 1) / 2, -1.0, 1.0)))
    return dt, angle


class KeyframeStore:
    """Keeps at most ``max_keyframes`` resized RGB-D frames that are far apart in pose."""

    def __init__(self, config: KeyframeConfig = KeyframeConfig()):
        if not isinstance(config, KeyframeConfig):
            raise ValueError(f'config must be a KeyframeConfig, got {type(config).__name__}')
        self.config = config
        self.reset()

    def reset(self) -> None:
        self._images: list[np.ndarray] = []
        self._depths: list[np.ndarray] = []
        self._K: list[np.ndarray] = []
        self._T: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self._T)

    def _separation(self, dt: np.ndarray, angle: np.ndarray) -> np.ndarray:
        """Pose separation in units of the thresholds (>= 1 means far enough)."""
        cfg = self.config
        st = dt / cfg.min_translation_m if cfg.min_translation_m > 0 else np.full_like(dt, np.inf)
        sr = (
            angle / cfg.min_rotation_deg
            if cfg.min_rotation_deg > 0
            else np.full_like(angle, np.inf)
        )
        return np.maximum(st, sr)

    def add(self, color_rgb, depth_m, K, T_world_cam) -> bool:
        """
        Offer a full-resolution frame; returns whether it was kept.

        Args:
            color_rgb: (H, W, 3) uint8. depth_m: (H, W) float metres (0 = invalid).
            K: (3, 3) intrinsics at (H, W). T_world_cam: (4, 4) rigid pose.

        A frame is kept when it is at least ``min_translation_m`` away or ``min_rotation_deg``
        rotated from every kept frame. When the store is full, the most redundant frame is dropped
        (possibly the new one): of the closest pair, the one whose second-nearest frame is closer
        (pose separation in units of the thresholds).
        """
        import cv2

        color = _to_numpy(color_rgb, 'color_rgb')
        depth = _to_numpy(depth_m, 'depth_m')
        if color.ndim != 3 or color.shape[2] != 3 or color.dtype != np.uint8:
            raise ValueError(f'color_rgb must be (H, W, 3) uint8, got {color.shape} {color.dtype}')
        if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
            raise ValueError(
                f'depth_m must be (H, W) float metres, got {depth.shape} {depth.dtype}'
            )
        if depth.shape != color.shape[:2]:
            raise ValueError(
                f'depth_m size {depth.shape} differs from color_rgb size {color.shape[:2]}'
            )
        K = np.asarray(_to_numpy(K, 'K') if not isinstance(K, (list, tuple)) else K, np.float64)
        if K.shape != (3, 3):
            raise ValueError(f'K must have shape (3, 3), got {K.shape}')
        check_intrinsics(torch.from_numpy(K))
        T = np.asarray(
            _to_numpy(T_world_cam, 'T_world_cam')
            if not isinstance(T_world_cam, (list, tuple))
            else T_world_cam,
            np.float64,
        )
        if T.shape != (4, 4):
            raise ValueError(f'T_world_cam must have shape (4, 4), got {T.shape}')
        check_rigid(T)

        if self._T:
            dt, angle = pose_distances(T[None], np.stack(self._T))
            if (self._separation(dt, angle) < 1).any():
                return False
        cfg = self.config
        H, W = depth.shape
        sx, sy = cfg.image_width / W, cfg.image_height / H
        size = (cfg.image_width, cfg.image_height)
        img = cv2.resize(color, size, interpolation=cv2.INTER_AREA)
        d = np.where(np.isfinite(depth), depth, 0).astype(np.float32)
        d = cv2.resize(d, size, interpolation=cv2.INTER_NEAREST)
        K_small = np.array(
            [
                [K[0, 0] * sx, 0, (K[0, 2] + 0.5) * sx - 0.5],
                [0, K[1, 1] * sy, (K[1, 2] + 0.5) * sy - 0.5],
                [0, 0, 1],
            ],
            dtype=np.float32,
        )
        self._images.append(img)
        self._depths.append(d)
        self._K.append(K_small)
        self._T.append(T.copy())
        if len(self._T) > cfg.max_keyframes:
            poses = np.stack(self._T)
            dt, angle = pose_distances(poses, poses)
            sep = self._separation(dt, angle)
            np.fill_diagonal(sep, np.inf)
            near = np.sort(sep, axis=1)
            second = near[:, 1] if near.shape[1] > 2 else np.zeros(len(near))
            # Most redundant: closest nearest neighbour, then closest second neighbour, newest.
            drop = int(np.lexsort((-np.arange(len(near)), second, near[:, 0]))[0])
            for lst in (self._images, self._depths, self._K, self._T):
                del lst[drop]
            return drop != len(self._T)
        return True

    def keyframes(self) -> Keyframes:
        """The kept frames, oldest first."""
        cfg = self.config
        if not self._T:
            return Keyframes.empty(cfg.image_height, cfg.image_width)
        return Keyframes(
            np.stack(self._images), np.stack(self._depths), np.stack(self._K), np.stack(self._T)
        )


def visibility(keyframes: Keyframes, points_m: np.ndarray, depth_tolerance_m: float) -> np.ndarray:
    """
    Which points each keyframe sees: ``(V, N)`` bool.

    A point is seen when it projects (nearest pixel) inside the image in front of the camera and
    the keyframe's valid depth there is within ``depth_tolerance_m`` of the point's depth.
    """
    points_m = np.asarray(points_m, dtype=np.float64)
    if points_m.ndim != 2 or points_m.shape[1] != 3:
        raise ValueError(f'points_m must have shape (N, 3), got {points_m.shape}')
    V, H, W = keyframes.depths_m.shape
    out = np.zeros((V, len(points_m)), dtype=bool)
    for i in range(V):
        T = keyframes.T_world_cam[i]
        p = (points_m - T[:3, 3]) @ T[:3, :3]  # world -> camera: R^T (p - t)
        K = keyframes.K[i].astype(np.float64)
        z = p[:, 2]
        with np.errstate(divide='ignore', invalid='ignore'):
            u = np.rint(K[0, 0] * p[:, 0] / z + K[0, 2])
            v = np.rint(K[1, 1] * p[:, 1] / z + K[1, 2])
        inside = (z > 0) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
        ui = np.where(inside, u, 0).astype(np.int64)
        vi = np.where(inside, v, 0).astype(np.int64)
        d = keyframes.depths_m[i][vi, ui]
        out[i] = inside & (d > 0) & (np.abs(d - z) <= depth_tolerance_m)
    return out


def select_keyframes(
    keyframes: Keyframes, points_m: np.ndarray, max_views: int, depth_tolerance_m: float
) -> np.ndarray:
    """
    Greedy maximum coverage: indices of at most ``max_views`` keyframes that see the points.

    Each step takes the keyframe that sees the most points not yet seen by the chosen ones (ties:
    the lower index); it stops when no keyframe adds a point.

    Returns:
        ``(M,)`` int64 keyframe indices in the order chosen.
    """
    if max_views < 0:
        raise ValueError(f'max_views must be >= 0, got {max_views}')
    if not depth_tolerance_m >= 0:
        raise ValueError(f'depth_tolerance_m must be >= 0, got {depth_tolerance_m}')
    vis = visibility(keyframes, points_m, depth_tolerance_m)
    covered = np.zeros(vis.shape[1], dtype=bool)
    chosen: list[int] = []
    while len(chosen) < max_views:
        gain = (vis & ~covered).sum(axis=1)
        if chosen:
            gain[chosen] = -1
        best = int(np.argmax(gain)) if len(gain) else -1
        if best < 0 or gain[best] <= 0:
            break
        chosen.append(best)
        covered |= vis[best]
    return np.asarray(chosen, dtype=np.int64)
