"""Shared pieces of the fuzz tests: example counts and a guard against huge allocations."""

import contextlib
import os
import tracemalloc

# FUZZ_SCALE=10 multiplies every test's example count (see conftest.py).
SCALE = max(1, int(os.environ.get('FUZZ_SCALE', '1')))
# Any one read of a fuzzed input may allocate at most this much (the inputs are kilobytes).
MAX_ALLOC_BYTES = 64 * 2**20


def examples(n: int) -> int:
    """The example count of a test that draws ``n`` in the default run."""
    return n * SCALE


@contextlib.contextmanager
def bounded_memory(limit: int = MAX_ALLOC_BYTES):
    """
    Fail when the block's peak traced allocation (Python objects and numpy arrays) passes
    ``limit``: a size read from damaged data must not turn into an allocation request.
    """
    started = not tracemalloc.is_tracing()
    if started:
        tracemalloc.start()
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    try:
        yield
    finally:
        peak = tracemalloc.get_traced_memory()[1] - base
        if started:
            tracemalloc.stop()
    assert peak <= limit, f'allocated {peak / 2**20:.1f} MB, above {limit / 2**20:.0f} MB'


def write_volume_file(path: str, rich: bool, max_memory_mb: float) -> str:
    """
    Save a small seeded TSDF volume (one 20 x 16 depth frame, 0.1 m voxels) to ``path``: with
    ``rich`` also colour and one keyframe. Returns ``path``.
    """
    import numpy as np

    from revealnet_core.fusion import TSDFConfig, TSDFVolume
    from revealnet_core.objects import Keyframes

    K = np.array([[14.0, 0, 9.5], [0, 14.0, 7.5], [0, 0, 1.0]])
    volume = TSDFVolume(TSDFConfig(voxel_size_m=0.1, max_memory_mb=max_memory_mb))
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.6, 1.2, (16, 20)).astype(np.float32)
    color = rng.integers(0, 256, (16, 20, 3), dtype=np.uint8) if rich else None
    volume.integrate(depth, K, np.eye(4), color=color)
    keyframes = None
    if rich:
        keyframes = Keyframes(
            rng.integers(0, 256, (1, 4, 5, 3), dtype=np.uint8),
            rng.random((1, 4, 5)).astype(np.float32),
            K[None].astype(np.float32),
            np.eye(4)[None],
        )
    volume.save(path, keyframes=keyframes)
    return path
