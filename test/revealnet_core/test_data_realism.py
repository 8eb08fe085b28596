"""Realistic sensor and pose errors of the synthetic generator (``synthetic.realism``)."""

import argparse
from dataclasses import replace
import hashlib

import numpy as np
import pytest
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from revealnet_core.data import generate_cli, show_cli
from revealnet_core.data.sample import load_sample, save_sample
from revealnet_core.data.synthetic import furniture, realism
from revealnet_core.data.synthetic.realism import RealismConfig, ScanEffects
from revealnet_core.data.synthetic.rooms import make_room, RoomConfig
from revealnet_core.data.synthetic.scene import generate_scene, SceneConfig

SMALL = SceneConfig(render_width=160, render_height=120, num_frames=12)
# sha256 of tsdf bytes + known bytes + every object's box (float64), and of the keyframes'
# depths, K and poses, of generate_scene(3, SMALL), recorded before realism existed.
CLEAN_DIGEST = '0c16d72e8e5d1cca6fa3b740f5c5ea5f7c2e65c562dd466330990572a0fc280b'
CLEAN_KEYFRAMES_DIGEST = '3ff427824ba110ed2f651e043c34f719f64b5a860889dedc50f59b507f83cbe8'
# Mean RGB of each keyframe image of that scene. The colours are compared with a tolerance, not
# by digest: numpy's sin / cos (the light direction) differ in the last bit between CPUs with and
# without AVX-512, which moves a few pixels across a rounding boundary.
CLEAN_KEYFRAME_MEAN_RGB = [
    [106.89, 102.84, 95.15],
    [111.75, 103.91, 96.62],
    [126.13, 119.29, 109.77],
    [122.76, 120.86, 110.95],
    [123.17, 121.61, 119.18],
    [123.86, 120.66, 125.63],
    [124.92, 121.64, 127.37],
    [137.44, 136.89, 129.54],
    [147.08, 146.48, 133.32],
    [136.59, 135.88, 123.47],
    [115.27, 111.47, 101.81],
    [110.51, 105.28, 97.57],
]
# Every depth effect off but the scale error (to test the effects one by one).
NO_DEPTH_EFFECTS = dict(
    flying_pixel_probability=0.0,
    shadow_side=0,
    dark_hole_probability=0.0,
    specular_hole_probability=0.0,
    disparity_step_px=0.0,
)


def _digests(sample) -> tuple[str, str]:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(sample.tsdf_vox).tobytes())
    h.update(np.ascontiguousarray(sample.known).tobytes())
    for o in sample.objects:
        h.update(np.asarray(o.box_m, np.float64).tobytes())
    k = hashlib.sha256()
    kf = sample.keyframes
    for a in (kf.depths_m, kf.K, kf.T_world_cam):
        k.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest(), k.hexdigest()


def _assert_same_scene(a, b):
    np.testing.assert_array_equal(a.tsdf_vox, b.tsdf_vox)
    np.testing.assert_array_equal(a.known, b.known)
    for key in ('images', 'depths_m', 'K', 'T_world_cam'):
        np.testing.assert_array_equal(getattr(a.keyframes, key), getattr(b.keyframes, key))
    assert len(a.objects) == len(b.objects)
    for x, y in zip(a.objects, b.objects):
        assert x.class_id == y.class_id
        np.testing.assert_array_equal(x.box_m, y.box_m)
        np.testing.assert_array_equal(x.complete, y.complete)
        np.testing.assert_array_equal(x.observed, y.observed)


# --- realism off, presets, the sample format, the CLI ------------------------------------------


