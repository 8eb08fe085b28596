"""
Files that appear whole or not at all.

:func:`atomic_write` writes into a temporary file in the target's folder, flushes and fsyncs
it, then renames it over the target (``os.replace`` is atomic on POSIX and Windows) and fsyncs
the folder. A writer killed at any point leaves either the previous file or the new one, never
a truncated file; an interrupted write leaves at most a hidden ``.<name>.<pid>.<n>.tmp`` beside
it, which the next write of the same target removes.

:func:`replaced_folder` does the same for a whole folder of results (``revealnet replay
--out``): the new folder is written beside the old one and swapped in when complete.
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


_AT_FDCWD = -100
_RENAME_EXCHANGE = 2


def _exchange(a: str, b: str) -> bool:
    """Swap two paths in one atomic step (Linux ``renameat2``); False where unsupported."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [
        ctypes.c_int,
        ctypes.c_char_p,
        ctypes.c_int,
        ctypes.c_char_p,
        ctypes.c_uint,
    ]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    return False  # e.g. EINVAL on a file system without exchange: fall back to two renames


def _sibling(path: str, tag: str) -> str:
    directory, name = os.path.split(path)
    return os.path.join(directory, f'.{name}.{tag}-{os.getpid()}-{next(_counter)}')


def _siblings(path: str, tag: str) -> list[str]:
    directory, name = os.path.split(path)
    return sorted(glob.glob(os.path.join(glob.escape(directory), f'.{glob.escape(name)}.{tag}-*')))


def recover_folder(path) -> None:
    """
    Undo what a writer of :func:`replaced_folder` killed mid-swap left behind: the previous
    folder is put back when ``path`` is missing, and unfinished ``.<name>.partial-*`` and
    ``.<name>.old-*`` siblings are removed.
    """
    import shutil

    path = os.path.abspath(os.fspath(path))
    olds = _siblings(path, 'old')
    if olds and not os.path.exists(path):
        os.rename(olds.pop(), path)  # killed between the two renames of the fallback swap
    for stale in _siblings(path, 'partial') + olds:
        shutil.rmtree(stale, ignore_errors=True)


@contextmanager
def replaced_folder(path):
    """
    ``with replaced_folder(out) as tmp: write(tmp)``: the files written into the new folder
    ``tmp`` (a hidden sibling of ``out``) replace the folder ``out`` as a whole when the block
    completes; until then, and if the block raises or the process is killed, ``out`` keeps the
    previous result. On Linux the swap is one atomic ``renameat2(RENAME_EXCHANGE)``; elsewhere
    two renames, and a writer killed between them is undone by the next :func:`recover_folder`.
    """
    import shutil

    path = os.path.abspath(os.fspath(path))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    recover_folder(path)
    tmp = _sibling(path, 'partial')
    os.mkdir(tmp)
    try:
        yield tmp
        for root, _, files in os.walk(tmp):
            for name in files:
                with open(os.path.join(root, name), 'rb') as f:
                    os.fsync(f.fileno())
            _fsync_dir(root)
        if not os.path.exists(path):
            os.rename(tmp, path)
        elif _exchange(tmp, path):
            shutil.rmtree(tmp, ignore_errors=True)  # tmp now holds the previous result
        else:
            old = _sibling(path, 'old')
            os.rename(path, old)
            os.rename(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _fsync_dir(os.path.dirname(path))
