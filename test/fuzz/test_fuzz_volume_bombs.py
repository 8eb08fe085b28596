"""
Volume files whose members unpack to far more than the file holds ("zip bombs").

A member of zeros compresses about a thousandfold, so a file of a few MB can declare arrays of
GiBs, within the cap that a file's own ``max_memory_mb`` (4096 by default) sets. Such a file with
shapes, dtypes or flags that do not fit each other (or the config) must be refused, naming the
file, from the members' headers alone: nothing is decompressed beyond the headers and the small
scalars. The files are written member by member from precompressed blocks of zeros, so that the
test needs neither the memory nor the time of the arrays it declares.
"""

import functools
import io
import json
import os
import struct
import subprocess
import sys
import tempfile
import zlib

from fuzz_helpers import bounded_memory, examples, write_volume_file
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from revealnet_core.fusion import TSDFConfig, TSDFVolume

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
GIB = 2**30
ZERO_CHUNK_BYTES = 16 * 2**20
# Peak RSS growth allowed while refusing the file of two 1 GiB members.
MAX_RSS_GROWTH_BYTES = 300 * 2**20


# ----------------------------------------------------------------------------- writing the files
def _deflate_blocks(data: bytes) -> bytes:
    """
    Raw deflate blocks of ``data``, none final, referring to nothing before them, so that they
    can be put anywhere in a stream (a full flush ends them on a byte boundary).
    """
    compressor = zlib.compressobj(9, zlib.DEFLATED, -15)
    return compressor.compress(data) + compressor.flush(zlib.Z_FULL_FLUSH)


_FINAL_EMPTY_BLOCK = b'\x03\x00'  # a final, empty fixed-Huffman block: the end of a stream


@functools.cache
def _zero_chunk() -> tuple[bytes, int]:
    """``(deflate blocks, crc32)`` of ``ZERO_CHUNK_BYTES`` zeros."""
    zeros = bytes(ZERO_CHUNK_BYTES)
    return _deflate_blocks(zeros), zlib.crc32(zeros)


def _npy_header(shape: tuple[int, ...], dtype) -> bytes:
    """A version 1.0 ``.npy`` header of an array of ``shape`` and ``dtype``."""
    text = repr({'descr': np.dtype(dtype).str, 'fortran_order': False, 'shape': tuple(shape)})
    text += ' ' * (-(len(text) + 11) % 64) + '\n'
    return b'\x93NUMPY\x01\x00' + struct.pack('<H', len(text)) + text.encode('latin1')


def _zeros_member(shape: tuple[int, ...], dtype) -> tuple[bytes, int, int]:
    """``(deflated data, crc32, size)`` of a ``.npy`` member of zeros (built in kilobytes)."""
    header = _npy_header(shape, dtype)
    nbytes = int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
    chunk_data, _ = _zero_chunk()
    chunks, rest = divmod(nbytes, ZERO_CHUNK_BYTES)
    crc = zlib.crc32(header)
    zeros = bytes(ZERO_CHUNK_BYTES)
    for _ in range(chunks):  # crc32 has no combine in Python: about 0.3 s per GiB
        crc = zlib.crc32(zeros, crc)
    crc = zlib.crc32(bytes(rest), crc)
    data = (
        _deflate_blocks(header)
        + chunk_data * chunks
        + _deflate_blocks(bytes(rest))
        + _FINAL_EMPTY_BLOCK
    )
    return data, crc, len(header) + nbytes


def _array_member(array: np.ndarray) -> tuple[bytes, int, int]:
    """``(deflated data, crc32, size)`` of the ``.npy`` member of ``array``."""
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, np.asanyarray(array), allow_pickle=False)
    raw = buffer.getvalue()
    return _deflate_blocks(raw) + _FINAL_EMPTY_BLOCK, zlib.crc32(raw), len(raw)


def _write_zip(path: str, members: dict[str, tuple[bytes, int, int]]) -> None:
    """A zip of deflated members ``{name: (data, crc32, size)}`` (sizes below 4 GiB)."""
    dos_date = (1 << 5) | 1  # 1980-01-01
    central = b''
    with open(path, 'wb') as f:
        for name, (data, crc, size) in members.items():
            encoded = name.encode('ascii')
            offset = f.tell()
            f.write(
                struct.pack(
                    '<4sHHHHHIIIHH',
                    *(b'PK\x03\x04', 20, 0, 8, 0, dos_date, crc, len(data), size, len(encoded), 0),
                )
            )
            f.write(encoded + data)
            central += (
                struct.pack(
                    '<4sHHHHHHIIIHHHHHII',
                    *(b'PK\x01\x02', 20, 20, 0, 8, 0, dos_date, crc, len(data), size),
                    *(len(encoded), 0, 0, 0, 0, 0, offset),
                )
                + encoded
            )
        start = f.tell()
        f.write(central)
        count = len(members)
        f.write(
            struct.pack('<4sHHHHIIH', b'PK\x05\x06', 0, 0, count, count, len(central), start, 0)
        )