def test_realism_off_is_the_clean_generator_bit_for_bit(tmp_path):
    seeds = np.random.SeedSequence(3)
    old, new = seeds.spawn(4), np.random.SeedSequence(3).spawn(5)[:4]
    for a, b in zip(old, new):
        assert a.spawn_key == b.spawn_key
        np.testing.assert_array_equal(
            np.random.default_rng(a).random(4), np.random.default_rng(b).random(4)
        )
    sample = generate_scene(3, SMALL)
    assert _digests(sample) == (CLEAN_DIGEST, CLEAN_KEYFRAMES_DIGEST)
    images = sample.keyframes.images
    mean_rgb = images.reshape(len(images), -1, 3).mean(axis=1)
    np.testing.assert_allclose(mean_rgb, CLEAN_KEYFRAME_MEAN_RGB, atol=0.02)
    off = generate_scene(3, replace(SMALL, realism=RealismConfig.off()))
    _assert_same_scene(sample, off)
    assert SceneConfig().realism == RealismConfig.off() == RealismConfig()
    # A clean sample file has no realism key (its bytes are as before) and reads as clean.
    save_sample(tmp_path / 'clean.npz', sample)
    with np.load(tmp_path / 'clean.npz') as data:
        assert 'realism' not in data.files and 'ground_truth_frame' not in data.files
    assert sample.realism == 'clean' and load_sample(tmp_path / 'clean.npz').realism == 'clean'
    assert load_sample(tmp_path / 'clean.npz').ground_truth_frame == 'world'
    save_sample(tmp_path / 'drift.npz', replace(sample, realism='drift', ground_truth_frame='map'))
    drift = load_sample(tmp_path / 'drift.npz')
    assert (drift.realism, drift.ground_truth_frame) == ('drift', 'map')
    # A realistic file written before the frame was recorded: its frame is not known.
    with np.load(tmp_path / 'drift.npz') as data:
        arrays = {k: data[k] for k in data.files if k != 'ground_truth_frame'}
    np.savez_compressed(tmp_path / 'old_drift.npz', **arrays)
    assert load_sample(tmp_path / 'old_drift.npz').ground_truth_frame == 'unknown'
    np.savez_compressed(tmp_path / 'bad.npz', **arrays, ground_truth_frame=np.array('camera'))
    with pytest.raises(ValueError, match="bad.npz: key 'ground_truth_frame' is 'camera'"):
        load_sample(tmp_path / 'bad.npz')


def test_presets_names_and_cli():
    assert RealismConfig.realistic().effects() == [
        'pose error',
        'depth artefacts',
        'colour artefacts',
        'shape variety',
    ]
    assert RealismConfig.drift_only().effects() == ['pose error']
    assert RealismConfig.off().effects() == []
    for name in realism.PRESET_NAMES:
        assert RealismConfig.preset(name).preset_name() == name
    assert replace(RealismConfig.realistic(), depth_scale_std=0.01).preset_name() == 'custom'
    with pytest.raises(ValueError, match='preset'):
        RealismConfig.preset('noisy')
    with pytest.raises(ValueError, match='flying_pixel_probability'):
        RealismConfig(flying_pixel_probability=1.5)
    parser = argparse.ArgumentParser()
    generate_cli.add_arguments(parser)
    base = ['--split', 'val', '--scenes', '1', '--out', 'x']
    assert parser.parse_args(base).realism == 'clean'
    assert parser.parse_args(base + ['--realism', 'drift']).realism == 'drift'
    with pytest.raises(SystemExit):
        parser.parse_args(base + ['--realism', 'noisy'])
    assert parser.parse_args(base).ground_truth_frame == 'map'
    world = parser.parse_args(base + ['--ground-truth-frame', 'world'])
    assert world.ground_truth_frame == 'world'
    with pytest.raises(ValueError, match='ground_truth_frame'):
        SceneConfig(ground_truth_frame='camera')
    small = generate_scene(3, replace(SMALL, num_frames=2))
    assert 'realism: drift (pose error); ground truth in the map frame' in show_cli.summary(
        replace(small, realism='drift', ground_truth_frame='map')
    )
    assert show_cli.summary(small).endswith('realism: clean (no sensor or pose errors)')
    assert realism.describe_realism('clean') == 'clean (no sensor or pose errors)'


# --- depth artefacts, one function at a time ---------------------------------------------------


def _step_image(z_near=1.0, z_far=3.0, H=20, W=80, edge=40):
    """Foreground ``z_near`` left of column ``edge``, background ``z_far`` right of it."""
    z = np.full((H, W), z_far, np.float32)
    z[:, :edge] = z_near
    return z


