"""The pure TF buffer: chains, interpolation, extrapolation, refusals, memory, time jumps."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from revealnet_core.geometry.tf_buffer import (
    LOOKUP_CAUSES,
    NOTICE_CAUSES,
    SET_CAUSES,
    TFBuffer,
    TFBufferConfig,
    TFCapacityError,
    TFError,
    TFExtrapolationError,
    TFInvalidError,
    TFLookupError,
    TFLoopError,
)
from revealnet_core.geometry.transforms import pose_matrix
from revealnet_core.settings import flat_settings

S = 1_000_000_000  # ns per second
OPTICAL_Q = (-0.5, 0.5, -0.5, 0.5)  # camera_link (x forward, z up) -> optical (z forward, y down)


def _q(axis, angle):
    """Quaternion (x, y, z, w) of a rotation by ``angle`` about ``axis``."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return tuple(np.r_[np.sin(angle / 2) * axis, np.cos(angle / 2)])


def _T(t, q):
    """Hand-built (4, 4) from a translation and a quaternion (via scipy, independent code)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q).as_matrix()
    T[:3, 3] = t
    return T


def _angle(T):
    """Rotation angle of a (4, 4) about any axis (rad)."""
    return np.linalg.norm(Rotation.from_matrix(T[:3, :3]).as_rotvec())


def _robot(buffer, stamps=(1 * S, 2 * S)):
    """map -> odom -> base_link (dynamic) -> camera_link -> camera_color_optical_frame (static)."""
    values = {}
    for k, stamp in enumerate(stamps):
        m_o = ((1.0 + k, 2.0, 0.0), _q([0, 0, 1], 0.3 + 0.1 * k))
        o_b = ((0.5 * k, -1.0, 0.0), _q([0, 0, 1], -0.2 + 0.4 * k))
        buffer.set_transform('map', 'odom', stamp, *m_o)
        buffer.set_transform('odom', 'base_link', stamp, *o_b)
        values[stamp] = (m_o, o_b)
    b_c = ((0.2, 0.0, 0.8), _q([0, 1, 0], 0.25))
    c_o = ((0.0, 0.03, 0.0), OPTICAL_Q)
    buffer.set_transform('base_link', 'camera_link', 0, *b_c, static=True)
    buffer.set_transform('camera_link', 'camera_color_optical_frame', 0, *c_o, static=True)
    return values, b_c, c_o


def test_chain_matches_the_hand_product_both_ways():
    buffer = TFBuffer()
    values, b_c, c_o = _robot(buffer)
    m_o, o_b = values[2 * S]
    expected = _T(*m_o) @ _T(*o_b) @ _T(*b_c) @ _T(*c_o)
    T = buffer.lookup('map', 'camera_color_optical_frame', 2 * S)
    assert T.shape == (4, 4) and T.dtype == np.float64
    np.testing.assert_allclose(T, expected, atol=1e-12)
    np.testing.assert_allclose(
        buffer.lookup('camera_color_optical_frame', 'map', 2 * S),
        np.linalg.inv(expected),
        atol=1e-12,
    )
    # a point in front of the optical frame (z forward) lands where the product puts it
    p = np.array([0.1, -0.2, 2.0, 1.0])
    np.testing.assert_allclose(T @ p, expected @ p, atol=1e-12)
    # a middle part of the chain, and the same frame
    np.testing.assert_allclose(
        buffer.lookup('odom', 'camera_link', 2 * S), _T(*o_b) @ _T(*b_c), atol=1e-12
    )
    np.testing.assert_allclose(buffer.lookup('odom', 'odom', 2 * S), np.eye(4))


def test_siblings_and_cousins_go_through_the_common_ancestor():
    buffer = TFBuffer()
    _, b_c, c_o = _robot(buffer)
    b_i = ((-0.1, 0.05, 0.3), _q([1, 0, 0], 0.4))
    i_g = ((0.0, 0.0, 0.01), _q([1, 1, 0], -0.7))
    buffer.set_transform('base_link', 'imu_link', 0, *b_i, static=True)
    buffer.set_transform('imu_link', 'gyro', 0, *i_g, static=True)
    np.testing.assert_allclose(
        buffer.lookup('camera_link', 'imu_link', 0),
        np.linalg.inv(_T(*b_c)) @ _T(*b_i),
        atol=1e-12,
    )
    np.testing.assert_allclose(
        buffer.lookup('camera_color_optical_frame', 'gyro', 0),
        np.linalg.inv(_T(*b_c) @ _T(*c_o)) @ _T(*b_i) @ _T(*i_g),
        atol=1e-12,
    )


def test_matrices_agree_with_pose_matrix():
    rng = np.random.default_rng(0)
    buffer = TFBuffer()
    for k in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        t = rng.normal(size=3)
        buffer.set_transform('a', f'f{k}', 0, t, q, static=True)
        np.testing.assert_allclose(
            buffer.lookup('a', f'f{k}', 0), pose_matrix(t, q).numpy(), atol=1e-12
        )


def test_interpolation_midpoint_is_exact():
    buffer = TFBuffer()
    buffer.set_transform('odom', 'base', 1 * S, (0, 0, 0), _q([0, 0, 1], 0.2))
    buffer.set_transform('odom', 'base', 3 * S, (2.0, -4.0, 1.0), _q([0, 0, 1], 1.2))
    T = buffer.lookup('odom', 'base', 2 * S)
    np.testing.assert_allclose(T[:3, 3], [1.0, -2.0, 0.5], atol=1e-12)
    assert abs(_angle(T) - 0.7) < 1e-9
    np.testing.assert_allclose(
        T[:3, :3], Rotation.from_rotvec([0, 0, 0.7]).as_matrix(), atol=1e-12
    )
    # a quarter of the way, against scipy's Slerp, on a general axis
    q0, q1 = _q([1, 2, 3], 0.1), _q([-1, 0.5, 2], 2.0)
    buffer.set_transform('odom', 'arm', 1 * S, (0, 0, 0), q0)
    buffer.set_transform('odom', 'arm', 5 * S, (4, 0, 0), q1)
    T = buffer.lookup('odom', 'arm', 2 * S)
    expected = Slerp([0, 1], Rotation.from_quat([q0, q1]))([0.25]).as_matrix()[0]
    np.testing.assert_allclose(T[:3, :3], expected, atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [1, 0, 0], atol=1e-12)


def test_slerp_takes_the_short_way_and_small_angles():
    buffer = TFBuffer()
    buffer.set_transform('a', 'b', 1 * S, (0, 0, 0), _q([0, 0, 1], 0.1))
    buffer.set_transform('a', 'b', 2 * S, (0, 0, 0), -np.asarray(_q([0, 0, 1], 0.3)))  # -q = q
    assert abs(_angle(buffer.lookup('a', 'b', 1_500_000_000)) - 0.2) < 1e-9
    buffer.set_transform('a', 'c', 1 * S, (0, 0, 0), _q([0, 1, 0], 1e-7))
    buffer.set_transform('a', 'c', 2 * S, (0, 0, 0), _q([0, 1, 0], 3e-7))
    assert abs(_angle(buffer.lookup('a', 'c', 1_500_000_000)) - 2e-7) < 1e-15


def test_static_edges_hold_at_any_time():
    buffer = TFBuffer()
    buffer.set_transform('base', 'cam', 123 * S, (1, 2, 3), OPTICAL_Q, static=True)
    expected = _T((1, 2, 3), OPTICAL_Q)
    for stamp in (0, 1, 123 * S, 10**18):
        np.testing.assert_allclose(buffer.lookup('base', 'cam', stamp), expected, atol=1e-12)
    assert buffer.latest_common_time('base', 'cam') == 0
    # republishing a static edge replaces it
    assert buffer.set_transform('base', 'cam', 0, (0, 0, 1), (0, 0, 0, 1), static=True) is None
    np.testing.assert_allclose(buffer.lookup('base', 'cam', 5)[:3, 3], [0, 0, 1])


def test_extrapolation_tolerance_boundaries():
    buffer = TFBuffer(TFBufferConfig(extrapolation_tolerance_s=0.05))
    buffer.set_transform('odom', 'base', 1 * S, (1, 0, 0), (0, 0, 0, 1))
    buffer.set_transform('odom', 'base', 2 * S, (2, 0, 0), (0, 0, 0, 1))
    tol = 50_000_000
    # inside the tolerance the nearest value is held
    assert buffer.lookup('odom', 'base', 2 * S + tol)[0, 3] == 2.0
    assert buffer.lookup('odom', 'base', 1 * S - tol)[0, 3] == 1.0
    with pytest.raises(TFExtrapolationError) as after:
        buffer.lookup('odom', 'base', 2 * S + tol + 1)
    assert after.value.cause == 'extrapolation'
    assert (after.value.parent, after.value.child) == ('odom', 'base')
    assert after.value.by_s == pytest.approx(0.05, abs=1e-8)
    assert 'after the newest' in str(after.value) and "'odom' -> 'base'" in str(after.value)
    with pytest.raises(TFExtrapolationError, match='before the oldest') as before:
        buffer.lookup('base', 'odom', 1 * S - 300_000_000)
    assert before.value.by_s == pytest.approx(0.3)
    assert not buffer.can_transform('odom', 'base', 3 * S)
    assert buffer.lookup_or_none('odom', 'base', 3 * S) is None
    assert buffer.can_transform('odom', 'base', 1 * S)
    # zero tolerance: only the cached range
    strict = TFBuffer(TFBufferConfig(extrapolation_tolerance_s=0.0))
    strict.set_transform('odom', 'base', 1 * S, (1, 0, 0), (0, 0, 0, 1))
    assert strict.can_transform('odom', 'base', 1 * S)
    assert not strict.can_transform('odom', 'base', 1 * S + 1)


def test_extrapolation_names_the_edge_deep_in_the_chain():
    buffer = TFBuffer()
    _robot(buffer)
    buffer.set_transform('odom', 'base_link', 3 * S, (0, 0, 0), (0, 0, 0, 1))  # map->odom to 2 s
    with pytest.raises(TFExtrapolationError) as err:
        buffer.lookup('map', 'camera_color_optical_frame', 3 * S)
    assert (err.value.parent, err.value.child) == ('map', 'odom')


def test_stamp_zero_is_the_latest_common_time():
    buffer = TFBuffer()
    _robot(buffer)
    buffer.set_transform('odom', 'base_link', 2_500_000_000, (0, 0, 0), (0, 0, 0, 1))
    assert buffer.latest_common_time('map', 'camera_color_optical_frame') == 2 * S
    assert buffer.latest_common_time('odom', 'camera_color_optical_frame') == 2_500_000_000
    np.testing.assert_array_equal(
        buffer.lookup('map', 'camera_color_optical_frame', 0),
        buffer.lookup('map', 'camera_color_optical_frame', 2 * S),
    )
    assert buffer.latest_common_time('base_link', 'camera_color_optical_frame') == 0
    assert buffer.latest_common_time('odom', 'odom') == 0


def test_unknown_and_unconnected_frames():
    buffer = TFBuffer()
    _robot(buffer)
    buffer.set_transform('world', 'table', 0, (0, 0, 0), (0, 0, 0, 1), static=True)
    for target, source in (('map', 'nowhere'), ('nowhere', 'map'), ('nowhere', 'nowhere')):
        with pytest.raises(TFLookupError, match='unknown') as err:
            buffer.lookup(target, source, 2 * S)
        assert err.value.cause == 'no_transform'
    with pytest.raises(TFLookupError, match='not connected'):
        buffer.lookup('table', 'base_link', 2 * S)
    with pytest.raises(TFInvalidError) as err:
        buffer.lookup('', 'map', 0)
    assert err.value.cause == 'bad_frame'
    with pytest.raises(TFInvalidError) as err:
        buffer.lookup('map', 'odom', -1)
    assert err.value.cause == 'bad_stamp'


def test_loops_are_refused():
    buffer = TFBuffer()
    buffer.set_transform('a', 'b', 1, (0, 0, 0), (0, 0, 0, 1))
    buffer.set_transform('b', 'c', 1, (0, 0, 0), (0, 0, 0, 1), static=True)
    for parent, child in (('c', 'a'), ('c', 'b')):
        with pytest.raises(TFLoopError, match='loop') as err:
            buffer.set_transform(parent, child, 1, (0, 0, 0), (0, 0, 0, 1))
        assert err.value.cause == 'tf_loop'
    assert buffer.parent_of('a') is None and buffer.parent_of('b') == 'a'
    assert buffer.parent_of('c') == 'b'
    with pytest.raises(TFInvalidError) as err:
        buffer.set_transform('a', '/a', 1, (0, 0, 0), (0, 0, 0, 1))
    assert err.value.cause == 'bad_frame'


@pytest.mark.parametrize(
    'translation, quaternion, cause',
    [
        ((np.nan, 0, 0), (0, 0, 0, 1), 'bad_transform'),
        ((0, 0, np.inf), (0, 0, 0, 1), 'bad_transform'),
        ((0, 0, 0), (0, 0, np.nan, 1), 'bad_transform'),
        ((0, 0, 0), (0, 0, 0, 0), 'bad_transform'),
        ((0, 0, 0), (0, 0, 0, 2), 'bad_transform'),
        ((0, 0, 0), (0, 0, 0, 0.9), 'bad_transform'),
        ((0, 0), (0, 0, 0, 1), 'bad_transform'),
        ((0, 0, 0), (0, 0, 1), 'bad_transform'),
        (('x', 0, 0), (0, 0, 0, 1), 'bad_transform'),
    ],
)
def test_bad_values_are_refused_with_their_cause(translation, quaternion, cause):
    buffer = TFBuffer()
    with pytest.raises(TFInvalidError) as err:
        buffer.set_transform('a', 'b', 1, translation, quaternion)
    assert err.value.cause == cause and isinstance(err.value, ValueError)
    assert buffer.frames() == []


def test_bad_frames_and_stamps_are_refused():
    buffer = TFBuffer()
    for parent, child, stamp, cause in (
        ('', 'b', 1, 'bad_frame'),
        ('a', '/', 1, 'bad_frame'),
        ('a', 'a', 1, 'bad_frame'),
        ('a', None, 1, 'bad_frame'),
        ('a', 'b', -1, 'bad_stamp'),
        ('a', 'b', 1.5, 'bad_stamp'),
    ):
        with pytest.raises(TFInvalidError) as err:
            buffer.set_transform(parent, child, stamp, (0, 0, 0), (0, 0, 0, 1))
        assert err.value.cause == cause
    assert buffer.frames() == []


def test_a_nearly_unit_quaternion_is_normalised():
    buffer = TFBuffer()
    buffer.set_transform('a', 'b', 1, (0, 0, 0), (0, 0, 0, 1.004))
    np.testing.assert_array_equal(buffer.lookup('a', 'b', 1), np.eye(4))
    q = np.asarray(_q([1, 0, 0], 0.5)) * 0.998
    buffer.set_transform('a', 'c', 1, (0, 0, 0), q)
    assert abs(_angle(buffer.lookup('a', 'c', 1)) - 0.5) < 1e-12
    assert abs(np.linalg.det(buffer.lookup('a', 'c', 1)[:3, :3]) - 1) < 1e-12


def test_dynamic_edges_are_pruned_beyond_cache_s():
    buffer = TFBuffer(TFBufferConfig(cache_s=1.0, time_jump_s=0.5))
    step = 100_000_000  # 10 Hz for 3 s
    for k in range(31):
        buffer.set_transform('odom', 'base', k * step, (k, 0, 0), (0, 0, 0, 1))
    newest = 30 * step
    assert len(buffer._edges['base'].stamps) == 11  # newest - 1 s ... newest
    assert buffer.lookup('odom', 'base', newest - S)[0, 3] == 20
    assert buffer.lookup('odom', 'base', newest - S - 50_000_000)[0, 3] == 20  # held
    with pytest.raises(TFExtrapolationError, match='before the oldest'):
        buffer.lookup('odom', 'base', newest - S - 50_000_001)


def test_out_of_order_messages_are_inserted_in_order():
    buffer = TFBuffer()
    step = 100_000_000  # late messages, less than time_jump_s behind
    for k in (3, 1, 2, 5, 4):
        assert (
            buffer.set_transform('odom', 'base', k * step, (k, 0, 0), _q([0, 0, 1], 0.1 * k))
            is None
        )
    assert buffer._edges['base'].stamps == [k * step for k in range(1, 6)]
    T = buffer.lookup('odom', 'base', 150_000_000)
    assert T[0, 3] == pytest.approx(1.5, abs=1e-12) and abs(_angle(T) - 0.15) < 1e-9
    assert buffer.lookup('odom', 'base', 4 * step)[0, 3] == 4
    # a repeated stamp replaces the value
    buffer.set_transform('odom', 'base', 4 * step, (40, 0, 0), (0, 0, 0, 1))
    assert buffer.lookup('odom', 'base', 4 * step)[0, 3] == 40
    assert len(buffer._edges['base'].stamps) == 5


def test_a_jump_back_in_time_clears_dynamic_transforms():
    buffer = TFBuffer(TFBufferConfig(time_jump_s=1.0))
    _robot(buffer, stamps=(100 * S, 101 * S))
    # small disorder is no jump
    assert (
        buffer.set_transform('odom', 'base_link', 100_500_000_000, (0, 0, 0), (0, 0, 0, 1)) is None
    )
    assert buffer.set_transform('odom', 'base_link', 100 * S, (0, 0, 0), (0, 0, 0, 1)) is None
    # a bag loop: back by more than time_jump_s
    assert buffer.set_transform('odom', 'base_link', 5 * S, (7, 0, 0), (0, 0, 0, 1)) == 'time_jump'
    assert buffer.lookup('odom', 'base_link', 5 * S)[0, 3] == 7
    with pytest.raises(TFExtrapolationError):
        buffer.lookup('odom', 'base_link', 101 * S)  # the old history is gone
    with pytest.raises(TFLookupError):
        buffer.lookup('map', 'base_link', 5 * S)  # map -> odom was dynamic: gone too
    assert buffer.can_transform('base_link', 'camera_color_optical_frame', 5 * S)  # static stays
    assert buffer.set_transform('map', 'odom', 5 * S, (0, 0, 0), (0, 0, 0, 1)) is None
    assert buffer.can_transform('map', 'camera_color_optical_frame', 5 * S)


def test_clear_dynamic_keeps_static_and_reset_drops_all():
    buffer = TFBuffer()
    _robot(buffer)
    buffer.clear_dynamic()
    assert buffer.frames() == ['base_link', 'camera_color_optical_frame', 'camera_link']
    assert buffer.can_transform('base_link', 'camera_color_optical_frame', 0)
    assert not buffer.can_transform('map', 'base_link', 2 * S)
    _robot(buffer)
    buffer.clear()  # tf2's name for the same
    assert 'odom' not in buffer.frames()
    buffer.reset()
    assert buffer.frames() == []


def test_reparenting_replaces_the_edge():
    buffer = TFBuffer()
    _robot(buffer)
    notice = buffer.set_transform('map', 'base_link', 3 * S, (5, 0, 0), (0, 0, 0, 1))
    assert notice == 'reparent' and notice in NOTICE_CAUSES
    assert buffer.parent_of('base_link') == 'map'
    assert buffer.lookup('map', 'base_link', 3 * S)[0, 3] == 5
    with pytest.raises(TFExtrapolationError) as err:  # odom -> base_link now goes via map
        buffer.lookup('odom', 'base_link', 3 * S)
    assert (err.value.parent, err.value.child) == ('map', 'odom')
    # static <-> dynamic counts as a new edge too
    assert buffer.set_transform('map', 'base_link', 0, (1, 0, 0), (0, 0, 0, 1), True) == 'reparent'
    assert buffer.lookup('map', 'base_link', 10**15)[0, 3] == 1
    # re-parenting under a descendant would close a loop
    with pytest.raises(TFLoopError):
        buffer.set_transform('camera_link', 'base_link', 0, (0, 0, 0), (0, 0, 0, 1), True)
    assert buffer.parent_of('base_link') == 'map'


def test_max_frames_is_a_cap():
    buffer = TFBuffer(TFBufferConfig(max_frames=3))
    buffer.set_transform('a', 'b', 1, (0, 0, 0), (0, 0, 0, 1))
    buffer.set_transform('b', 'c', 1, (0, 0, 0), (0, 0, 0, 1))
    with pytest.raises(TFCapacityError) as err:
        buffer.set_transform('c', 'd', 1, (0, 0, 0), (0, 0, 0, 1))
    assert err.value.cause == 'too_many_frames'
    assert buffer.set_transform('a', 'c', 1, (0, 0, 0), (0, 0, 0, 1)) == 'reparent'
    with pytest.raises(TFCapacityError):  # 'a' still parents 'b': no room for 'z'
        buffer.set_transform('z', 'c', 1, (0, 0, 0), (0, 0, 0, 1))
    # re-parenting frees the old parent when nothing else names it
    pair = TFBuffer(TFBufferConfig(max_frames=2))
    pair.set_transform('a', 'b', 1, (0, 0, 0), (0, 0, 0, 1))
    assert pair.set_transform('z', 'b', 1, (0, 0, 0), (0, 0, 0, 1)) == 'reparent'
    assert pair.frames() == ['b', 'z']


def test_the_buffer_copies_its_inputs_and_outputs():
    buffer = TFBuffer()
    t, q = np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.0, 0.0, 1.0])
    buffer.set_transform('a', 'b', 1, t, q, static=True)
    t[:] = 9.0
    T = buffer.lookup('a', 'b', 0)
    T[:] = 0.0
    np.testing.assert_array_equal(buffer.lookup('a', 'b', 0)[:3, 3], [1, 2, 3])


def test_leading_slashes_are_stripped():
    buffer = TFBuffer()
    buffer.set_transform('/map', '/odom', 1 * S, (1, 2, 3), (0, 0, 0, 1))
    assert buffer.frames() == ['map', 'odom']
    np.testing.assert_array_equal(
        buffer.lookup('map', 'odom', 1 * S), buffer.lookup('/map', '/odom', 1 * S)
    )
    assert buffer.parent_of('/odom') == 'map'


def test_config_is_a_settings_dataclass():
    names = [s.name for s in flat_settings(TFBufferConfig)]
    assert names == ['cache_s', 'extrapolation_tolerance_s', 'time_jump_s', 'max_frames']
    assert TFBufferConfig().cache_s == 10.0
    with pytest.raises(ValueError, match='time_jump_s'):
        TFBufferConfig(cache_s=1.0, time_jump_s=2.0)
    with pytest.raises(ValueError, match='cache_s'):
        TFBufferConfig(cache_s=-1.0)


def test_errors_are_value_errors_with_known_causes():
    for cls in (TFInvalidError, TFLoopError, TFCapacityError, TFLookupError):
        assert issubclass(cls, TFError) and issubclass(cls, ValueError)
    assert {'bad_transform', 'tf_loop', 'too_many_frames'} <= set(SET_CAUSES)
    assert {'no_transform', 'extrapolation'} <= set(LOOKUP_CAUSES)
