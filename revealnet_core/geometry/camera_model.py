"""
A camera's intrinsics and lens distortion, and undistortion of its images (OpenCV).

Distortion models (ROS ``sensor_msgs/CameraInfo`` names and coefficient order): ``plumb_bob``
(k1 k2 t1 t2 k3), ``rational_polynomial`` (k1 k2 t1 t2 k3 k4 k5 k6) and ``equidistant`` (fisheye
k1 k2 k3 k4). Images are undistorted onto the same intrinsics ``K`` (so fusion uses ``K``
unchanged) with remap tables cached per calibration. All-zero coefficients pass images through
untouched; an unknown model with non-zero coefficients raises ValueError.
"""

from dataclasses import dataclass
import functools

import numpy as np

DISTORTION_MODELS = {'plumb_bob': (4, 5), 'rational_polynomial': (8,), 'equidistant': (4,)}
# Largest image side accepted (pixels): above today's largest depth and colour sensors (8K), small
# enough that an undistortion map (2 x 4 bytes per pixel) stays below 2.2 GB.
MAX_IMAGE_SIDE_PX = 16384


@dataclass(frozen=True)
class CameraModel:
    """
    Pinhole intrinsics plus distortion of one camera.

    K: (3, 3) float64 pixels; distortion: (N,) float64 coefficients in ROS order;
    width / height: image size in pixels.
    """

    K: np.ndarray
    distortion: np.ndarray
    distortion_model: str
    width: int
    height: int

    @property
    def is_distorted(self) -> bool:
        return bool(np.any(self.distortion != 0))

    def key(self) -> tuple:
        """Hashable calibration values (the undistortion cache key)."""
        return (
            self.distortion_model,
            tuple(self.K.ravel().tolist()),
            tuple(self.distortion.tolist()),
            self.width,
            self.height,
        )


def undistort_image(
    image: np.ndarray, camera: CameraModel, interpolation: str = 'linear'
) -> np.ndarray:
    """
    Undistort ``image`` (H, W) or (H, W, C) taken by ``camera`` onto the same ``K``.

    Use ``interpolation='nearest'`` for depth (no blending across depth edges); pixels with no
    source become 0. Returns the input object itself when all coefficients are zero.
    """
    if image.shape[:2] != (camera.height, camera.width):
        raise ValueError(
            f'image of shape {image.shape} does not match the camera size '
            f'{camera.height} x {camera.width}'
        )
    if not camera.is_distorted:
        return image
    import cv2

    flags = {'linear': cv2.INTER_LINEAR, 'nearest': cv2.INTER_NEAREST}
    if interpolation not in flags:
        raise ValueError(f"interpolation must be 'linear' or 'nearest', got {interpolation!r}")
    map_x, map_y = undistortion_maps(camera)
    return cv2.remap(
        image, map_x, map_y, flags[interpolation], borderMode=cv2.BORDER_CONSTANT, borderValue=0
    )


def undistortion_maps(camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV remap tables ``(H, W)`` float32 x2 for ``camera``, cached on its calibration."""
    check_distortion(camera)
    return _cached_maps(camera.key())


def check_distortion(camera: CameraModel) -> None:
    """Raise ValueError unless ``camera``'s model and coefficient count can be undistorted."""
    model = camera.distortion_model
    if model not in DISTORTION_MODELS:
        raise ValueError(
            f'unknown distortion model {model!r} with non-zero coefficients; supported: '
            f'{", ".join(DISTORTION_MODELS)}'
        )
    if camera.distortion.size not in DISTORTION_MODELS[model]:
        raise ValueError(
            f'{model} needs {" or ".join(map(str, DISTORTION_MODELS[model]))} coefficients, '
            f'got {camera.distortion.size}'
        )


@functools.lru_cache(maxsize=8)
def _cached_maps(key: tuple) -> tuple[np.ndarray, np.ndarray]:
    import cv2

    model, K_values, coefficients, width, height = key
    K = np.asarray(K_values, np.float64).reshape(3, 3)
    D = np.asarray(coefficients, np.float64)
    if model == 'equidistant':
        maps = cv2.fisheye.initUndistortRectifyMap(
            K, D, np.eye(3), K, (width, height), cv2.CV_32FC1
        )
    else:
        maps = cv2.initUndistortRectifyMap(K, D, None, K, (width, height), cv2.CV_32FC1)
    for table in maps:
        table.flags.writeable = False  # shared by every caller of the cache
    return maps