def test_flying_pixels_only_at_discontinuities_and_between_the_depths():
    z = _step_image()
    z[:, 60:] += np.linspace(0.0, 0.5, 20, dtype=np.float32)  # a smooth slope: no edge
    z[:5, 70:] = 0  # no hit: not an edge either
    out = realism.flying_pixels(z, np.random.default_rng(0), 1.0, 0.1)
    changed = out != z
    assert changed.any() and not changed[:, :39].any() and not changed[:, 41:].any()
    assert changed[:, 39:41].all()  # both sides of the edge
    assert (out[changed] >= 1.0).all() and (out[changed] <= 3.0).all()
    assert len(np.unique(out[changed])) > 10  # mixed depths, not the two surfaces
    some = realism.flying_pixels(z, np.random.default_rng(1), 0.3, 0.1)
    share = (some != z)[:, 39:41].mean()
    assert 0.1 < share < 0.5


def test_shadow_lies_on_the_stated_side_and_widens_with_the_gap():
    f, b = 300.0, 0.05

    def shadow_width(z_far, side):
        z = _step_image(1.0, z_far, W=120, edge=50)
        z[:, 80:] = 1.0  # a second foreground: its left edge casts no shadow to the right
        s = realism.projector_shadow(z, f, b, side)
        cols = np.flatnonzero(s.any(axis=0))
        return s, cols

    widths = []
    for z_far in (1.5, 2.0, 4.0):
        s, cols = shadow_width(z_far, 1)
        assert (cols >= 50).all() and (cols < 80).all()  # right of the foreground's right edge
        expect = f * b * (1 / 1.0 - 1 / z_far)
        # Background pixel centres from 0.5 px past the edge, the last one 0.25 px (tolerance)
        # inside the shadow at most.
        assert expect - 1.5 <= len(cols) <= expect
        assert s[:, cols].all()  # every row
        widths.append(len(cols))
    assert widths[0] < widths[1] < widths[2]
    _, cols = shadow_width(2.0, -1)
    assert (cols < 80).all() and (cols >= 80 - f * b / 2 - 1).all()  # left of the right block
    assert not realism.projector_shadow(np.full((4, 9), 2.0), f, b, 1).any()  # a flat wall
    assert not realism.projector_shadow(_step_image(), f, b, 0).any()


def test_disparity_quantisation_takes_discrete_values_with_steps_growing_as_z_squared():
    f, b, step = 288.0, 0.05, 0.125
    z = np.linspace(0.5, 4.0, 20000, dtype=np.float32).reshape(100, 200)
    z[0, 0] = 0.0
    q = realism.quantize_disparity(z, f, b, step)
    assert q[0, 0] == 0
    k = f * b / q[q > 0] / step  # disparity in steps: whole numbers
    np.testing.assert_allclose(k, np.round(k), atol=1e-3)
    assert np.abs(q - z)[q > 0].max() <= (4.0**2 * step / (f * b)) / 2 * 1.05
    levels = np.unique(q[q > 0])
    gaps = np.diff(levels)
    centres = (levels[1:] + levels[:-1]) / 2
    np.testing.assert_allclose(gaps, centres**2 * step / (f * b), rtol=0.02)
    near, far = gaps[np.argmin(np.abs(centres - 1.0))], gaps[np.argmin(np.abs(centres - 3.0))]
    assert 8.5 < far / near < 9.5
    np.testing.assert_array_equal(realism.quantize_disparity(z, f, b, 0.0), z)


def _effects(config, seed=0, n=5, face_color=None, face_owner=None, object_class=(0,)):
    K = SMALL.intrinsics()
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 0, 3] = np.linspace(0, 1, n)
    face_color = np.full((2, 3), 0.8) if face_color is None else face_color
    face_owner = np.zeros(len(face_color), np.int64) if face_owner is None else face_owner
    return ScanEffects(
        config,
        np.random.default_rng(seed),
        poses,
        K,
        face_color,
        face_owner,
        np.asarray(object_class),
    )


def test_depth_scale_error_scales_the_depth():
    config = replace(RealismConfig(depth_artefacts=True), **NO_DEPTH_EFFECTS)
    z = np.linspace(0.5, 4.0, 64, dtype=np.float32).reshape(8, 8)
    scales = []
    for seed in range(200):
        fx = _effects(config, seed)
        out = fx.depth_after_noise(z, z, np.zeros(z.shape, np.int64), np.ones(z.shape))
        np.testing.assert_allclose(out, z * fx.depth_scale, rtol=1e-6)
        scales.append(fx.depth_scale)
    assert abs(np.mean(scales) - 1.0) < 0.0015
    assert 0.004 < np.std(scales) < 0.006


