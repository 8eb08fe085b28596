"""
Files that appear whole or not at all.

:func:`atomic_write` writes into a temporary file in the target's folder, flushes and fsyncs
it, then renames it over the target (``os.replace`` is atomic on POSIX and Windows) and fsyncs
the folder. A writer killed at any point leaves either the previous file or the new one, never
a truncated file; an interrupted write leaves at most a hidden ``.<name>.<pid>.<n>.tmp`` beside
it, which the next write of the same target removes.
"""

from contextlib import contextmanager
import glob
import itertools
import os

_counter = itertools.count()


def _fsync_dir(directory: str) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # e.g. Windows: folders cannot be opened; the rename is still atomic
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextmanager
def atomic_write(path, mode: str = 'wb'):
    """
    ``with atomic_write(path) as f: ...``: ``f`` is a file object ('wb' or 'w') whose content
    replaces ``path`` only when the block completes; on an exception ``path`` is untouched.
    """
    if mode not in ('wb', 'w'):
        raise ValueError(f"mode must be 'wb' or 'w', got {mode!r}")
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    name = os.path.basename(path)
    for stale in glob.glob(os.path.join(glob.escape(directory), f'.{glob.escape(name)}.*.tmp')):
        try:
            os.remove(stale)  # left by a writer that was killed
        except OSError:
            pass
    tmp = os.path.join(directory, f'.{name}.{os.getpid()}.{next(_counter)}.tmp')
    try:
        with open(tmp, mode.replace('w', 'x')) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.remove(tmp)
        except OSError:
            pass
        raise
    _fsync_dir(directory)
