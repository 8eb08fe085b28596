"""
Damaged volume files: ``TSDFVolume.load`` raises a ValueError naming the file, or loads exactly
what the file holds; never another exception, never a large allocation.

A small volume (colour and keyframes, or neither) is saved once. Byte-level damage (bit flips,
truncations, random bytes, zip header fields overwritten with random or huge values) must either
be refused or leave the volume identical to the saved one. Member-level damage (a member
replaced by an array of another dtype / shape / value, a ``.npy`` header declaring a huge shape,
NaN or out-of-range metadata, broken ``config_json``, missing, extra or pickled members) must be
refused or load to exactly the arrays written.
"""

import io
import json
import math
import os
import struct
import tempfile
import warnings
import zipfile

from fuzz_helpers import bounded_memory, examples, SCALE, write_volume_file
from hypothesis import event, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from revealnet_core.fusion import TSDFConfig, TSDFVolume

pytestmark = pytest.mark.timeout(60 * SCALE)  # a hang fails, it does not stall CI

HUGE = [0, 1, 2**16 - 1, 2**31 - 1, 2**32 - 1, 2**63 - 1, 2**64 - 1]
ODD_VALUES = [
    math.nan,
    math.inf,
    -math.inf,
    -1.0,
    0.0,
    1e-300,
    1e300,
    2**63,
    -(2**63),
    None,
    'x',
    [],
    [1.0, 2.0],
    {},
    True,
]


def _volume_file(folder: str, rich: bool) -> str:
    path = os.path.join(folder, f'{"rich" if rich else "plain"}.npz')
    return write_volume_file(path, rich, max_memory_mb=64.0)


class Saved:
    """A saved volume file: its bytes, its arrays and the zip fields worth damaging."""

    def __init__(self, path: str):
        with open(path, 'rb') as f:
            self.data = f.read()
        with np.load(path, allow_pickle=False) as z:
            self.arrays = {k: z[k] for k in z.files}
        self.fields = _zip_fields(self.data)


def _zip_fields(data: bytes) -> list[tuple[int, int]]:
    """``(offset, width)`` of the size, CRC, length and offset fields of a zip's headers."""
    fields = []
    layouts = {
        # local header: flags, method, crc, sizes, name and extra lengths
        b'PK\x03\x04': [(6, 2), (8, 2), (14, 4), (18, 4), (22, 4), (26, 2), (28, 2)],
        b'PK\x01\x02': [(8, 2), (10, 2), (16, 4), (20, 4), (24, 4), (28, 2), (30, 2), (42, 4)],
        b'PK\x05\x06': [(8, 2), (10, 2), (12, 4), (16, 4), (20, 2)],  # end of central dir
        b'PK\x06\x06': [(4, 8), (24, 8), (32, 8), (40, 8), (48, 8)],  # zip64 end
        b'PK\x06\x07': [(8, 8)],  # zip64 end locator
        b'PK\x07\x08': [(4, 4), (8, 8), (16, 8)],  # data descriptor (zip64)
    }
    for signature, layout in layouts.items():
        at = data.find(signature)
        while at >= 0:
            fields += [(at + offset, width) for offset, width in layout]
            at = data.find(signature, at + 1)
    at = data.find(b'\x01\x00')  # zip64 extra fields: id 1, then 8-byte sizes and offsets
    while at >= 0:
        fields += [(at + 2, 2), (at + 4, 8), (at + 12, 8), (at + 20, 8)]
        at = data.find(b'\x01\x00', at + 1)
    return [(o, w) for o, w in fields if o + w <= len(data)]


@pytest.fixture(scope='module')
def saved(tmp_path_factory):
    folder = str(tmp_path_factory.mktemp('volumes'))
    return {rich: Saved(_volume_file(folder, rich)) for rich in (False, True)}


def _load(path: str):
    """``TSDFVolume.load(path)`` or None after a ValueError naming the file."""
    try:
        with bounded_memory():
            return TSDFVolume.load(path)
    except ValueError as err:
        assert path in str(err), f'{err!r} does not name the file'
        event('ValueError')
        return None


