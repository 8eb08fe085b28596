"""
Incremental projective TSDF fusion (Curless & Levoy 1996) on a growable dense voxel grid.

The volume lives on the global lattice of its voxel size: the voxel with lattice index
``g = (gx, gy, gz)`` (integers, any sign) has its centre at ``(g + 0.5) * voxel_size_m`` in the
world frame. Storage is a dense block ``[lo, lo + dims)`` of that lattice which grows, in chunks
aligned to multiples of ``CHUNK_VOXELS``, to cover what the camera sees: the viewing frustum up to
the observed depths plus the truncation distance.

Per frame every voxel centre in front of the camera is projected with ``K``; it takes the depth
``d`` of the nearest pixel and its signed distance ``sdf = d - z`` (z of the voxel in the camera
optical frame, positive in front of the surface). Voxels with ``sdf >= -trunc`` (free space in
front of the surface and the truncation band behind it) are updated with a weighted running
average of ``min(sdf, trunc)`` of weight 1 per frame, the weight capped at ``max_weight``. A voxel
is *known* once updated (weight > 0); observed free space therefore reads ``+trunc``.
"""

import contextlib
from dataclasses import asdict, dataclass, replace
import functools
import json
import math
import os

import numpy as np
import torch
import torch.nn.functional as F

from revealnet_core.fusion import cpu_kernels
from revealnet_core.fusion.culling import frustum_box, select_blocks, tile_max_pyramid, TILE_PX
from revealnet_core.geometry import check_intrinsics, check_rigid, Grid
from revealnet_core.objects import Keyframes
from revealnet_core.settings import setting, validate

CHUNK_VOXELS = 16  # the allocated block grows in lattice-aligned chunks of this size
MAX_LATTICE_INDEX = 2**40  # blocks reaching farther from the origin are refused (5e10 m)
_TILE_PX = TILE_PX  # image tiles used to bound the frustum region of a frame
BLOCK_VOXELS = 4  # frames are culled and processed in blocks of BLOCK_VOXELS^3 voxels
_FILE_MAGIC = 'revealnet-tsdf-volume'  # also checked by volume_io.read_volume_file
_FILE_VERSION = 1


@dataclass(frozen=True)
class TSDFConfig:
    """Fusion parameters (metres; truncation in voxels)."""

    voxel_size_m: float = setting(
        0.0469, 'TSDF voxel edge length in metres (the paper uses 4.69 cm).', low=0.001, high=1.0
    )
    truncation_voxels: float = setting(
        3.0, 'TSDF truncation distance in voxels.', low=0.5, high=32.0
    )
    min_depth_m: float = setting(
        0.1,
        'Depth readings closer than this (metres) are ignored.',
        low=0.0,
        high=100.0,
        live=True,
    )
    max_depth_m: float = setting(
        4.0,
        'Depth readings farther than this (metres) are ignored.',
        low=0.01,
        high=100.0,
        live=True,
    )
    max_weight: float = setting(
        64.0, 'Cap of the per-voxel fusion weight (running average window).', low=1.0, high=1e6
    )
    bounds_min_m: tuple[float, float, float] | None = None  # optional fixed region (world)
    bounds_max_m: tuple[float, float, float] | None = None
    max_memory_mb: float = setting(
        4096.0,
        'Volume memory cap in MiB; frames that would grow the volume past it are dropped.',
        low=0.01,
        high=1e7,
    )

    def __post_init__(self):
        validate(self)
        if not 0 < self.min_depth_m < self.max_depth_m:
            raise ValueError(
                f'need 0 < min_depth_m < max_depth_m, got {self.min_depth_m}, {self.max_depth_m}'
            )
        if (self.bounds_min_m is None) != (self.bounds_max_m is None):
            raise ValueError('bounds_min_m and bounds_max_m must be given together')
        if self.bounds_min_m is not None:
            lo = np.asarray(self.bounds_min_m, dtype=np.float64)
            hi = np.asarray(self.bounds_max_m, dtype=np.float64)
            if lo.shape != (3,) or hi.shape != (3,) or not (hi > lo).all():
                raise ValueError(
                    f'bounds must be two 3-vectors with max > min, got {self.bounds_min_m} '
                    f'and {self.bounds_max_m}'
                )

    @property
    def truncation_m(self) -> float:
        return self.truncation_voxels * self.voxel_size_m


class VolumeMemoryError(MemoryError):
    """Growing the volume would exceed ``TSDFConfig.max_memory_mb``; the volume is unchanged."""


