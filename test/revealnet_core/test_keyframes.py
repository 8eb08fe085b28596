"""Keyframe store (pose spacing, resizing, eviction) and greedy keyframe selection."""

import numpy as np
import pytest

from revealnet_core.fusion import KeyframeConfig, KeyframeStore, select_keyframes
from revealnet_core.fusion.keyframes import visibility
from revealnet_core.objects import Keyframes

K = np.array([[400.0, 0, 319.5], [0, 400.0, 239.5], [0, 0, 1.0]])


def _pose(x=0.0, yaw_deg=0.0):
    a = np.radians(yaw_deg)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    T[0, 3] = x
    return T


def _frame(value=100):
    return np.full((480, 640, 3), value, np.uint8), np.full((480, 640), 2.0, np.float32)


def test_add_keeps_distinct_poses_only():
    store = KeyframeStore(KeyframeConfig(min_translation_m=0.25, min_rotation_deg=15.0))
    assert store.add(*_frame(), K, _pose())
    assert not store.add(*_frame(), K, _pose(0.1, 5.0))  # close in both
    assert store.add(*_frame(), K, _pose(0.3))  # far enough in translation
    assert store.add(*_frame(), K, _pose(0.0, 20.0))  # far enough in rotation
    assert not store.add(*_frame(), K, _pose(0.29, 1.0))  # close to the second one
    kf = store.keyframes()
    assert len(kf) == 3
    np.testing.assert_allclose(kf.T_world_cam[:, 0, 3], [0.0, 0.3, 0.0])


def test_resized_images_and_scaled_intrinsics():
    store = KeyframeStore(KeyframeConfig(image_width=160, image_height=120))
    rgb, depth = _frame()
    rgb[:, 320:] = 200
    depth[240:] = 0.0
    store.add(rgb, depth, K, _pose())
    kf = store.keyframes()
    assert kf.images.shape == (1, 120, 160, 3) and kf.depths_m.shape == (1, 120, 160)
    assert (kf.images[0, :, :80] == 100).all() and (kf.images[0, :, 80:] == 200).all()
    assert (kf.depths_m[0, :60] == 2.0).all() and (kf.depths_m[0, 60:] == 0.0).all()
    # Pixel centres map as u' = (u + 0.5) / 4 - 0.5: the principal point stays centred.
    np.testing.assert_allclose(kf.K[0], [[100, 0, 79.5], [0, 100, 59.5], [0, 0, 1]])


def test_full_store_drops_the_most_redundant():
    store = KeyframeStore(
        KeyframeConfig(max_keyframes=3, min_translation_m=0.25, min_rotation_deg=90.0)
    )
    for x in (0.0, 1.0, 1.3):
        assert store.add(*_frame(), K, _pose(x))
    # 3.0 is far from all; of the closest pair (1.0, 1.3), 1.0 is closer to the rest.
    assert store.add(*_frame(), K, _pose(3.0))
    np.testing.assert_allclose(store.keyframes().T_world_cam[:, 0, 3], [0.0, 1.3, 3.0])
    # A new frame that is itself the most redundant is not kept.
    assert not store.add(*_frame(), K, _pose(0.6))  # pair (0, 0.6): 0.6 is nearer 1.3
    np.testing.assert_allclose(store.keyframes().T_world_cam[:, 0, 3], [0.0, 1.3, 3.0])
    store.reset()
    assert len(store.keyframes()) == 0


def test_add_rejects_bad_input():
    store = KeyframeStore()
    rgb, depth = _frame()
    with pytest.raises(ValueError, match='color_rgb must be'):
        store.add(rgb.astype(np.float32), depth, K, _pose())
    with pytest.raises(ValueError, match='differs'):
        store.add(rgb, depth[:100], K, _pose())
    with pytest.raises(ValueError, match='positive focal'):
        store.add(rgb, depth, np.diag([0.0, 1.0, 1.0]), _pose())
    with pytest.raises(ValueError, match='not rigid'):
        store.add(rgb, depth, K, np.diag([2.0, 1, 1, 1]))


def _keyframes_seeing(masks):
    """Identity-pose keyframes on an 8 x 8 image with depth 2 where ``mask`` (else invalid)."""
    Kk = np.array([[8.0, 0, 3.5], [0, 8.0, 3.5], [0, 0, 1]], np.float32)
    depths = np.stack([np.where(m, 2.0, 0.0) for m in masks]).astype(np.float32)
    n = len(masks)
    return Keyframes(
        np.zeros((n, 8, 8, 3), np.uint8), depths, np.stack([Kk] * n), np.stack([np.eye(4)] * n)
    )


def test_visibility_hand_computed():
    kf = _keyframes_seeing([np.ones((8, 8), bool)])
    points = np.array(
        [
            [0.0, 0.0, 2.0],  # centre, depth matches
            [0.0, 0.0, 2.3],  # depth off by 0.3 > tolerance
            [0.0, 0.0, -2.0],  # behind the camera
            [5.0, 0.0, 2.0],  # outside the image
            [0.5, 0.5, 2.05],
        ]
    )  # pixel (5.5 -> 6, 5.5 -> 6), within tolerance
    np.testing.assert_array_equal(visibility(kf, points, 0.1), [[True, False, False, False, True]])


def test_select_keyframes_greedy_cover():
    # Points at depth 2 on a 4 x 4 pixel grid of columns; each keyframe sees some columns.
    u = np.arange(8)
    points = np.array([[(c - 3.5) / 8 * 2, 0.0, 2.0] for c in u])  # row 3.5 -> pixel row 4
    cols = [np.zeros((8, 8), bool) for _ in range(4)]
    cols[0][:, 0:3] = True  # sees points 0, 1, 2
    cols[1][:, 2:7] = True  # sees 2..6 (largest)
    cols[2][:, 6:8] = True  # sees 6, 7
    cols[3][:, 0:2] = True  # sees 0, 1
    kf = _keyframes_seeing(cols)
    vis = visibility(kf, points, 0.05)
    np.testing.assert_array_equal(vis.sum(1), [3, 5, 2, 2])
    np.testing.assert_array_equal(select_keyframes(kf, points, 5, 0.05), [1, 0, 2])
    np.testing.assert_array_equal(select_keyframes(kf, points, 1, 0.05), [1])
    assert len(select_keyframes(kf, points[:0], 3, 0.05)) == 0
    with pytest.raises(ValueError, match='points_m'):
        select_keyframes(kf, np.zeros((3, 2)), 3, 0.05)