def _bomb(path: str, arrays: dict, zeros: dict, **changes) -> str:
    """
    Write ``arrays`` (a saved volume's members) with ``changes`` (name -> array, or None to
    drop the member) and ``zeros`` (name -> ``(shape, dtype)``: members of zeros, deflated).
    """
    members = {}
    for name, array in dict(arrays, **changes).items():
        if name not in zeros and array is not None:
            members[f'{name}.npy'] = _array_member(array)
    for name, (shape, dtype) in zeros.items():
        members[f'{name}.npy'] = _zeros_member(shape, dtype)
    _write_zip(path, members)
    return path


@pytest.fixture(scope='module')
def saved(tmp_path_factory):
    """``{rich: arrays}`` of a small saved volume with the default config (4096 MiB cap)."""
    folder = tmp_path_factory.mktemp('volumes')
    out = {}
    for rich in (False, True):
        path = write_volume_file(str(folder / f'{rich}.npz'), rich, TSDFConfig().max_memory_mb)
        with np.load(path, allow_pickle=False) as z:
            out[rich] = {k: z[k] for k in z.files}
    return out


def test_the_writer_writes_what_numpy_reads(saved, tmp_path):
    """numpy reads the hand-made zips: a member of zeros (chunks, a rest), the others as saved."""
    zeros = {'tsdf_m': ((3, 40, 2**17), np.float32)}  # 3.75 chunks of 16 MiB
    path = _bomb(str(tmp_path / 'volume.npz'), saved[True], zeros)
    with np.load(path, allow_pickle=False) as z:
        assert sorted(z.files) == sorted(saved[True])
        tsdf = z['tsdf_m']
        assert tsdf.shape == (3, 40, 2**17) and not tsdf.any()
        np.testing.assert_array_equal(z['color'], saved[True]['color'])
    same = _bomb(str(tmp_path / 'same.npz'), saved[True], {})
    assert TSDFVolume.load(same)[0].frames_integrated == 1


# ----------------------------------------------------------------------------- the file
# Measures the peak RSS growth of one read in a fresh interpreter (after the imports).
RSS_SCRIPT = r"""
import json, resource, sys
from revealnet_core.fusion.volume_io import read_volume_file
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
try:
    read_volume_file(sys.argv[1])
    error = None
except ValueError as e:
    error = str(e)
growth = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) * 1024
print(json.dumps({'growth_bytes': growth, 'error': error}))
"""


