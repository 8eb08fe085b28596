"""
Ray-cast depth images of trimesh meshes (embree through trimesh).

Pixels follow ``revealnet_core.geometry.camera``: pixel ``(u, v)`` has its centre at integer
coordinates, so the ray of pixel ``(u, v)`` goes through ``((u - cx) / fx, (v - cy) / fy, 1)`` in
the camera optical frame (x right, y down, z forward).
"""

import numpy as np
import trimesh


def _intersector(mesh: trimesh.Trimesh):
    """Embree intersector of ``mesh`` (cached on the mesh by trimesh)."""
    try:
        from trimesh.ray.ray_pyembree import RayMeshIntersector
    except ImportError:  # pragma: no cover - embreex is a pinned dependency
        return mesh.ray
    cache = mesh._cache
    key = 'revealnet_embree'
    if key not in cache:
        cache[key] = RayMeshIntersector(mesh)
    return cache[key]


def camera_rays(K, T_world_cam, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """
    World-frame rays of every pixel.

    Returns:
        ``origins`` ``(H * W, 3)`` and ``directions`` ``(H * W, 3)`` float64 world frame, one per
        pixel in row-major order; a direction has camera-frame z = 1 (not unit length).
    """
    K = np.asarray(K, dtype=np.float64)
    T = np.asarray(T_world_cam, dtype=np.float64)
    if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f'K must be 3x3 with positive focal lengths, got {K.tolist()}')
    if T.shape != (4, 4):
        raise ValueError(f'T_world_cam must have shape (4, 4), got {T.shape}')
    if height <= 0 or width <= 0:
        raise ValueError(f'height and width must be positive, got {height} x {width}')
    v, u = np.meshgrid(
        np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing='ij'
    )
    dirs_cam = np.stack(
        [(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1
    ).reshape(-1, 3)
    dirs_world = dirs_cam @ T[:3, :3].T
    origins = np.broadcast_to(T[:3, 3], dirs_world.shape).copy()
    return origins, dirs_world


def render_depth(
    mesh: trimesh.Trimesh, K, T_world_cam, height: int, width: int
) -> tuple[np.ndarray, np.ndarray]:
    """
    Ray-cast a depth image of ``mesh`` seen by a pinhole camera.

    Args:
        mesh: world-frame triangle mesh, metres.
        K: ``(3, 3)`` intrinsics.
        T_world_cam: ``(4, 4)`` camera-to-world pose (optical frame).
        height, width: image size in pixels.

    Returns:
        ``depth_m`` ``(H, W)`` float32: z of the first hit in the camera optical frame (not the
        ray length), 0 where nothing is hit; ``face_index`` ``(H, W)`` int64 index of the hit
        triangle, -1 where nothing is hit.
    """
    origins, dirs = camera_rays(K, T_world_cam, height, width)
    depth = np.zeros(height * width, dtype=np.float32)
    face = np.full(height * width, -1, dtype=np.int64)
    if len(mesh.faces) == 0:
        return depth.reshape(height, width), face.reshape(height, width)
    locations, index_ray, index_tri = _intersector(mesh).intersects_location(
        origins, dirs, multiple_hits=False
    )
    if len(index_ray):
        T = np.asarray(T_world_cam, dtype=np.float64)
        # Camera-frame z of the hit: third row of R^T applied to (p - t).
        z = (locations - T[:3, 3]) @ T[:3, 2]
        ok = z > 0
        depth[index_ray[ok]] = z[ok].astype(np.float32)
        face[index_ray[ok]] = index_tri[ok]
    return depth.reshape(height, width), face.reshape(height, width)