def test_holes_are_more_frequent_on_dark_and_on_glossy_head_on_surfaces():
    c = RealismConfig()
    lum = np.array([0.0, 0.1, 0.3, 0.8])
    p = realism.hole_probability(lum, np.zeros(4), np.full(4, 0.5), c)
    np.testing.assert_allclose(p, [0.5, 0.5 * (2 / 3), 0.0, 0.0])
    cos = np.array([0.5, 0.85, 0.95, 1.0])
    p = realism.hole_probability(np.full(4, 0.8), np.ones(4), cos, c)
    assert p[0] == p[1] == 0 and 0 < p[2] < p[3] == pytest.approx(0.6)
    assert not realism.hole_probability(np.full(4, 0.8), np.zeros(4), cos, c).any()
    # The blobby hole pattern has the asked rate per pixel.
    rate = np.full((200, 200), 0.2)
    holes = realism.correlated_holes(np.random.default_rng(0), rate, 2.0)
    assert 0.15 < holes.mean() < 0.25
    assert (holes[:, 1:] == holes[:, :-1]).mean() > 0.85  # neighbours agree: blobs
    # Through the scan effects: a dark face (0) beside a bright one (1), the same incidence.
    config = replace(
        RealismConfig(depth_artefacts=True),
        flying_pixel_probability=0.0,
        shadow_side=0,
        disparity_step_px=0.0,
        depth_scale_std=0.0,
    )
    colors = np.array([[0.1, 0.1, 0.1], [0.8, 0.8, 0.8]])
    fx = _effects(config, face_color=colors, face_owner=np.array([0, 1]), object_class=(5, 5))
    z = np.full((120, 160), 2.0, np.float32)
    face = np.zeros(z.shape, np.int64)
    face[:, 80:] = 1
    out = fx.depth_after_noise(z, z, face, np.full(z.shape, 0.7))
    dark, bright = (out[:, :80] == 0).mean(), (out[:, 80:] == 0).mean()
    assert dark > 0.2 and bright == 0.0


def test_face_gloss_follows_the_classes():
    c = RealismConfig(glossy_other_probability=0.0)
    owner = np.array([-1, 0, 1, 2, 2])
    gloss = realism.face_gloss(np.random.default_rng(0), owner, np.array([0, 5, 2]), c)
    np.testing.assert_array_equal(gloss, [0, 1, 0, 1, 1])


# --- colour artefacts --------------------------------------------------------------------------


def _blob_image(H=60, W=80, centre=(40.0, 30.0)):
    v, u = np.mgrid[:H, :W]
    g = np.exp(-((u - centre[0]) ** 2 + (v - centre[1]) ** 2) / (2 * 5.0**2))
    return np.repeat((g * 250)[..., None], 3, axis=2).astype(np.uint8)


def _centroid(img):
    w = img[..., 0].astype(np.float64)
    v, u = np.mgrid[: w.shape[0], : w.shape[1]]
    return np.array([(u * w).sum(), (v * w).sum()]) / w.sum()


def test_misregistration_shifts_colour_by_the_drawn_offset():
    img = _blob_image()
    out = realism.shift_image(img, (1.3, -0.7))
    np.testing.assert_allclose(_centroid(out) - _centroid(img), [1.3, -0.7], atol=0.05)
    config = replace(
        RealismConfig(color_artefacts=True),
        exposure_std_stops=0.0,
        white_balance_std=0.0,
        motion_blur_probability=0.0,
    )
    for seed in range(5):
        fx = _effects(config, seed)
        assert 0.5 <= np.linalg.norm(fx.color_shift_px) <= 2.0
        moved = _centroid(fx.color(img, 0)) - _centroid(img)
        np.testing.assert_allclose(moved, fx.color_shift_px, atol=0.05)