def test_two_gib_members_that_do_not_fit_the_file_are_refused_unpacked(saved, tmp_path):
    """Volume arrays of 1 GiB each, a colour grid of another shape: 2 MB, refused in < 300 MB."""
    volume = ((1024, 1024, 256), np.float32)
    path = _bomb(str(tmp_path / 'volume.npz'), saved[True], {'tsdf_m': volume, 'weight': volume})
    assert os.path.getsize(path) < 3 * 2**20
    result = subprocess.run(
        [sys.executable, '-c', RSS_SCRIPT, path],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report['error'] is not None and path in report['error'], report
    assert 'color' in report['error'], report
    assert report['growth_bytes'] < MAX_RSS_GROWTH_BYTES, report


# ----------------------------------------------------------------------------- variants
def _config_with(arrays: dict, **changes) -> np.ndarray:
    return np.array(json.dumps(dict(json.loads(str(arrays['config_json'])), **changes)))


QUARTER = ((512, 512, 256), np.float32)  # 256 MiB
# name -> (rich base, members of zeros, other changes, words of the error)
VARIANTS = {
    'weight of another shape than tsdf_m': (
        False,
        {'tsdf_m': QUARTER, 'weight': ((256, 512, 512), np.float32)},
        {},
        'must be one',
    ),
    'a float64 volume': (
        False,
        {'tsdf_m': ((512, 512, 128), np.float64), 'weight': ((512, 512, 128), np.float64)},
        {},
        'float32',
    ),
    'a 2-d volume': (
        False,
        {'tsdf_m': ((8192, 8192), np.float32), 'weight': ((8192, 8192), np.float32)},
        {},
        'must be one',
    ),
    'colour of another shape than the volume': (
        True,
        {'color': ((512, 512, 256, 3), np.uint8)},
        {},
        'color',
    ),
    'colour while has_color is false': (
        False,
        {'color': ((512, 512, 256, 3), np.uint8)},
        {},
        'has_color',
    ),
    'keyframe depths of another count than the images': (
        True,
        {
            'kf_images': ((16, 2048, 2048, 3), np.uint8),
            'kf_depths_m': ((15, 2048, 2048), np.float32),
        },
        {},
        'depths_m',
    ),
    'keyframes while has_keyframes is false': (
        False,
        {
            'kf_images': ((16, 2048, 2048, 3), np.uint8),
            'kf_depths_m': ((16, 2048, 2048), np.float32),
        },
        {},
        'has_keyframes',
    ),
    'a volume larger than the config bounds': (
        False,
        {'tsdf_m': QUARTER, 'weight': QUARTER},
        {'bounds': ([-1.0, -1.0, -1.0], [2.0, 2.0, 2.0])},
        'bounds',
    ),
    'scalars that are arrays': (
        False,
        {'version': ((2**25,), np.int64), 'frames_integrated': ((2**25,), np.int64)},
        {},
        'scalar',
    ),
    'a scalar string of 256 MiB': (False, {'magic': ((), f'<U{2**26}')}, {}, 'magic'),
    'lo_index of 2**25 elements': (False, {'lo_index': ((2**25,), np.int64)}, {}, 'lo_index'),
    'an unknown member': (False, {'extra': ((2**26,), np.float32)}, {}, 'extra'),
}


@pytest.mark.parametrize('variant', VARIANTS)
def test_members_that_do_not_fit_each_other_are_refused_unpacked(saved, tmp_path, variant):
    rich, zeros, changes, words = VARIANTS[variant]
    arrays = saved[rich]
    if 'bounds' in changes:
        low, high = changes.pop('bounds')
        changes['config_json'] = _config_with(arrays, bounds_min_m=low, bounds_max_m=high)
    path = _bomb(str(tmp_path / 'volume.npz'), arrays, zeros, **changes)
    assert os.path.getsize(path) < 2**20
    with bounded_memory(), pytest.raises(ValueError) as refused:
        TSDFVolume.load(path)
    message = str(refused.value)
    assert message.startswith(f'{path}: not a valid TSDF volume file'), message
    assert words in message, message


# ----------------------------------------------------------------------------- fuzzing
DTYPES = ['<f4', '<f8', '|u1', '<i8', '|b1', '<i4']


@st.composite
def big_member(draw):
    """``(name, shape, dtype)``: one member of 64 to 256 MiB of zeros, of any shape and dtype."""
    name = draw(
        st.sampled_from(
            [
                'magic',
                'version',
                'config_json',
                'lo_index',
                'frames_integrated',
                'tsdf_m',
                'weight',
                'has_color',
                'color',
                'has_keyframes',
                'kf_images',
                'kf_depths_m',
                'kf_K',
                'kf_T_world_cam',
                'extra',
            ]
        )
    )
    ndim = draw(st.integers(0, 4))
    log_bytes = draw(st.integers(26, 28))
    if ndim == 0:
        return name, (), f'<U{2**log_bytes // 4}'
    dtype = np.dtype(draw(st.sampled_from(DTYPES)))
    log_count = log_bytes - int(np.log2(dtype.itemsize))
    cuts = sorted(draw(st.lists(st.integers(0, log_count), min_size=ndim - 1, max_size=ndim - 1)))
    bounds = [0, *cuts, log_count]
    return name, tuple(2 ** (b - a) for a, b in zip(bounds, bounds[1:])), dtype.str


@settings(max_examples=examples(30))
@given(rich=st.booleans(), member=big_member())
def test_fuzz_one_huge_member_is_refused_unpacked(saved, rich, member):
    """Any one member of a volume file replaced by 64 to 256 MiB of zeros never fits the rest."""
    name, shape, dtype = member
    with tempfile.TemporaryDirectory() as tmp:
        path = _bomb(os.path.join(tmp, 'volume.npz'), saved[rich], {name: (shape, dtype)})
        with bounded_memory(), pytest.raises(ValueError) as refused:
            TSDFVolume.load(path)
    assert str(refused.value).startswith(f'{path}: '), refused.value
