"""
TSDF fusion benchmark: frames/s, peak memory and mesh accuracy, against Open3D when installed.

A synthetic 5 x 5 x 3 m room with furniture-sized boxes is ray-cast into 100 depth frames
(640 x 480, fx = fy = 525) along a loop inside it; the frames are fused at 4.69 cm and 1 cm.
Frames/s is the median of 5 runs over all frames (CPU), ours and Open3D alternating so that
both see the same machine load, after one warm-up each (numba loads its compiled kernels). Ours
fuses with ``TSDFVolume``'s default kernel (numba, one thread; ``--kernel torch`` and
``--ours-threads`` for the torch path); Open3D uses its default threads (``--threads`` also sets
torch's global count). Accuracy is the mean distance of the extracted mesh's vertices to the true
surface (exact, from the boxes' signed distances). The machine's load average is printed before
and after, since it matters on shared machines.

    .venv/bin/python bench/tsdf.py [--frames 100] [--frames-1cm 10]

The last line printed is ``tsdf_vs_open3d_fps_ratio: <number>`` (nan without Open3D), the ratio
at 4.69 cm.
"""

import argparse
import functools
import math
import os
import resource
import statistics
import time

import numpy as np
import torch
import trimesh

from revealnet_core.data.synthetic.render import render_depth
from revealnet_core.fusion import TSDFConfig, TSDFVolume

ROOM_M = (5.0, 5.0, 3.0)
# Furniture boxes (min_xyz, max_xyz), metres, resting on the floor or against walls.
BOXES_M = [
    ((0.3, 0.3, 0.0), (1.3, 2.3, 0.5)),  # bed
    ((3.6, 0.2, 0.0), (4.8, 0.8, 2.0)),  # wardrobe
    ((2.0, 3.0, 0.0), (3.2, 3.8, 0.75)),  # table
    ((4.4, 2.5, 0.0), (4.8, 4.5, 1.8)),  # bookshelf
    ((0.2, 3.8, 0.0), (0.9, 4.6, 0.9)),  # cabinet
    ((2.3, 1.2, 0.0), (2.8, 1.7, 0.45)),  # stool
]
WIDTH, HEIGHT, FOCAL = 640, 480, 525.0


def room_mesh() -> trimesh.Trimesh:
    """The room's walls, floor and ceiling (an inward box) plus the furniture boxes."""
    parts = []
    for lo, hi in [((0.0, 0.0, 0.0), ROOM_M)] + BOXES_M:
        lo, hi = np.asarray(lo), np.asarray(hi)
        box = trimesh.creation.box(extents=hi - lo)
        box.apply_translation((lo + hi) / 2)
        parts.append(box)
    return trimesh.util.concatenate(parts)


def surface_distance_m(points_m: np.ndarray) -> np.ndarray:
    """Exact distance ``(N,)`` of points to the scene surface (walls and box faces)."""

    def box_sdf(lo, hi):
        lo, hi = np.asarray(lo), np.asarray(hi)
        c, h = (lo + hi) / 2, (hi - lo) / 2
        q = np.abs(points_m - c) - h
        return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)

    dist = np.abs(box_sdf((0.0, 0.0, 0.0), ROOM_M))
    for lo, hi in BOXES_M:
        dist = np.minimum(dist, np.abs(box_sdf(lo, hi)))
    return dist


