"""numba compilation options shared by the fusion kernels."""

import numba


def njit(**options):
    """
    ``numba.njit`` (GIL released) that caches compiled code on disk where it can.

    numba refuses ``cache=True`` when no cache directory is writable (a read-only install
    without a writable home); the kernels then compile once per process instead.
    """

    def wrap(fn):
        try:
            return numba.njit(cache=True, nogil=True, **options)(fn)
        except RuntimeError:
            return numba.njit(nogil=True, **options)(fn)

    return wrap