@dataclass
class VolumeCrop:
    """
    Dense copy of a volume region on ``grid``.

    tsdf_vox: (X, Y, Z) float32 signed distance in voxel units, clipped to +-truncation,
    unobserved = -truncation; weight: (X, Y, Z) float32; known: (X, Y, Z) bool (weight > 0);
    color: (X, Y, Z, 3) uint8 RGB (0 where never coloured).
    """

    grid: Grid
    tsdf_vox: np.ndarray
    weight: np.ndarray
    known: np.ndarray
    color: np.ndarray


@dataclass
class IntegrationStats:
    """What one ``integrate`` call did."""

    voxels_processed: int  # voxels of the frustum box that were projected
    voxels_updated: int  # voxels whose TSDF and weight changed (newly known or refined)
    grew: bool  # whether the allocated block grew


def _as_tensor(x, name: str, device) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.to(device)
    if isinstance(x, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(x)).to(device)
    raise ValueError(f'{name} must be a numpy array or torch tensor, got {type(x).__name__}')


def _to_float64(x, name: str) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f'{name} must be a numeric array, got {type(x).__name__}') from e


@functools.cache
def _block_offsets() -> np.ndarray:
    """(B^3, 3) int64 voxel offsets inside a block, x slowest, z fastest."""
    r = np.arange(BLOCK_VOXELS, dtype=np.int64)
    return np.stack(np.meshgrid(r, r, r, indexing='ij'), axis=-1).reshape(-1, 3)


@contextlib.contextmanager
def _cpu_threads(device: torch.device, n: int | None):
    """Run the block with ``n`` intra-op threads on CPU (None: leave torch's setting)."""
    prev = torch.get_num_threads()
    if device.type != 'cpu' or n is None or n == prev:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(prev)


def _lattice_index(value_m: float, voxel_size_m: float, what: str) -> int:
    """Integer ``n`` with ``value_m == n * voxel_size_m`` (ValueError if not on the lattice)."""
    n = value_m / voxel_size_m
    r = round(n)
    if abs(n - r) > 1e-3:
        raise ValueError(
            f'{what} {value_m} is not a multiple of voxel_size_m {voxel_size_m} '
            '(grids must be aligned to the global lattice)'
        )
    return int(r)