def _assert_holds(loaded, arrays: dict) -> None:
    """The loaded volume and keyframes are exactly ``arrays`` (what the file holds)."""
    volume, keyframes = loaded
    config = json.loads(str(arrays['config_json']))
    for key in ('bounds_min_m', 'bounds_max_m'):
        if config[key] is not None:
            config[key] = tuple(config[key])
    assert volume.config == TSDFConfig(**config)
    assert volume.frames_integrated == int(arrays['frames_integrated'])
    np.testing.assert_array_equal(volume._lo, arrays['lo_index'])
    for name, tensor in (('tsdf_m', volume._tsdf), ('weight', volume._weight)):
        got = tensor.cpu().numpy()
        assert got.dtype == arrays[name].dtype and got.tobytes() == arrays[name].tobytes()
    if bool(arrays['has_color']):
        np.testing.assert_array_equal(volume._color.cpu().numpy(), arrays['color'])
    else:
        assert volume._color is None
    if bool(arrays['has_keyframes']):
        for field, key in (
            ('images', 'kf_images'),
            ('depths_m', 'kf_depths_m'),
            ('K', 'kf_K'),
            ('T_world_cam', 'kf_T_world_cam'),
        ):
            np.testing.assert_array_equal(getattr(keyframes, field), arrays[key])
    else:
        assert keyframes is None


def _bytes_damage(size: int, fields: list):
    flip = st.tuples(
        st.just('flip'), st.integers(0, size - 1), st.integers(0, 7).map(lambda b: 1 << b)
    )
    field = st.tuples(
        st.just('field'),
        st.sampled_from(fields),
        st.one_of(st.sampled_from(HUGE), st.integers(0, 2**64 - 1), st.integers(0, 4096)),
    )
    garbage = st.tuples(st.just('bytes'), st.integers(0, size - 1), st.binary(max_size=16))
    truncate = st.tuples(st.just('truncate'), st.integers(0, size - 1), st.none())
    return st.lists(st.one_of(flip, field, field, garbage, truncate), min_size=1, max_size=4)


def _damaged(data: bytes, steps) -> bytes:
    out = bytearray(data)
    for what, where, value in steps:
        if what == 'flip' and where < len(out):
            out[where] ^= value
        elif what == 'field':
            offset, width = where
            if offset + width <= len(out):
                out[offset : offset + width] = (value % 2 ** (8 * width)).to_bytes(width, 'little')
        elif what == 'bytes':
            out[where : where + len(value)] = value
        elif what == 'truncate':
            del out[where:]
    return bytes(out)


@settings(max_examples=examples(400))
@given(rich=st.booleans(), data=st.data())
def test_fuzz_volume_file_bytes(saved, rich, data):
    volume = saved[rich]
    steps = data.draw(_bytes_damage(len(volume.data), volume.fields))
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, 'volume.npz')
        with open(path, 'wb') as f:
            f.write(_damaged(volume.data, steps))
        loaded = _load(path)
    if loaded is not None:  # harmless damage (a timestamp, an unused field)
        event('loaded')
        _assert_holds(loaded, volume.arrays)


def _npy_with_header(shape, dtype, body: bytes) -> bytes:
    """A ``.npy`` member whose header declares ``shape`` whatever ``body`` holds."""
    header = repr({'descr': np.dtype(dtype).str, 'fortran_order': False, 'shape': tuple(shape)})
    header += ' ' * (-(len(header) + 11) % 64) + '\n'
    return b'\x93NUMPY\x01\x00' + struct.pack('<H', len(header)) + header.encode('latin1') + body


def _random_array(draw) -> np.ndarray:
    dtype = draw(
        st.sampled_from(['<f4', '<f8', '>f4', '<i8', '<u2', '|u1', '|b1', '<U3', '|S2', '<c8'])
    )
    shape = draw(st.lists(st.integers(0, 4), max_size=4))
    count = math.prod(shape)
    raw = draw(st.binary(min_size=count * np.dtype(dtype).itemsize, max_size=count * 16 + 16))
    array = np.frombuffer(raw[: count * np.dtype(dtype).itemsize], dtype).reshape(shape)
    return array.copy()


