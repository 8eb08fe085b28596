"""
The unit a scan session fuses: one depth image with its camera pose, camera and colour.

Adapters (the ROS node, the bag replay, the demo) convert messages into a :class:`Frame`; they do
no checking of their own beyond decoding. Everything else (which camera describes the depth image,
sizes, undistortion, valid depth, the rigid pose, fusion errors) is decided once, by
:meth:`revealnet_core.pipeline.session.ScanSession.fuse`.
"""

from dataclasses import dataclass

import numpy as np

from revealnet_core.geometry.camera_model import CameraModel


@dataclass
class Frame:
    """
    One RGB-D frame in the core's units and frames.

    ``camera`` describes the depth image (intrinsics and distortion, pixels); when it is None the
    colour camera is used if its image size is the depth image's (registered depth, e.g.
    RealSense ``aligned_depth_to_color``).
    """

    stamp_ns: int  # time of the depth image (nanoseconds, the sensor's clock)
    depth_m: np.ndarray  # (H, W) float32 metres; 0, NaN or outside the depth range = invalid
    T_world_cam: np.ndarray  # (4, 4) float64: depth optical frame (x right, y down) -> world
    camera: CameraModel | None = None  # the depth camera; None = not received
    color_rgb: np.ndarray | None = None  # (H, W, 3) uint8 registered to the depth image
    color_camera: CameraModel | None = None  # the colour camera (fallback for ``camera``)
    arrival_s: float | None = None  # time.monotonic() when the depth arrived (latency stats)


class FrameRejected(ValueError):
    """A frame that cannot be fused; ``cause`` is one of ``DROP_CAUSES``."""

    def __init__(self, cause: str, message: str):
        super().__init__(message)
        self.cause = cause