def test_exposure_and_white_balance_change_smoothly_over_frames():
    c = RealismConfig()
    n = 400
    gains = np.stack([realism.exposure_gains(np.random.default_rng(s), n, c) for s in range(20)])
    log_exposure = np.log2(gains).mean(axis=2)  # white balance has zero mean over channels
    assert 0.2 < log_exposure.std() < 0.3  # exposure_std_stops 0.25
    step = np.sqrt(np.mean(np.diff(log_exposure, axis=1) ** 2))
    expect = c.exposure_std_stops * np.sqrt(2 * (1 - np.exp(-1 / c.exposure_correlation_frames)))
    # Smooth: frame-to-frame changes are a third of the spread (white noise: sqrt(2) times it).
    assert step == pytest.approx(expect, rel=0.1) and step < log_exposure.std() / 2.5
    wb = np.log(gains) - np.log(gains).mean(axis=2, keepdims=True)
    assert 0.015 < wb.std() < 0.04
    assert np.sqrt(np.mean(np.diff(wb, axis=1) ** 2)) < wb.std() / 2.5
    img = np.full((4, 4, 3), 100, np.uint8)
    np.testing.assert_array_equal(realism.apply_gains(img, (1.5, 1.0, 0.5))[0, 0], [150, 100, 50])


def test_motion_blur_spreads_along_its_direction_and_keeps_brightness():
    img = np.zeros((41, 41, 3), np.uint8)
    img[20, 20] = 255
    for angle in (0.0, np.pi / 4, np.pi / 2):
        k = realism.motion_blur_kernel(6.0, angle)
        assert k.sum() == pytest.approx(1.0)
        v, u = np.mgrid[: k.shape[0], : k.shape[1]]
        c = k.shape[0] // 2
        cov = np.cov(np.stack([(u - c).ravel(), (v - c).ravel()]), aweights=k.ravel())
        direction = np.linalg.eigh(cov)[1][:, -1]
        assert abs(abs(direction @ [np.cos(angle), np.sin(angle)]) - 1) < 1e-3
    flat = np.full((20, 20, 3), 120, np.uint8)
    np.testing.assert_array_equal(realism.motion_blur(flat, 4.0, 0.3), flat)


# --- pose error ------------------------------------------------------------------------------


def _straight_poses(n=40, length_m=4.0):
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 0, 3] = np.linspace(0.0, length_m, n)
    return poses


def test_pose_drift_has_the_configured_end_magnitude_and_is_a_random_walk():
    c = RealismConfig(pose_error=True, jitter_translation_m=0.0, jitter_rotation_deg=0.0)
    poses = _straight_poses()
    runs = [realism.pose_errors(np.random.default_rng(s), poses, c) for s in range(500)]
    dt = np.stack([r[0] for r in runs])  # (seeds, N, 3)
    dr = np.stack([r[1] for r in runs])
    assert not dt[:, 0].any() and not dr[:, 0].any()  # anchored at the first frame
    assert np.linalg.norm(dt[:, -1], axis=1).mean() == pytest.approx(0.03, rel=0.08)
    end_deg = np.degrees(np.linalg.norm(dr[:, -1], axis=1))
    assert end_deg.mean() == pytest.approx(1.5, rel=0.08)
    # Increments are independent (uncorrelated across steps, per axis) with equal variance for
    # equal motion, so the variance grows linearly along the scan.
    inc = np.diff(dt[:, :, 0], axis=1)  # (seeds, N - 1)
    corr = np.corrcoef(inc.T)
    off = corr[~np.eye(len(corr), dtype=bool)]
    assert np.abs(off).max() < 0.2 and np.abs(off.mean()) < 0.01
    var = dt[:, :, 0].var(axis=0)
    slope = var[-1] / (len(var) - 1)
    np.testing.assert_allclose(var[1:], slope * np.arange(1, len(var)), rtol=0.3, atol=slope)
    # No motion, no drift; turning drifts too.
    still = realism.pose_errors(np.random.default_rng(0), np.tile(np.eye(4), (5, 1, 1)), c)
    assert not still[0].any() and not still[1].any()
    turning = np.tile(np.eye(4), (5, 1, 1))
    turning[:, :3, :3] = Rotation.from_euler('z', np.linspace(0, 1.0, 5)[:, None]).as_matrix()
    assert realism.pose_errors(np.random.default_rng(0), turning, c)[0].any()
    # Jitter: per frame, independent.
    j = RealismConfig(pose_error=True, drift_translation_m=0.0, drift_rotation_deg=0.0)
    jt = np.stack([realism.pose_errors(np.random.default_rng(s), poses, j)[0] for s in range(50)])
    assert jt[:, 1:].std() == pytest.approx(j.jitter_translation_m, rel=0.1)


