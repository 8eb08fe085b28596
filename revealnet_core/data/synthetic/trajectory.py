"""
Scanning trajectories: a person or robot walking a short smooth path and looking at things.

The camera walks through 3-6 waypoints in free floor space (kept ``clearance_m`` away from walls
and object footprints) at a height of 1.0-1.7 m that drifts slowly, while looking at targets on
objects near the path (or at the room), so it covers only part of the room and most objects are
seen from one or a few sides. Positions and targets are resampled by arc length and smoothed.
Poses are camera-to-world in the optical frame (x right, y down, z forward), with a small roll.
"""

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from revealnet_core.data.synthetic.rooms import Room


@dataclass(frozen=True)
class TrajectoryConfig:
    min_height_m: float = 1.0
    max_height_m: float = 1.7
    min_waypoints: int = 3
    max_waypoints: int = 6
    min_step_m: float = 1.0  # distance between waypoints
    max_step_m: float = 2.5
    clearance_m: float = 0.25  # from walls and object footprints
    max_roll_deg: float = 3.0
    min_target_distance_m: float = 1.2
    max_pitch_down_deg: float = 35.0  # people scanning a room rarely look down more steeply


def look_at(position_m: np.ndarray, target_m: np.ndarray, roll_rad: float = 0.0) -> np.ndarray:
    """
    Camera-to-world pose ``(4, 4)`` of an optical-frame camera at ``position_m`` looking at
    ``target_m`` with world z up (image y down), rolled by ``roll_rad`` about the optical axis.
    """
    z = np.asarray(target_m, np.float64) - np.asarray(position_m, np.float64)
    norm = np.linalg.norm(z)
    if norm < 1e-9:
        raise ValueError(f'target {target_m} coincides with position {position_m}')
    z /= norm
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-6:  # looking straight up or down
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = np.cos(roll_rad), np.sin(roll_rad)
    x, y = c * x + s * y, -s * x + c * y
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, position_m
    return T


def free_mask(room: Room, points_xy: np.ndarray, clearance_m: float) -> np.ndarray:
    """``(N,)`` bool: floor points ``(N, 2)`` at least ``clearance_m`` from walls and objects."""
    p = np.asarray(points_xy, np.float64).reshape(-1, 2)
    W, D = room.size_m
    ok = (
        (p[:, 0] >= clearance_m)
        & (p[:, 0] <= W - clearance_m)
        & (p[:, 1] >= clearance_m)
        & (p[:, 1] <= D - clearance_m)
    )
    for o in room.objects:
        if o.supported_by < 0:
            ok &= ~o.footprint.contains(p, clearance_m)
    return ok


def _random_free_point(rng, room: Room, clearance: float, tries: int = 200):
    W, D = room.size_m
    pts = np.stack([rng.uniform(0, W, tries), rng.uniform(0, D, tries)], axis=1)
    ok = np.flatnonzero(free_mask(room, pts, clearance))
    return pts[ok[0]] if len(ok) else None


def _segment_free(room: Room, a, b, clearance: float) -> bool:
    n = max(2, int(np.linalg.norm(b - a) / 0.05))
    t = np.linspace(0, 1, n)[:, None]
    return bool(free_mask(room, a + t * (b - a), clearance).all())