@st.composite
def member_damage(draw, arrays: dict):
    """``(members, raw)``: arrays to save (member name -> value) and raw ``.npy`` members."""
    members = dict(arrays)
    raw = {}
    names = sorted(arrays)
    for _ in range(draw(st.integers(1, 3))):
        what = draw(
            st.sampled_from(
                ['drop', 'extra', 'replace', 'value', 'config', 'huge header', 'pickle', 'text']
            )
        )
        name = draw(st.sampled_from(names))
        if what == 'drop':
            members.pop(name, None)
        elif what == 'extra':
            members[draw(st.sampled_from(['extra', 'kf_images', 'tsdf', 'x' * 40]))] = (
                _random_array(draw)
            )
        elif what == 'replace':
            members[name] = _random_array(draw)
        elif what == 'value':  # one element of an array set to an odd value of its dtype
            array = np.array(members.get(name, arrays[name]))
            if array.size and array.dtype.kind in 'fiub':
                value = draw(st.sampled_from([np.nan, np.inf, -np.inf, -1, 0, 1, 2, 1e30, -1e30]))
                with np.errstate(all='ignore'):
                    flat = array.reshape(-1)
                    flat[draw(st.integers(0, array.size - 1))] = np.array(value).astype(
                        array.dtype
                    )
            members[name] = array
        elif what == 'config':
            config = json.loads(str(arrays['config_json']))
            key = draw(st.sampled_from(sorted(config) + ['new_key']))
            if draw(st.integers(0, 4)) == 0:
                config.pop(key, None)
            else:
                config[key] = draw(st.sampled_from(ODD_VALUES))
            members['config_json'] = np.array(json.dumps(config))
        elif what == 'text':
            text = draw(
                st.sampled_from(['', '{', '[]', 'null', '"x"', '{"voxel_size_m": NaN}', '1e999'])
            )
            members['config_json'] = np.array(text)
        elif what == 'pickle':
            members[name] = np.array([1, 'a', None], dtype=object)
        else:
            array = np.asarray(members.get(name, arrays[name]))
            shape = draw(
                st.sampled_from(
                    [(10**6, 10**6, 10**6), (2**40,), (2**62,), (2**31, 2**31), (512, 512, 512)]
                    + [(10**5,) * array.ndim] * (array.ndim > 0)
                )
            )
            members.pop(name, None)
            raw[name] = _npy_with_header(shape, array.dtype, array.tobytes()[:64])
    return members, raw


def _write_members(path: str, members: dict, raw: dict) -> None:
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **members)  # pickles object arrays, as a foreign writer would
    with open(path, 'wb') as f:
        f.write(buffer.getvalue())
    if raw:
        with warnings.catch_warnings():  # a duplicate member name is damage too
            warnings.simplefilter('ignore', UserWarning)
            with zipfile.ZipFile(path, 'a', zipfile.ZIP_DEFLATED) as archive:
                for name, content in raw.items():
                    archive.writestr(f'{name}.npy', content)


@settings(max_examples=examples(400))
@given(rich=st.booleans(), data=st.data())
def test_fuzz_volume_file_members(saved, rich, data):
    arrays = saved[rich].arrays
    members, raw = data.draw(member_damage(arrays))
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, 'volume.npz')
        _write_members(path, members, raw)
        loaded = _load(path)
    if loaded is not None:
        event('loaded')
        assert not raw  # a huge declared shape is never loaded
        _assert_holds(loaded, members)


def test_saved_volumes_load_identical(saved, tmp_path):
    for rich, volume in saved.items():
        path = str(tmp_path / f'{rich}.npz')
        with open(path, 'wb') as f:
            f.write(volume.data)
        _assert_holds(TSDFVolume.load(path), volume.arrays)


def _first_member_data(data: bytes) -> int:
    """Offset of the first member's compressed data (after its local header)."""
    name_length, extra_length = struct.unpack_from('<HH', data, 26)
    return 30 + name_length + extra_length


def _central_entry(data: bytes) -> int:
    return data.find(b'PK\x01\x02')


def _set(data: bytes, offset: int, raw: bytes) -> bytes:
    return data[:offset] + raw + data[offset + len(raw) :]