def test_perturbed_poses_are_rigid_with_world_frame_errors():
    poses = _straight_poses(5)
    poses[:, :3, :3] = Rotation.from_euler('zyx', [0.3, 0.2, 0.1]).as_matrix()
    dt = np.random.default_rng(0).normal(0, 0.02, (5, 3))
    dr = np.random.default_rng(1).normal(0, 0.02, (5, 3))
    out = realism.perturb_poses(poses, dt, dr)
    np.testing.assert_allclose(out[:, :3, 3] - poses[:, :3, 3], dt, atol=1e-12)
    for T, T0, r in zip(out, poses, dr):
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
        angle = np.linalg.norm(Rotation.from_matrix(T[:3, :3] @ T0[:3, :3].T).as_rotvec())
        assert angle == pytest.approx(np.linalg.norm(r))


def test_drift_scene_fuses_with_the_erroneous_poses_and_world_frame_keeps_the_ground_truth():
    true_poses, fused_poses = [], []
    every = replace(SMALL, min_observed_fraction=0.0)  # all objects, however little seen
    clean = generate_scene(3, every, on_frame=lambda c, d, K, T: true_poses.append(T))
    drift = generate_scene(
        3,
        replace(every, realism=RealismConfig.drift_only(), ground_truth_frame='world'),
        on_frame=lambda c, d, K, T: fused_poses.append(T),
    )
    assert (drift.realism, drift.ground_truth_frame) == ('drift', 'world')
    true_poses, fused_poses = np.stack(true_poses), np.stack(fused_poses)
    np.testing.assert_array_equal(true_poses[0], fused_poses[0])
    err = np.linalg.norm(fused_poses[:, :3, 3] - true_poses[:, :3, 3], axis=1)
    assert 0 < err[-1] < 0.2
    # The keyframes carry the fused (erroneous) poses.
    for T in drift.keyframes.T_world_cam:
        match = np.flatnonzero(np.all(np.isclose(fused_poses, T, atol=1e-12), axis=(1, 2)))
        assert len(match) == 1
        assert match[0] == 0 or not np.allclose(true_poses[match[0]], T, atol=1e-6)
    assert not np.array_equal(drift.tsdf_vox, clean.tsdf_vox)
    # With ground_truth_frame='world' the ground truth is the true world's. (What was observed
    # is a property of the scan: it needs the fused volume's known voxels, so it moves a little
    # with the drift.)
    assert drift.grid == clean.grid and len(drift.objects) == len(clean.objects)
    for a, b in zip(drift.objects, clean.objects):
        assert a.class_id == b.class_id
        np.testing.assert_array_equal(a.box_m, b.box_m)
        np.testing.assert_array_equal(a.offset_vox, b.offset_vox)
        np.testing.assert_array_equal(a.complete, b.complete)
        assert abs(a.observed_fraction - b.observed_fraction) < 0.1


# --- a realistic scene --------------------------------------------------------------------------


def _mean_abs_tsdf_on_objects(sample) -> float:
    """Mean |TSDF| (voxels) over the known voxels of all complete masks: 0 on the surface."""
    from revealnet_core.data.sample import paste_mask

    values = []
    for o in sample.objects:
        inside = paste_mask(o.complete, o.offset_vox, sample.tsdf_vox.shape) & sample.known
        values.append(np.abs(sample.tsdf_vox[inside]))
    return float(np.concatenate(values).mean())