def make_trajectory(
    rng: np.random.Generator,
    room: Room,
    num_frames: int,
    config: TrajectoryConfig = TrajectoryConfig(),
) -> np.ndarray:
    """
    Camera poses ``(num_frames, 4, 4)`` float64 for scanning ``room``.

    If the room is too crowded to walk, the camera stands where it can (or in the room centre)
    and turns between targets.
    """
    if num_frames < 1:
        raise ValueError(f'num_frames must be >= 1, got {num_frames}')
    clearance = config.clearance_m
    W, D = room.size_m
    start = _random_free_point(rng, room, clearance)
    if start is None:
        start = _random_free_point(rng, room, 0.05)
    if start is None:
        start = np.array([W / 2, D / 2])
    waypoints = [start]
    n_way = int(rng.integers(config.min_waypoints, config.max_waypoints + 1))
    for _ in range(n_way - 1):
        for attempt in range(40):
            c = clearance if attempt < 25 else 0.5 * clearance  # crowded rooms: squeeze
            a = rng.uniform(0, 2 * np.pi)
            step = rng.uniform(config.min_step_m, config.max_step_m) * (1 - attempt / 50)
            cand = waypoints[-1] + step * np.array([np.cos(a), np.sin(a)])
            if free_mask(room, cand[None], c)[0] and _segment_free(room, waypoints[-1], cand, c):
                waypoints.append(cand)
                break
    waypoints = np.asarray(waypoints)
    # Targets: objects near the path (centre at mid height), otherwise a point in the room.
    centres = np.array(
        [(o.model.bounds_m[0] + o.model.bounds_m[1]) / 2 for o in room.objects]
    ).reshape(-1, 3)
    n_targets = max(len(waypoints), int(rng.integers(3, 6)))
    targets = []
    unseen = np.ones(len(centres), bool)
    for i in range(n_targets):
        anchor = waypoints[int(round(i * (len(waypoints) - 1) / max(n_targets - 1, 1)))]
        if len(centres) and rng.random() < 0.85:
            # Prefer objects near the path that no earlier target looked at.
            d = np.linalg.norm(centres[:, :2] - anchor, axis=1)
            w = np.exp(-d / 2.0) * np.where(unseen, 1.0, 0.15)
            j = int(rng.choice(len(centres), p=w / w.sum()))
            unseen[j] = False
            c = centres[j].copy()
            c[2] = min(c[2], 1.0)
            targets.append(c + rng.normal(0.0, 0.15, 3))
        else:
            targets.append(np.array([rng.uniform(0, W), rng.uniform(0, D), rng.uniform(0.3, 1.0)]))
    targets = np.asarray(targets)
    # Arc-length resampling of the path; targets follow the same parameter.
    seg = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    u = np.linspace(0.0, 1.0, num_frames)
    if s[-1] > 1e-6:
        xy = np.stack([np.interp(u * s[-1], s, waypoints[:, k]) for k in range(2)], axis=1)
    else:
        xy = np.repeat(waypoints[:1], num_frames, axis=0)
    tu = np.linspace(0.0, 1.0, len(targets))
    tgt = np.stack([np.interp(u, tu, targets[:, k]) for k in range(3)], axis=1)
    sigma = max(1.0, num_frames / 12)
    if num_frames > 3:
        xy = ndimage.gaussian_filter1d(xy, sigma, axis=0, mode='nearest')
        tgt = ndimage.gaussian_filter1d(tgt, 1.5 * sigma, axis=0, mode='nearest')
    h0 = rng.uniform(config.min_height_m + 0.1, config.max_height_m - 0.1)
    amp = rng.uniform(0.0, 0.1)
    phase = rng.uniform(0, 2 * np.pi)
    height = np.clip(
        h0 + amp * np.sin(2 * np.pi * rng.uniform(0.5, 1.5) * u + phase),
        config.min_height_m,
        config.max_height_m,
    )
    roll = np.radians(config.max_roll_deg) * np.sin(
        2 * np.pi * rng.uniform(0.3, 1.0) * u + rng.uniform(0, 2 * np.pi)
    )
    poses = np.zeros((num_frames, 4, 4))
    for i in range(num_frames):
        p = np.array([xy[i, 0], xy[i, 1], height[i]])
        t = tgt[i]
        d = t - p
        if np.linalg.norm(d[:2]) < config.min_target_distance_m:  # too close: look past it
            dxy = d[:2] if np.linalg.norm(d[:2]) > 1e-3 else np.array([1.0, 0.0])
            t = np.array(
                [*(p[:2] + dxy / np.linalg.norm(dxy) * config.min_target_distance_m), t[2]]
            )
        horizontal = np.linalg.norm(t[:2] - p[:2])
        t = t.copy()
        t[2] = max(t[2], p[2] - horizontal * np.tan(np.radians(config.max_pitch_down_deg)))
        poses[i] = look_at(p, t, roll[i])
    return poses