class TSDFVolume:
    """
    Growable TSDF volume; see the module docstring for the model.

    Storage (on ``device``): ``tsdf`` (X, Y, Z) float32 metres in [-trunc, trunc], ``weight``
    (X, Y, Z) float32 in [0, max_weight], ``color`` (X, Y, Z, 3) uint8 (allocated with the first
    coloured frame). Array index ``i`` is lattice index ``lo + i``, centre
    ``(lo + i + 0.5) * voxel_size_m``.

    ``kernel`` picks how frames are fused: ``'numba'`` (compiled loops, one thread; CPU only),
    ``'torch'`` (tensor operations on ``device``, ``cpu_threads`` intra-op threads on CPU) or
    ``'auto'`` (numba on CPU, torch on CUDA). Both compute the same values.
    """

    def __init__(
        self,
        config: TSDFConfig = TSDFConfig(),
        device: torch.device | str = 'cpu',
        cpu_threads: int | None = 1,
        kernel: str = 'auto',
    ):
        if not isinstance(config, TSDFConfig):
            raise ValueError(f'config must be a TSDFConfig, got {type(config).__name__}')
        if cpu_threads is not None and not (isinstance(cpu_threads, int) and cpu_threads >= 1):
            raise ValueError(f'cpu_threads must be None or an int >= 1, got {cpu_threads!r}')
        if kernel not in ('auto', 'numba', 'torch'):
            raise ValueError(f"kernel must be 'auto', 'numba' or 'torch', got {kernel!r}")
        self.config = config
        self.device = torch.device(device)
        if kernel == 'numba' and self.device.type != 'cpu':
            raise ValueError(f"kernel 'numba' runs on the CPU only, not on {self.device}")
        self.kernel = (
            ('numba' if self.device.type == 'cpu' else 'torch') if kernel == 'auto' else kernel
        )
        self.cpu_threads = cpu_threads
        if config.bounds_min_m is not None:
            v = config.voxel_size_m
            lo = np.floor(np.asarray(config.bounds_min_m) / v + 1e-6).astype(np.int64)
            hi = np.ceil(np.asarray(config.bounds_max_m) / v - 1e-6).astype(np.int64)
            self._region = (lo, np.maximum(hi, lo + 1))
        else:
            self._region = None
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget everything (frees the storage)."""
        self._lo = np.zeros(3, dtype=np.int64)
        self._tsdf = torch.zeros((0, 0, 0), dtype=torch.float32, device=self.device)
        self._weight = torch.zeros((0, 0, 0), dtype=torch.float32, device=self.device)
        self._color = None
        self._frames = 0
        self._depth_buf = None  # depth buffer reused across frames (padded for torch)

    @property
    def frames_integrated(self) -> int:
        return self._frames

    @property
    def memory_bytes(self) -> int:
        n = self._tsdf.nbytes + self._weight.nbytes
        return int(n + (self._color.nbytes if self._color is not None else 0))

    @property
    def allocated_grid(self) -> Grid | None:
        """Grid of the allocated block (None when nothing is allocated)."""
        dims = tuple(int(n) for n in self._tsdf.shape)
        if min(dims) == 0:
            return None
        v = self.config.voxel_size_m
        return Grid(tuple(round(float(i * v), 10) for i in self._lo), v, dims)

    def _bytes_per_voxel(self, with_color: bool) -> int:
        return 8 + (3 if with_color else 0)

    # ------------------------------------------------------------------ growth
    def _ensure(self, lo: np.ndarray, hi: np.ndarray, with_color: bool) -> bool:
        """
        Make the block cover lattice box ``[lo, hi)`` (and hold colour if asked).

        Raises VolumeMemoryError before changing anything if the result exceeds the cap.
        """
        dims = np.asarray(self._tsdf.shape, dtype=np.int64)
        cur_lo, cur_hi = self._lo, self._lo + dims
        empty = dims.min() == 0
        need_grow = empty or (lo < cur_lo).any() or (hi > cur_hi).any()
        need_color = with_color and self._color is None
        if not need_grow and not need_color:
            return False
        if need_grow:
            c = CHUNK_VOXELS
            new_lo = np.floor_divide(lo if empty else np.minimum(lo, cur_lo), c) * c
            new_hi = -np.floor_divide(-(hi if empty else np.maximum(hi, cur_hi)), c) * c
            if self._region is not None:
                new_lo = np.maximum(new_lo, self._region[0])
                new_hi = np.minimum(new_hi, self._region[1])
        else:
            new_lo, new_hi = cur_lo, cur_hi
        new_dims = new_hi - new_lo
        color = with_color or self._color is not None
        reach = max(abs(int(n)) for n in (*new_lo, *new_hi))
        if reach > MAX_LATTICE_INDEX or (new_dims <= 0).any():  # a pose far out (or overflowed)
            raise VolumeMemoryError(
                f'TSDF volume would reach lattice index {reach} (more than '
                f'{MAX_LATTICE_INDEX} voxels from the origin), beyond any max_memory_mb='
                f'{self.config.max_memory_mb}; fused data kept'
            )
        # Python ints: np.prod of int64 wraps around for a box spanning ~1e15 m
        need_bytes = math.prod(int(n) for n in new_dims) * self._bytes_per_voxel(color)
        cap = self.config.max_memory_mb * 2**20
        if need_bytes > cap:
            raise VolumeMemoryError(
                f'TSDF volume would need {need_bytes / 2**20:.1f} MB for '
                f'{tuple(int(n) for n in new_dims)} '
                f'voxels, above max_memory_mb={self.config.max_memory_mb}; fused data kept'
            )
        shape = tuple(int(n) for n in new_dims)
        if need_grow:
            tsdf = torch.zeros(shape, dtype=torch.float32, device=self.device)
            weight = torch.zeros(shape, dtype=torch.float32, device=self.device)
            col = (
                torch.zeros(shape + (3,), dtype=torch.uint8, device=self.device) if color else None
            )
            if not empty:
                a = cur_lo - new_lo
                b = a + dims
                sl = (slice(a[0], b[0]), slice(a[1], b[1]), slice(a[2], b[2]))
                tsdf[sl] = self._tsdf
                weight[sl] = self._weight
                if self._color is not None:
                    col[sl] = self._color
            self._tsdf, self._weight, self._color, self._lo = tsdf, weight, col, new_lo
        else:
            self._color = torch.zeros(shape + (3,), dtype=torch.uint8, device=self.device)
        return need_grow

    # ------------------------------------------------------------------ integration
    def _check_frame(self, depth_m, K, T_world_cam, color):
        depth = _as_tensor(depth_m, 'depth_m', self.device)
        if depth.ndim != 2 or min(depth.shape) == 0:
            raise ValueError(f'depth_m must have shape (H, W), got {tuple(depth.shape)}')
        if not depth.is_floating_point():
            raise ValueError(f'depth_m must be float metres, got dtype {depth.dtype}')
        K_np = _to_float64(K, 'K')
        if K_np.shape != (3, 3):
            raise ValueError(f'K must have shape (3, 3), got {K_np.shape}')
        if not (np.isfinite(K_np).all() and K_np[0, 0] > 0 and K_np[1, 1] > 0):
            check_intrinsics(torch.from_numpy(K_np))  # raises with the reason
        T_np = _to_float64(T_world_cam, 'T_world_cam')
        if T_np.shape != (4, 4):
            raise ValueError(f'T_world_cam must have shape (4, 4), got {T_np.shape}')
        check_rigid(T_np)
        col = None
        if color is not None:
            col = _as_tensor(color, 'color', self.device)
            if col.ndim != 3 or col.shape[2] != 3:
                raise ValueError(f'color must have shape (H, W, 3), got {tuple(col.shape)}')
            if tuple(col.shape[:2]) != tuple(depth.shape):
                raise ValueError(
                    f'color size {tuple(col.shape[:2])} differs from depth_m size '
                    f'{tuple(depth.shape)}'
                )
            if col.dtype != torch.uint8:
                raise ValueError(f'color must be uint8 RGB, got dtype {col.dtype}')
        return depth, K_np, T_np, col

    def _padded_depth(self, depth: torch.Tensor) -> tuple[torch.Tensor, np.ndarray]:
        """
        Depth with invalid pixels set to -inf inside a -inf border, and per-tile maxima.

        Returns:
            ``padded`` (Hp, Wp) float32 whose pixel (1 + v, 1 + u) is depth pixel (v, u) (Hp, Wp
            are H + 2, W + 2 rounded up so tiles divide them), and ``tile_max``
            (ceil(H / 16), ceil(W / 16)) float64 numpy, -inf for tiles without valid depth.
        """
        cfg = self.config
        H, W = depth.shape
        ty, tx = -(-H // _TILE_PX), -(-W // _TILE_PX)
        shape = (ty * _TILE_PX + 2, tx * _TILE_PX + 2)
        buf = self._depth_buf
        if buf is None or tuple(buf.shape) != shape or buf.device != depth.device:
            buf = torch.full(shape, float('-inf'), dtype=torch.float32, device=depth.device)
            self._depth_buf = buf
        inner = buf[1 : H + 1, 1 : W + 1]
        # Valid iff min_depth <= d <= max_depth (float32 compare). One pass sets -inf and
        # d < min_depth to -inf; frames with NaN or d > max_depth (or +inf) take one to three more.
        lo = float(np.nextafter(np.float32(cfg.min_depth_m), np.float32(-np.inf)))
        torch.ops.aten.threshold.out(depth.to(torch.float32), lo, float('-inf'), out=inner)
        tile_max = self._tile_max(buf, ty, tx)
        has_nan = bool(np.isnan(tile_max).any())
        if has_nan:
            torch.nan_to_num_(inner, nan=float('-inf'), posinf=float('-inf'))
        if has_nan or tile_max.max() > np.float32(cfg.max_depth_m):
            hi = float(np.nextafter(np.float32(-cfg.max_depth_m), np.float32(-np.inf)))
            inner.neg_()
            F.threshold_(inner, hi, float('inf'))
            inner.neg_()
            tile_max = self._tile_max(buf, ty, tx)
        return buf, tile_max

    @staticmethod
    def _tile_max(buf: torch.Tensor, ty: int, tx: int) -> np.ndarray:
        """(ty, tx) float64 maxima of the padded depth's tiles (-inf where none is valid)."""
        rows = buf[1 : 1 + ty * _TILE_PX].view(ty, _TILE_PX, buf.shape[1]).amax(dim=1)
        tile_max = rows[:, 1 : 1 + tx * _TILE_PX].reshape(ty, tx, _TILE_PX).amax(dim=2)
        return tile_max.cpu().numpy().astype(np.float64)

    def _frustum_box(self, tile_max: torch.Tensor, K: np.ndarray, T: np.ndarray, H: int, W: int):
        """
        Lattice box ``[lo, hi)`` holding every voxel centre this frame may update, or None.

        Each image tile contributes the pyramid from the camera to (tile's largest depth +
        truncation) through its corner rays (pixel edges); the box bounds their union.
        """
        cfg = self.config
        box = frustum_box(
            tile_max,
            K,
            np.ascontiguousarray(T[:3, :3]),
            np.ascontiguousarray(T[:3, 3]),
            H,
            W,
            float(cfg.truncation_m),
            float(cfg.voxel_size_m),
        )
        if len(box) == 0:
            return None
        lo, hi = box
        if self._region is not None:
            lo = np.maximum(lo, self._region[0])
            hi = np.minimum(hi, self._region[1])
        if (hi <= lo).any():
            return None
        return lo, hi

    def integrate(self, depth_m, K, T_world_cam, color=None) -> IntegrationStats:
        """
        Fuse one frame.

        Args:
            depth_m: (H, W) float depth along the optical axis, metres (numpy or torch); 0, NaN,
                inf and values outside [min_depth_m, max_depth_m] are ignored.
            K: (3, 3) intrinsics of the depth image.
            T_world_cam: (4, 4) rigid camera-to-world pose (optical frame).
            color: optional (H, W, 3) uint8 RGB registered to the depth image.

        Returns:
            IntegrationStats. Raises VolumeMemoryError (volume unchanged) if covering the frame
            would exceed the memory cap.
        """
        depth, K_np, T_np, col = self._check_frame(depth_m, K, T_world_cam, color)
        if self.kernel == 'numba':
            return self._integrate_numba(depth, K_np, T_np, col)
        with _cpu_threads(self.device, self.cpu_threads):
            H, W = depth.shape
            padded, tile_max = self._padded_depth(depth)
            box = self._frustum_box(tile_max, K_np, T_np, H, W)
            if box is None:
                self._frames += 1
                return IntegrationStats(0, 0, False)
            lo, hi = box
            grew = self._ensure(lo, hi, col is not None)
            n_proc, n_upd = self._update_blocks(padded, tile_max, K_np, T_np, lo, hi, col, H, W)
        self._frames += 1
        return IntegrationStats(n_proc, n_upd, bool(grew))

    def _integrate_numba(
        self, depth: torch.Tensor, K: np.ndarray, T: np.ndarray, col: torch.Tensor | None
    ) -> IntegrationStats:
        """``integrate`` with the compiled CPU kernels (same values as the torch path)."""
        cfg = self.config
        H, W = depth.shape
        depth_np = np.ascontiguousarray(depth.to(torch.float32).numpy())
        clean = self._depth_buf
        if clean is None or clean.shape != (H, W):  # this volume's kernel never changes
            clean = self._depth_buf = np.empty((H, W), dtype=np.float32)
        tile_max = np.empty((-(-H // _TILE_PX), -(-W // _TILE_PX)), dtype=np.float64)
        cpu_kernels.clean_depth(
            depth_np,
            np.float32(cfg.min_depth_m),
            np.float32(cfg.max_depth_m),
            _TILE_PX,
            clean,
            tile_max,
        )
        box = self._frustum_box(tile_max, K, T, H, W)
        if box is None:
            self._frames += 1
            return IntegrationStats(0, 0, False)
        lo, hi = box
        # Growth copies with torch: on cpu_threads (as the torch path), so that no OpenMP
        # workers are left spinning beside the kernels.
        with _cpu_threads(self.device, self.cpu_threads):
            grew = self._ensure(lo, hi, col is not None)
        blocks = self._candidate_blocks(tile_max, K, T, lo, hi, H, W)
        n_proc = n_upd = 0
        if len(blocks):
            # Optical-frame centre of storage voxel l: R^T ((lo + l + 0.5) v - t) = A l + b.
            R, t, v = T[:3, :3], T[:3, 3], cfg.voxel_size_m
            P = np.array([[K[0, 0], 0, K[0, 2] + 0.5], [0, K[1, 1], K[1, 2] + 0.5], [0, 0, 1.0]])
            M = P @ (R.T * v)
            c = P @ (R.T @ ((self._lo + 0.5) * v - t))
            if col is None:
                color = np.zeros((0, 0, 0, 3), np.uint8)
                rgb = np.zeros((0, 0, 3), np.uint8)
            else:
                color = cpu_kernels.as_array(self._color)
                rgb = np.ascontiguousarray(col.numpy())
            n_proc, n_upd = cpu_kernels.fuse_blocks(
                cpu_kernels.as_array(self._tsdf),
                cpu_kernels.as_array(self._weight),
                color,
                rgb,
                clean,
                blocks,
                BLOCK_VOXELS,
                M,
                c,
                float(cfg.min_depth_m),
                float(cfg.truncation_m),
                float(cfg.max_weight),
            )
        self._frames += 1
        return IntegrationStats(int(n_proc), int(n_upd), bool(grew))

    def _candidate_blocks(self, tile_max, K, T, lo, hi, H, W) -> np.ndarray:
        """(nb, 3) int64 indices of the storage blocks (B = BLOCK_VOXELS) the frame may update."""
        cfg = self.config
        B = BLOCK_VOXELS
        v = cfg.voxel_size_m
        dims = np.asarray(self._tsdf.shape, dtype=np.int64)
        b_lo = np.maximum((lo - self._lo) // B, 0)
        b_hi = np.minimum(-((self._lo - hi) // B), -(-dims // B))
        if (b_hi <= b_lo).any():
            return np.zeros((0, 3), dtype=np.int64)
        # World centre of block 0 (the centre of its voxel centres); blocks step by B voxels.
        centre0 = (self._lo + B / 2) * v
        radius = (B - 1) / 2 * math.sqrt(3) * v * (1 + 1e-6) + 1e-4
        pyramid = tile_max_pyramid(tile_max)
        return select_blocks(
            b_lo,
            b_hi,
            centre0.astype(np.float64),
            float(B * v),
            radius,
            np.ascontiguousarray(T[:3, :3]),
            np.ascontiguousarray(T[:3, 3]),
            np.ascontiguousarray(K),
            H,
            W,
            float(cfg.min_depth_m),
            float(cfg.truncation_m),
            pyramid,
        )

    def _update_blocks(self, padded, tile_max, K, T, lo, hi, col, H, W) -> tuple[int, int]:
        """
        Project the voxel centres of the frame's candidate blocks and fuse them.

        Returns (voxels projected, voxels updated).
        """
        cfg = self.config
        dev = self.device
        B = BLOCK_VOXELS
        blocks = self._candidate_blocks(tile_max, K, T, lo, hi, H, W)
        if len(blocks) == 0:
            return 0, 0
        Hp, Wp = padded.shape
        v = cfg.voxel_size_m
        trunc = cfg.truncation_m
        dims = np.asarray(self._tsdf.shape, dtype=np.int64)
        X, Y, Z = (int(n) for n in dims)
        offs = _block_offsets()
        # Camera coordinates of voxel centres are affine in the local storage index l:
        #   p_cam = R^T ((lo + l + 0.5) v - t) = A l + b.
        R, t = T[:3, :3], T[:3, 3]
        A = R.T * v
        b = R.T @ ((self._lo + 0.5) * v - t)
        # Rows (fx x + (cx + 1.5) z, fy y + (cy + 1.5) z, z): row / z is the padded pixel
        # coordinate + 0.5, whose floor is the nearest pixel (pixel centres at integers).
        P = np.array([[K[0, 0], 0, K[0, 2] + 1.5], [0, K[1, 1], K[1, 2] + 1.5], [0, 0, 1.0]])
        M = P @ A  # (3, 3)
        c_block = (blocks * B) @ M.T + P @ b  # (nb, 3)
        c_off = offs @ M.T  # (B^3, 3)
        cam = (
            torch.from_numpy(np.ascontiguousarray(c_block.T, np.float32)).to(dev)[:, :, None]
            + torch.from_numpy(np.ascontiguousarray(c_off.T, np.float32)).to(dev)[:, None, :]
        )
        flat_block = ((blocks[:, 0] * B) * Y + blocks[:, 1] * B) * Z + blocks[:, 2] * B
        flat_off = (offs[:, 0] * Y + offs[:, 1]) * Z + offs[:, 2]
        cam = cam.view(3, -1)  # (3, N)
        # Storage runs of B voxels along z (one per block row) are gathered and written whole
        # when the storage divides into blocks (always, unless a fixed region does not).
        rows = not (dims % B).any()
        if rows:
            row_off = flat_off[::B] // B  # (B^2,) z-run index in a block
            index = (
                torch.from_numpy(flat_block // B).to(dev)[:, None]
                + torch.from_numpy(row_off).to(dev)[None, :]
            ).view(-1)  # (N / B,)
            n_proc = int(index.numel()) * B
        else:  # drop the block overhang beyond the storage
            index = (
                torch.from_numpy(flat_block).to(dev)[:, None]
                + torch.from_numpy(flat_off).to(dev)[None, :]
            ).view(-1)  # (N,)
            local = blocks[:, None, :] * B + offs[None, :, :]
            inside = torch.from_numpy((local < dims).all(axis=-1).reshape(-1)).to(dev)
            index, cam = index[inside], cam[:, inside]
            n_proc = int(index.numel())
        z = cam[2]
        uv = cam[:2]
        # Voxels with z <= min_depth are divided by 1e-30: their coordinate leaves the image (or
        # is exactly 0, the border) and reads -inf.
        uv.div_(torch.threshold(z, cfg.min_depth_m, 1e-30))
        qu, qv = uv[0], uv[1]
        qu.clamp_(0, Wp - 1)
        qv.clamp_(0, Hp - 1)
        uv.floor_()
        if Hp * Wp < 2**24:  # exact in float32
            pix = qu.add_(qv, alpha=Wp).long()
        else:
            pix = qv.long().mul_(Wp).add_(qu.long())
        sdf = padded.view(-1).index_select(0, pix).sub_(z)  # metres, -inf where invalid
        upd = sdf >= -trunc  # (N,) bool
        n_upd = int(upd.count_nonzero())
        if n_upd == 0:
            return n_proc, 0
        sdf.clamp_(-trunc, trunc)
        if rows:
            tsdf_st = self._tsdf.view(-1, B)
            weight_st = self._weight.view(-1, B)
        else:
            tsdf_st = self._tsdf.view(-1)
            weight_st = self._weight.view(-1)
        tsdf = tsdf_st.index_select(0, index).view(-1)
        weight = weight_st.index_select(0, index).view(-1)
        w1 = weight + 1
        if col is not None:
            flat = (index[:, None] * B + torch.arange(B, device=dev)).view(-1) if rows else index
            self._update_color(col, pix, flat, sdf, upd, w1, trunc)
        # Curless-Levoy running average, weight 1 per observation: t += (s - t) / (w + 1).
        updf = upd.to(torch.float32)
        tsdf.addcdiv_(sdf.sub_(tsdf).mul_(updf), w1)
        weight.add_(updf).clamp_max_(cfg.max_weight)
        shape = (-1, B) if rows else (-1,)
        tsdf_st.index_copy_(0, index, tsdf.view(shape))
        weight_st.index_copy_(0, index, weight.view(shape))
        return n_proc, n_upd

    def _update_color(self, col, pix, flat, sdf, upd, w1, trunc) -> None:
        """Running average of colour on updated voxels inside the truncation band."""
        Hp, Wp = self._depth_buf.shape
        H, W = col.shape[:2]
        cbuf = torch.zeros((Hp, Wp, 3), dtype=torch.float32, device=self.device)
        cbuf[1 : H + 1, 1 : W + 1] = col
        obs = cbuf.view(-1, 3)[pix]  # (N, 3)
        band = upd & (sdf < trunc)  # observed near the surface
        color_flat = self._color.view(-1, 3)
        curf = color_flat[flat].float()
        curf.add_((obs - curf).mul_((band / w1)[:, None]))
        color_flat[flat] = curf.round_().clamp_(0, 255).to(torch.uint8)

    # ------------------------------------------------------------------ queries
    def observed_grid(self, margin_voxels: int = 0) -> Grid | None:
        """Lattice-aligned bounding grid of the known voxels, grown by ``margin_voxels``."""
        if margin_voxels < 0:
            raise ValueError(f'margin_voxels must be >= 0, got {margin_voxels}')
        if self._weight.numel() == 0:
            return None
        known = self._weight > 0
        ranges = []
        for axis in range(3):
            other = tuple(a for a in range(3) if a != axis)
            idx = torch.nonzero(known.any(dim=other[1]).any(dim=other[0])).flatten()
            if idx.numel() == 0:
                return None
            ranges.append((int(idx[0]), int(idx[-1]) + 1))
        lo = np.array([r[0] for r in ranges]) + self._lo - margin_voxels
        hi = np.array([r[1] for r in ranges]) + self._lo + margin_voxels
        v = self.config.voxel_size_m
        return Grid(tuple(round(float(i * v), 10) for i in lo), v, tuple(int(k) for k in hi - lo))

    def _grid_box(self, grid: Grid) -> tuple[np.ndarray, np.ndarray]:
        if not isinstance(grid, Grid):
            raise ValueError(f'grid must be a Grid, got {type(grid).__name__}')
        v = self.config.voxel_size_m
        if not math.isclose(grid.voxel_size_m, v, rel_tol=1e-6):
            raise ValueError(f'grid voxel_size_m {grid.voxel_size_m} differs from the volume {v}')
        lo = np.array([_lattice_index(o, v, 'grid origin_m') for o in grid.origin_m])
        return lo, lo + np.asarray(grid.dims, dtype=np.int64)

    def _extract_tensors(self, grid: Grid):
        """(tsdf_m, weight, color or None) tensors on ``grid``; outside the block is zero."""
        lo, hi = self._grid_box(grid)
        dims = tuple(int(k) for k in hi - lo)
        tsdf = torch.zeros(dims, dtype=torch.float32, device=self.device)
        weight = torch.zeros(dims, dtype=torch.float32, device=self.device)
        color = (
            torch.zeros(dims + (3,), dtype=torch.uint8, device=self.device)
            if self._color is not None
            else None
        )
        a = np.maximum(lo, self._lo)
        b = np.minimum(hi, self._lo + np.asarray(self._tsdf.shape))
        if (b > a).all():
            src = tuple(
                slice(int(x - self._lo[i]), int(y - self._lo[i]))
                for i, (x, y) in enumerate(zip(a, b))
            )
            dst = tuple(
                slice(int(x - lo[i]), int(y - lo[i])) for i, (x, y) in enumerate(zip(a, b))
            )
            tsdf[dst] = self._tsdf[src]
            weight[dst] = self._weight[src]
            if color is not None:
                color[dst] = self._color[src]
        return tsdf, weight, color

    def extract(self, grid: Grid) -> VolumeCrop:
        """Dense copy on any lattice-aligned ``grid``; voxels outside the volume are unobserved."""
        tsdf, weight, color = self._extract_tensors(grid)
        tv = self.config.truncation_voxels
        known = weight > 0
        tsdf_vox = torch.where(known, tsdf / self.config.voxel_size_m, -tv).clamp_(-tv, tv)
        if color is None:
            color = torch.zeros(tuple(grid.dims) + (3,), dtype=torch.uint8)
        return VolumeCrop(
            grid,
            tsdf_vox.cpu().numpy(),
            weight.cpu().numpy(),
            known.cpu().numpy(),
            color.cpu().numpy(),
        )

    def extract_mesh(self, grid: Grid | None = None):
        """
        Surface mesh (world frame, metres) at the TSDF zero crossing, vertex colours if fused
        (``fusion.mesh.mesh_from_crop`` of ``extract(grid)``; default grid: the observed region
        plus one voxel). Marching cubes runs only between observed voxels and drops crossings
        between voxels whose TSDF differs by more than ``MESH_MAX_STEP_VOXELS``.
        """
        from revealnet_core.fusion.mesh import empty_mesh, mesh_from_crop

        if grid is None:
            grid = self.observed_grid(margin_voxels=1)
            if grid is None:
                return empty_mesh()
        return mesh_from_crop(self.extract(grid))

    # ------------------------------------------------------------------ files
    def save(self, path, keyframes: Keyframes | None = None) -> None:
        """Write the volume (and optional keyframes) to one ``.npz`` file (arrays only)."""
        arrays = {
            'magic': np.array(_FILE_MAGIC),
            'version': np.array(_FILE_VERSION, dtype=np.int64),
            'config_json': np.array(json.dumps(asdict(self.config))),
            'lo_index': self._lo.astype(np.int64),
            'frames_integrated': np.array(self._frames, dtype=np.int64),
            'tsdf_m': self._tsdf.cpu().numpy(),
            'weight': self._weight.cpu().numpy(),
            'has_color': np.array(self._color is not None),
            'color': (
                self._color.cpu().numpy()
                if self._color is not None
                else np.zeros((0, 0, 0, 3), np.uint8)
            ),
            'has_keyframes': np.array(keyframes is not None),
        }
        if keyframes is not None:
            arrays.update(
                {
                    'kf_images': keyframes.images,
                    'kf_depths_m': keyframes.depths_m,
                    'kf_K': keyframes.K,
                    'kf_T_world_cam': keyframes.T_world_cam,
                }
            )
        from revealnet_core.io.atomic import atomic_write

        with atomic_write(path) as f:  # whole or not at all: a kill never truncates the map
            np.savez_compressed(f, **arrays)

    @classmethod
    def load(
        cls, path, device: torch.device | str = 'cpu', config: TSDFConfig | None = None
    ) -> tuple['TSDFVolume', Keyframes | None]:
        """
        Read a file written by ``save``; ValueError naming the file if it is not one.

        With ``config`` (the caller's fusion settings) the file's arrays must fit its memory cap
        (checked from their headers, before unpacking), its voxel size and truncation must be
        the same (its data are in those units), and the volume then fuses with ``config``
        (depth range, weight and memory caps); without it, with the file's own settings.
        """
        from revealnet_core.fusion.volume_io import EXTRA_BYTES, read_volume_file

        max_bytes = None if config is None else int(config.max_memory_mb * 2**20) + EXTRA_BYTES
        fields = read_volume_file(path, max_bytes=max_bytes)
        try:
            saved = TSDFConfig(**fields['config'])
        except (TypeError, ValueError) as e:
            raise ValueError(f'{os.fspath(path)}: invalid TSDF config in file ({e})') from e
        if config is not None:
            for name in ('voxel_size_m', 'truncation_voxels'):
                mine, theirs = getattr(config, name), getattr(saved, name)
                if not math.isclose(mine, theirs, rel_tol=1e-6):
                    raise ValueError(
                        f'{os.fspath(path)}: the volume was fused with {name}={theirs}, this '
                        f'one is set to {mine}; use the same value or another file'
                    )
            saved = replace(
                config, bounds_min_m=saved.bounds_min_m, bounds_max_m=saved.bounds_max_m
            )
        vol = cls(saved, device=device)
        vol._lo = fields['lo_index']
        vol._tsdf = torch.from_numpy(fields['tsdf_m']).to(vol.device)
        vol._weight = torch.from_numpy(fields['weight']).to(vol.device)
        vol._color = (
            torch.from_numpy(fields['color']).to(vol.device)
            if fields['color'] is not None
            else None
        )
        vol._frames = fields['frames_integrated']
        return vol, fields['keyframes']