# Bugs the fuzz tests found (each escaped read_volume_file as another exception type, or with a
# message that did not name the file, or allocated before refusing).
BYTE_REGRESSIONS = {
    'zlib.error: a deflate block of the reserved type': lambda d: _set(
        d, _first_member_data(d), b'\x07'
    ),
    'NotImplementedError: an unknown compression method': lambda d: _set(
        d, _central_entry(d) + 10, struct.pack('<H', 99)
    ),
    'RuntimeError: the encrypted flag': lambda d: _set(
        d, _central_entry(d) + 8, bytes([d[_central_entry(d) + 8] | 1])
    ),
}


@pytest.mark.parametrize('damage', BYTE_REGRESSIONS)
def test_regression_zip_damage_is_a_value_error(saved, tmp_path, damage):
    path = str(tmp_path / 'volume.npz')
    with open(path, 'wb') as f:
        f.write(BYTE_REGRESSIONS[damage](saved[False].data))
    with pytest.raises(ValueError, match='volume.npz: not a valid TSDF volume file'):
        TSDFVolume.load(path)


def _config_with(arrays, **changes):
    config = dict(json.loads(str(arrays['config_json'])), **changes)
    return np.array(json.dumps(config))


MEMBER_REGRESSIONS = {
    'ambiguous truth value of an empty has_color': lambda a: {'has_color': np.zeros(0, bool)},
    'TypeError: a version of two elements': lambda a: {'version': np.array([1, 1])},
    'a version given as text': lambda a: {'version': np.array('1')},
    'TypeError: bounds that are not a sequence': lambda a: {
        'config_json': _config_with(a, bounds_min_m=5, bounds_max_m=6)
    },
    'OverflowError: an infinite max_memory_mb': lambda a: {
        'config_json': _config_with(a, max_memory_mb=math.inf)
    },
    'IndexError: 0-d keyframe images': lambda a: {
        'has_keyframes': np.array(True),
        'kf_images': np.array(1, np.uint8),
        'kf_depths_m': np.zeros(0, np.float32),
        'kf_K': np.zeros((0, 3, 3), np.float32),
        'kf_T_world_cam': np.zeros((0, 4, 4)),
    },
}


@pytest.mark.parametrize('damage', MEMBER_REGRESSIONS)
def test_regression_bad_members_are_a_value_error(saved, tmp_path, damage):
    arrays = saved[False].arrays
    path = str(tmp_path / 'volume.npz')
    _write_members(path, dict(arrays, **MEMBER_REGRESSIONS[damage](arrays)), {})
    with pytest.raises(ValueError, match='volume.npz: not a valid TSDF volume file'):
        TSDFVolume.load(path)


def test_regression_a_header_larger_than_its_member_is_refused_unallocated(saved, tmp_path):
    """A 477 MB header within the file's own cap was allocated before the short data failed."""
    path = str(tmp_path / 'volume.npz')
    extra = _npy_with_header((500, 500, 500), np.float32, b'\x00' * 64)
    _write_members(path, saved[False].arrays, {'extra': extra})
    with bounded_memory(), pytest.raises(ValueError, match='volume.npz: .*declares'):
        TSDFVolume.load(path)


def _npy_with_text(text: str) -> bytes:
    """A version 1.0 ``.npy`` member whose header is ``text``."""
    text += ' ' * (-(len(text) + 11) % 64) + '\n'
    return b'\x93NUMPY\x01\x00' + struct.pack('<H', len(text)) + text.encode('latin1')


@pytest.mark.parametrize(
    'header',
    [
        "{'descr': '<f4', 'fortran_order': False, 'shape': (1,",  # tokenize.TokenError
        '1\n  2\n 3',  # IndentationError
    ],
)
def test_regression_unparsable_npy_header_is_a_value_error(saved, tmp_path, header):
    """numpy's parser of old (Python 2) headers raised these for a damaged header."""
    path = str(tmp_path / 'volume.npz')
    _write_members(path, saved[False].arrays, {'extra': _npy_with_text(header)})
    with pytest.raises(ValueError, match='volume.npz: .*unreadable header'):
        TSDFVolume.load(path)
