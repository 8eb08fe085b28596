"""The observed surface of a fused volume (band plus zero crossings)."""

import numpy as np
import pytest

from revealnet_core.fusion.surface import observed_surface


def _row(values, known=None):
    """A (N, 1, 1) volume from one row of TSDF values along x."""
    tsdf = np.asarray(values, np.float32).reshape(-1, 1, 1)
    known = np.ones_like(tsdf, bool) if known is None else np.asarray(known).reshape(-1, 1, 1)
    return observed_surface(tsdf, known)[:, 0, 0].tolist()


def test_band_and_zero_crossings():
    # A surface seen at a grazing angle: projective distances 2.4x the true ones, so the two
    # voxels the surface passes between hold |tsdf| = 1.2 and the band alone finds nothing.
    assert _row([3, 2.4, 1.2, -1.2, -2.4, -3]) == [False, False, True, True, False, False]
    # Zero crossing at 0.15 of the step from voxel 1: voxel 1 only (it is in the band too).
    assert _row([2, 0.3, -1.7, -3]) == [False, True, False, False]
    # Band only, no sign change: voxels with |tsdf| < 1.
    assert _row([2, 0.9, 0.2, 1.5]) == [False, True, True, False]
    # Unknown voxels are never surface, and no crossing is taken towards them.
    assert _row([3, 1.2, -1.2, -3], known=[1, 1, 0, 1]) == [False, False, False, False]
    assert _row([0.5, 0.5], known=[0, 1]) == [False, True]


def test_crossings_along_every_axis():
    tsdf = np.full((3, 3, 3), 3.0, np.float32)
    tsdf[1, 1, 1] = -1.5  # a small solid blob in the centre, seen obliquely
    surface = observed_surface(tsdf, np.ones_like(tsdf, bool))
    expect = np.zeros_like(surface)
    expect[1, 1, 1] = True  # crossings 1.5 / 4.5 = 1/3 from the centre
    np.testing.assert_array_equal(surface, expect)
    tsdf[1, 1, 1] = -4.5  # crossings 3 / 7.5 = 0.4 from the neighbours:
    surface = observed_surface(tsdf, np.ones_like(tsdf, bool))
    neighbours = np.zeros_like(surface)  # they hold the surface, the centre does not
    for axis in range(3):
        for end in (0, 2):
            idx = [1, 1, 1]
            idx[axis] = end
            neighbours[tuple(idx)] = True
    np.testing.assert_array_equal(surface, neighbours)


def test_bad_shapes():
    with pytest.raises(ValueError, match='same'):
        observed_surface(np.zeros((2, 2, 2)), np.zeros((2, 2, 1), bool))