def test_map_frame_ground_truth_lies_on_the_drifted_reconstruction():
    # Larger drift than the default, so the offset is several voxels.
    drift = RealismConfig(pose_error=True, drift_translation_m=0.08, drift_rotation_deg=3.0)
    every = replace(SMALL, min_observed_fraction=0.0, realism=drift)
    world = generate_scene(5, replace(every, ground_truth_frame='world'))
    in_map = generate_scene(5, every)  # the default frame
    assert SceneConfig().ground_truth_frame == 'map'
    assert (in_map.ground_truth_frame, world.ground_truth_frame) == ('map', 'world')
    # The scan is the same; only the annotations moved, each by a small rigid motion.
    np.testing.assert_array_equal(world.tsdf_vox, in_map.tsdf_vox)
    assert len(world.objects) == len(in_map.objects) > 0
    shifts = []
    for a, b in zip(world.objects, in_map.objects):
        assert a.class_id == b.class_id
        size_a, size_b = a.box_m[3:] - a.box_m[:3], b.box_m[3:] - b.box_m[:3]
        np.testing.assert_allclose(size_a, size_b, atol=0.1)  # rigid: the size stays
        shifts.append(np.abs(b.box_m - a.box_m).max())
    assert 0 < max(shifts) < 0.5
    # The map-frame objects sit on the fused surface: closer to the TSDF's zero crossing, and
    # more of each object counts as observed.
    assert _mean_abs_tsdf_on_objects(in_map) < 0.9 * _mean_abs_tsdf_on_objects(world)
    assert sum(o.observed_fraction for o in in_map.objects) > sum(
        o.observed_fraction for o in world.objects
    )
    # Without pose error the frames agree bit for bit.
    clean = replace(SMALL, min_observed_fraction=0.0)
    a = generate_scene(5, clean)
    b = generate_scene(5, replace(clean, ground_truth_frame='world'))
    assert a.ground_truth_frame == b.ground_truth_frame == 'world'  # no pose error: one frame
    for x, y in zip(a.objects, b.objects):
        np.testing.assert_array_equal(x.complete, y.complete)
        np.testing.assert_array_equal(x.box_m, y.box_m)


def test_map_alignment_recovers_a_rigid_motion():
    from scipy.spatial.transform import Rotation as R

    from revealnet_core.data.synthetic.scene import MapAlignment

    rng = np.random.default_rng(0)
    E = np.eye(4)
    E[:3, :3] = R.from_rotvec([0.01, -0.02, 0.03]).as_matrix()
    E[:3, 3] = [0.05, -0.02, 0.01]
    p = rng.uniform(-1, 1, (500, 3)) + [3.0, 2.0, 0.5]
    owner = np.repeat([0, 1], 250)
    q = p.copy()
    q[owner == 0] = p[owner == 0] @ E[:3, :3].T + E[:3, 3]
    a = MapAlignment(3)
    a.add(owner[:100], p[:100], q[:100])  # accumulates over calls (frames)
    a.add(owner[100:], p[100:], q[100:])
    np.testing.assert_allclose(a.transform(0), E, atol=1e-9)
    np.testing.assert_allclose(a.transform(1), np.eye(4), atol=1e-9)
    np.testing.assert_array_equal(a.transform(2), np.eye(4))  # never seen
    line = MapAlignment(1)  # points on a line: translation only
    x = np.outer(np.linspace(0, 1, 20), [1.0, 0.0, 0.0])
    line.add(np.zeros(20, np.int64), x, x + [0.0, 0.1, 0.0])
    T = line.transform(0)
    np.testing.assert_allclose(T[:3, :3], np.eye(3))
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.1, 0.0], atol=1e-12)


def test_realistic_scene_is_deterministic_and_has_the_artefacts():
    config = replace(SMALL, realism=RealismConfig.realistic())
    frames = []
    a = generate_scene(3, config, on_frame=lambda c, d, K, T: frames.append(d))
    b = generate_scene(3, config)
    _assert_same_scene(a, b)
    assert a.realism == 'realistic' and a.known.any() and len(a.keyframes)
    clean = generate_scene(3, replace(SMALL, num_frames=2))
    assert a.grid != clean.grid or not np.array_equal(a.tsdf_vox, clean.tsdf_vox)
    depth = np.stack(frames)
    assert 0.5 < (depth > 0).mean() < 0.99
    # Quantised: every valid depth is s f b / (k step) with integer k, s the scan's scale error.
    c = config.realism
    fb = config.intrinsics()[0, 0] * c.stereo_baseline_m
    levels = np.unique(depth[depth > 0]).astype(np.float64)
    scales = np.linspace(0.97, 1.03, 6001)[:, None]
    k = scales * fb / (levels[None] * c.disparity_step_px)
    assert np.abs(k - np.round(k)).max(axis=1).min() < 2e-3


