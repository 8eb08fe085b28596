"""
Types shared by the data, the network's inference API, the exporters and the ROS adapters.

All metric quantities are in the world frame (REP 103, z up), metres. An object's occupancy is
a dense boolean grid local to the object: voxel ``(i, j, k)`` has its centre at
``origin_m + (ijk + 0.5) * voxel_size_m``.
"""

from dataclasses import dataclass, field

import numpy as np

from revealnet_core.classes import CLASS_NAMES


@dataclass
class Keyframes:
    """
    Colour keyframes used by the network's colour stream.

    images: (V, H, W, 3) uint8 RGB; depths_m: (V, H, W) float32 metres, 0 = invalid;
    K: (V, 3, 3) float32 intrinsics at the (H, W) resolution; T_world_cam: (V, 4, 4) float64.
    """

    images: np.ndarray
    depths_m: np.ndarray
    K: np.ndarray
    T_world_cam: np.ndarray

    def __post_init__(self):
        V = self.images.shape[0]
        if self.images.ndim != 4 or self.images.shape[-1] != 3 or self.images.dtype != np.uint8:
            raise ValueError(
                f'images must be (V, H, W, 3) uint8, got {self.images.shape} {self.images.dtype}'
            )
        if self.depths_m.shape != self.images.shape[:3]:
            raise ValueError(
                f'depths_m must be {self.images.shape[:3]}, got {self.depths_m.shape}'
            )
        if self.K.shape != (V, 3, 3) or self.T_world_cam.shape != (V, 4, 4):
            raise ValueError(
                f'K must be ({V}, 3, 3) and T_world_cam ({V}, 4, 4), got {self.K.shape} '
                f'and {self.T_world_cam.shape}'
            )

    def __len__(self) -> int:
        return int(self.images.shape[0])

    @classmethod
    def empty(cls, height: int, width: int) -> 'Keyframes':
        return cls(
            np.zeros((0, height, width, 3), np.uint8),
            np.zeros((0, height, width), np.float32),
            np.zeros((0, 3, 3), np.float32),
            np.zeros((0, 4, 4), np.float64),
        )


@dataclass
class CompletedObject:
    """One detected object with its complete geometry (the network's output at the API)."""

    id: int
    class_id: int
    score: float
    box_min_m: np.ndarray  # (3,) world frame
    box_max_m: np.ndarray  # (3,)
    origin_m: np.ndarray  # (3,) corner of occupancy voxel (0, 0, 0)
    voxel_size_m: float
    occupancy: np.ndarray  # (X, Y, Z) bool, complete (observed + predicted)
    observed: np.ndarray  # (X, Y, Z) bool, subset of occupancy seen in the scan
    extra: dict = field(default_factory=dict)

    @property
    def class_name(self) -> str:
        return CLASS_NAMES[self.class_id]

    @property
    def num_voxels(self) -> int:
        return int(self.occupancy.sum())

    @property
    def observed_fraction(self) -> float:
        n = self.num_voxels
        return float((self.observed & self.occupancy).sum() / n) if n else 0.0

    def voxel_centers_m(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres ``(N, 3)`` float32 of the occupied voxels and their observed flags ``(N,)``."""
        idx = np.argwhere(self.occupancy)
        centers = self.origin_m[None, :] + (idx + 0.5) * self.voxel_size_m
        return centers.astype(np.float32), self.observed[tuple(idx.T)]

    def summary(self) -> dict:
        """Plain JSON-able description (what the ROS service and the replay tool return)."""
        return {
            'id': int(self.id),
            'class': self.class_name,
            'class_id': int(self.class_id),
            'score': round(float(self.score), 4),
            'box_min_m': [round(float(v), 4) for v in self.box_min_m],
            'box_max_m': [round(float(v), 4) for v in self.box_max_m],
            'voxels': self.num_voxels,
            'observed_fraction': round(self.observed_fraction, 4),
        }