def camera_path(n: int) -> list[np.ndarray]:
    """``n`` poses T_world_cam on an ellipse at 1.2-1.7 m height, looking around the room."""
    poses = []
    for i in range(n):
        s = i / n
        a = 2 * math.pi * s
        pos = np.array(
            [2.5 + 1.2 * math.cos(a), 2.5 + 0.9 * math.sin(a), 1.45 + 0.25 * math.sin(3 * a)]
        )
        yaw = a + math.pi / 2 + 0.6 * math.sin(2 * a)  # roughly along the path, swaying
        pitch = -0.25 + 0.15 * math.sin(5 * a)  # slightly down
        fwd = np.array(
            [math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch), math.sin(pitch)]
        )
        right = np.cross(fwd, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = right, down, fwd, pos
        poses.append(T)
    return poses


def intrinsics() -> np.ndarray:
    return np.array([[FOCAL, 0, (WIDTH - 1) / 2], [0, FOCAL, (HEIGHT - 1) / 2], [0, 0, 1.0]])


def render_frames(n: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    mesh = room_mesh()
    K = intrinsics()
    poses = camera_path(n)
    depths = [render_depth(mesh, K, T, HEIGHT, WIDTH)[0] for T in poses]
    return depths, poses


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class OursRun:
    """Fuses the frames with ``TSDFVolume``; ``once()`` times one pass, ``result()`` scores it."""

    def __init__(
        self, depths, poses, voxel_m: float, cpu_threads: int | None = 1, kernel: str = 'auto'
    ):
        self.K = intrinsics()
        cfg = TSDFConfig(voxel_size_m=voxel_m, max_depth_m=8.0, max_memory_mb=8192)
        self.depths = [torch.from_numpy(d) for d in depths]
        self.poses = poses
        self.make = functools.partial(TSDFVolume, cfg, cpu_threads=cpu_threads, kernel=kernel)
        self.make().integrate(self.depths[0], self.K, poses[0])  # warm-up
        self.vol = None

    def once(self) -> float:
        vol = self.make()
        t0 = time.perf_counter()
        for d, T in zip(self.depths, self.poses):
            vol.integrate(d, self.K, T)
        self.vol = vol
        return time.perf_counter() - t0

    def result(self):
        """(accuracy m, volume MB, vertices) of the last pass."""
        mesh = self.vol.extract_mesh()
        acc = (
            float(surface_distance_m(np.asarray(mesh.vertices)).mean())
            if len(mesh.vertices)
            else float('nan')
        )
        return acc, self.vol.memory_bytes / 2**20, len(mesh.vertices)


class Open3DRun:
    """Open3D tensor VoxelBlockGrid, the pipeline of its integration tutorial (CPU)."""

    def __init__(self, o3d, depths, poses, voxel_m: float):
        self.o3d = o3d
        self.dev = o3d.core.Device('CPU:0')
        self.K = o3d.core.Tensor(intrinsics(), o3d.core.Dtype.Float64)
        self.images = [o3d.t.geometry.Image(o3d.core.Tensor(d)) for d in depths]
        self.extrinsics = [
            o3d.core.Tensor(np.linalg.inv(T), o3d.core.Dtype.Float64) for T in poses
        ]
        self.voxel_m = voxel_m
        self.vbg = None
        self.once()  # warm-up

    def once(self) -> float:
        o3d = self.o3d
        vbg = o3d.t.geometry.VoxelBlockGrid(
            attr_names=('tsdf', 'weight'),
            attr_dtypes=(o3d.core.float32, o3d.core.float32),
            attr_channels=((1), (1)),
            voxel_size=self.voxel_m,
            block_resolution=8,
            block_count=40000 if self.voxel_m > 0.02 else 400000,
            device=self.dev,
        )
        t0 = time.perf_counter()
        for img, ext in zip(self.images, self.extrinsics):
            blocks = vbg.compute_unique_block_coordinates(img, self.K, ext, 1.0, 8.0, 3.0)
            vbg.integrate(blocks, img, self.K, ext, 1.0, 8.0, 3.0)
        self.vbg = vbg
        return time.perf_counter() - t0

    def result(self):
        """(accuracy m, vertices) of the last pass."""
        verts = np.asarray(self.vbg.extract_triangle_mesh().to_legacy().vertices)
        acc = float(surface_distance_m(verts).mean()) if len(verts) else float('nan')
        return acc, len(verts)


def median_fps(n_frames: int, times: list[float]) -> float:
    return n_frames / statistics.median(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--frames', type=int, default=100)
    parser.add_argument(
        '--frames-1cm',
        type=int,
        default=10,
        help='frames fused at 1 cm (the first N of the path; 100 takes minutes)',
    )
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--threads', type=int, default=2, help='torch global CPU threads')
    parser.add_argument(
        '--ours-threads',
        type=int,
        default=1,
        help='TSDFVolume cpu_threads, torch kernel only (0: torch global setting)',
    )
    parser.add_argument(
        '--kernel',
        choices=('auto', 'numba', 'torch'),
        default='auto',
        help="TSDFVolume kernel ('auto': numba on the CPU)",
    )
    args = parser.parse_args()
    ours_threads = args.ours_threads or None
    torch.set_num_threads(args.threads)
    try:
        import open3d as o3d
    except ImportError as e:  # bench-only extra: requirements/bench.txt + libusb-1.0-0
        o3d = None
        print(f'open3d not importable ({e}); Open3D comparison skipped')

    t0 = time.perf_counter()
    depths, poses = render_frames(args.frames)
    print(f'rendered {len(depths)} frames {WIDTH}x{HEIGHT} in {time.perf_counter() - t0:.1f} s')
    print(
        'load average (1, 5, 15 min): %.2f %.2f %.2f on %d CPUs'
        % (*os.getloadavg(), os.cpu_count())
    )
    ratio = float('nan')
    for voxel_m, n in (
        (TSDFConfig().voxel_size_m, args.frames),
        (0.01, min(args.frames_1cm, args.frames)),
    ):
        if n == 0:
            continue
        tag = f'{voxel_m * 100:g}cm'
        reps = args.repeats if voxel_m > 0.02 else 1
        note = '' if n == args.frames else f' (first {n} of {args.frames} frames, 1 run)'
        ours = OursRun(depths[:n], poses[:n], voxel_m, ours_threads, args.kernel)
        theirs = Open3DRun(o3d, depths[:n], poses[:n], voxel_m) if o3d is not None else None
        ours_t, theirs_t = [], []
        for _ in range(reps):  # alternate, so that both see the same machine load
            ours_t.append(ours.once())
            if theirs is not None:
                theirs_t.append(theirs.once())
        fps = median_fps(n, ours_t)
        acc, mem_mb, nv = ours.result()
        print(
            f'[{tag}]{note} ours:   {fps:8.1f} frames/s  accuracy {acc * 1000:.2f} mm '
            f'({nv} vertices)  volume {mem_mb:.0f} MB  peak RSS {peak_rss_mb():.0f} MB'
        )
        if theirs is not None:
            o_fps = median_fps(n, theirs_t)
            o_acc, o_nv = theirs.result()
            print(
                f'[{tag}]{note} open3d: {o_fps:8.1f} frames/s  accuracy {o_acc * 1000:.2f} mm '
                f'({o_nv} vertices)  peak RSS {peak_rss_mb():.0f} MB'
            )
            print(f'[{tag}] ratio ours/open3d: {fps / o_fps:.2f}')
            if voxel_m > 0.02:
                ratio = fps / o_fps
    print('load average (1, 5, 15 min): %.2f %.2f %.2f' % os.getloadavg())
    if o3d is None:
        print('note: install requirements/bench.txt (and Debian libusb-1.0-0) for the ratio')
    print(f'tsdf_vs_open3d_fps_ratio: {ratio:.3f}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
