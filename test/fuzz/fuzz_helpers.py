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