# --- shape variety ------------------------------------------------------------------------------

# Footprint (largest side) and height ranges of the variety sub-types, metres.
SIZES = {0: (0.3, 1.6), 1: (0.3, 2.0), 2: (1.3, 1.9), 3: (0.15, 0.6), 4: (1.0, 3.0)}
SIZES.update({5: (0.3, 1.0), 6: (0.4, 2.1), 7: (0.3, 1.7), furniture.CLUTTER: (0.05, 1.5)})
MAKER_OF = dict(enumerate(furniture.MAKERS)) | {furniture.CLUTTER: furniture.make_clutter}


def test_every_variety_sub_type_builds_a_valid_model():
    rng = np.random.default_rng(0)
    for class_id, kinds in furniture.VARIETY_KINDS.items():
        lo_size, hi_size = SIZES[class_id]
        for kind in kinds:
            assert kind not in furniture.KINDS[class_id]
            for _ in range(5):
                m = MAKER_OF[class_id](rng, kind)
                lo, hi = m.bounds_m
                assert m.kind == kind and m.class_id == class_id and m.parts
                assert abs(lo[2]) < 1e-9 and np.allclose((lo[:2] + hi[:2]) / 2, 0, atol=1e-9)
                low = 0.02 if kind in furniture.TABLETOP_CLUTTER else 0.1
                assert low < hi[2] <= 2.0, (kind, hi[2])
                assert lo_size <= np.max(hi[:2] - lo[:2]) <= hi_size, (kind, hi - lo)
                for p in m.parts:  # every part is a closed convex solid
                    assert ConvexHull(p.vertices).volume > 0, kind
            assert furniture.make_object(class_id, rng, kind).kind == kind


def test_variety_kinds_are_drawn_only_with_the_switch():
    new = {k for kinds in furniture.VARIETY_KINDS.values() for k in kinds}
    on, off = set(), set()
    for class_id in furniture.VARIETY_KINDS:
        for seed in range(40):
            off.add(furniture.make_object(class_id, np.random.default_rng(seed)).kind)
            m = furniture.make_object(class_id, np.random.default_rng(seed), variety=True)
            on.add(m.kind)
    assert not off & new
    assert on & new == new - set(furniture.TABLETOP_CLUTTER)
    assert not on & set(furniture.TABLETOP_CLUTTER)  # those only stand on tables


def _inside_any_part(points, model, depth_m=0.01):
    """Points at least ``depth_m`` inside one of the model's convex parts."""
    inside = np.zeros(len(points), bool)
    for part in model.parts:
        eq = ConvexHull(part.vertices).equations  # (n . x + d <= 0 inside)
        inside |= np.all(points @ eq[:, :3].T + eq[:, 3] < -depth_m, axis=1)
    return inside


def test_variety_rooms_have_more_clutter_and_tabletop_objects_on_their_supports():
    config = RoomConfig(shape_variety=True)
    n_clutter, on_top = [], 0
    for seed in range(6):
        room = make_room(np.random.default_rng(seed), config)
        if seed < 2:  # no interpenetration
            for i, a in enumerate(room.objects):
                mesh = a.model.mesh()
                pts = np.concatenate([mesh.sample(200, seed=i), mesh.vertices])
                for j, b in enumerate(room.objects):
                    if i != j:
                        assert not _inside_any_part(pts, b.model).any(), (a.model.kind, j)
        clutter = [o for o in room.objects if o.model.class_id == furniture.CLUTTER]
        n_clutter.append(len(clutter))
        for o in room.objects:
            if o.supported_by >= 0:
                parent = room.objects[o.supported_by]
                assert o.model.bounds_m[0, 2] >= parent.model.top_z_m
                if o.model.kind in furniture.TABLETOP_CLUTTER:
                    on_top += 1
                    lo, hi = o.model.bounds_m
                    assert parent.footprint.contains(((lo + hi) / 2)[None, :2])[0]
    assert on_top >= 1 and max(n_clutter) > RoomConfig().max_clutter
    # Tabletop clutter is never annotated.
    sample = generate_scene(0, replace(SMALL, room=config, num_frames=4))
    assert all(0 <= o.class_id < 8 for o in sample.objects)
