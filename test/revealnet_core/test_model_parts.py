"""Unit tests of the RevealNet parts against naive references and hand-computed values."""

from dataclasses import replace
import math

import numpy as np
import pytest
import torch

from revealnet_core.data.synthetic.trajectory import look_at
from revealnet_core.fusion.surface import observed_surface
from revealnet_core.model import losses as L
from revealnet_core.model.anchors import (
    DEFAULT_ANCHORS_VOX,
    kmeans_anchors,
    load_anchors,
    save_anchors,
    split_anchors,
)
from revealnet_core.model.color import back_project, ColorEncoder, ColorViews, surface_candidates
from revealnet_core.model.config import get_config, LITE, ModelConfig, PAPER
from revealnet_core.model.detection_config import DetectionConfig
from revealnet_core.model.heads import box_crop_bounds, CompletionHead
from revealnet_core.model.instance_completion import blend_mask_boxes, mask_box_np
from revealnet_core.model.revealnet import build_model, Targets
from revealnet_core.model.roi import roi_pool_3d
from revealnet_core.model.rpn import (
    decode_deltas,
    encode_deltas,
    grid_anchors,
    match_anchors,
    sample_labels,
)

# Every score kept, regressed boxes, class scores, one completion: the parts tested one by one.
PLAIN = DetectionConfig(
    score_threshold=0.0, mask_box_weight=0.0, mask_scoring=False, recomplete=False
)


def _plain(**changes) -> DetectionConfig:
    return replace(PLAIN, **changes)


def _tiny_views(V=3, H=12, W=16, seed=0):
    rng = np.random.default_rng(seed)
    K = np.array([[12.0, 0, 7.5], [0, 12.0, 5.5], [0, 0, 1]], np.float32)
    T = np.stack(
        [look_at([0.2 + 0.3 * v - 1.0, -1.2, 0.5 + 0.1 * v], [0.1, 0.1, 0.1]) for v in range(V)]
    )
    depth = rng.uniform(1.0, 1.8, size=(V, H, W)).astype(np.float32)
    depth[:, 0, 0] = 0.0
    return ColorViews(
        torch.rand(V, 3, H, W),
        torch.from_numpy(depth),
        torch.from_numpy(np.repeat(K[None], V, 0)),
        torch.from_numpy(T),
        origin_m=(-0.3, -0.2, -0.1),
        voxel_size_m=0.1,
    )


def _naive_back_project(features, views, candidates, tol_vox):
    V, C, h, w = features.shape
    H, W = views.depths_m.shape[1:]
    out = np.zeros((C, *candidates.shape), np.float32)
    feats = features.numpy()
    for idx in zip(*np.nonzero(candidates.numpy())):
        center = np.asarray(views.origin_m) + (np.asarray(idx) + 0.5) * views.voxel_size_m
        best = None
        for v in range(V):
            T_cam_world = np.linalg.inv(views.T_world_cam[v].numpy())
            p = T_cam_world[:3, :3] @ center + T_cam_world[:3, 3]
            if p[2] <= 1e-6:
                continue
            K = views.K[v].numpy()
            u = K[0, 0] * p[0] / p[2] + K[0, 2]
            vv = K[1, 1] * p[1] / p[2] + K[1, 2]
            ui, vi = int(math.floor(u + 0.5)), int(math.floor(vv + 0.5))
            if not (0 <= ui < W and 0 <= vi < H):
                continue
            d = float(views.depths_m[v, vi, ui])
            if d <= 0 or abs(p[2] - d) > tol_vox * views.voxel_size_m:
                continue
            f = feats[v, :, vi * h // H, ui * w // W]
            best = f if best is None else np.maximum(best, f)
        if best is not None:
            out[(slice(None), *idx)] = best
    return out


def test_back_project_matches_naive_loop():
    views = _tiny_views()
    torch.manual_seed(0)
    features = torch.rand(3, 4, 3, 4)  # (V, C, h, w), stride 4
    candidates = torch.ones(6, 5, 4, dtype=torch.bool)
    candidates[0, 0, 0] = False
    fast = back_project(features, views, candidates, depth_tolerance_vox=3.0).numpy()
    naive = _naive_back_project(features, views, candidates, 3.0)
    assert (naive != 0).any(axis=0).sum() >= 5  # the test exercises real hits
    np.testing.assert_allclose(fast, naive, atol=1e-6)


def test_back_project_gradient_reaches_max_view_only():
    views = _tiny_views(V=2)
    features = torch.rand(2, 3, 3, 4, requires_grad=True)
    candidates = torch.ones(6, 5, 4, dtype=torch.bool)
    out = back_project(features, views, candidates, depth_tolerance_vox=3.0)
    out.sum().backward()
    assert features.grad is not None and features.grad.sum() > 0
    assert float(features.grad.sum()) <= float((out != 0).sum()) + 1e-4


def test_surface_candidates_and_encoder_shape():
    tsdf = torch.tensor([[[0.5, 2.0], [-0.9, 1.5]]])
    known = torch.tensor([[[True, True], [True, False]]])
    np.testing.assert_array_equal(
        surface_candidates(tsdf, known, 1.5).numpy(), [[[True, False], [True, False]]]
    )
    enc = ColorEncoder((4, 4), 6)
    assert enc(torch.rand(2, 3, 120, 160)).shape == (2, 6, 30, 40)
    with pytest.raises(ValueError, match='images'):
        enc(torch.rand(3, 120, 160))


def test_deltas_round_trip_and_values():
    ref = torch.tensor([[0.0, 0, 0, 10, 10, 10], [2, 4, 6, 4, 8, 12]])
    boxes = torch.tensor([[1.0, 1, 1, 11, 11, 11], [2, 4, 6, 6, 12, 18]])
    d = encode_deltas(boxes, ref)
    np.testing.assert_allclose(d[0].numpy(), [0.1, 0.1, 0.1, 0, 0, 0], atol=1e-6)
    np.testing.assert_allclose(d[1, 3:].numpy(), [math.log(2)] * 3, atol=1e-6)
    np.testing.assert_allclose(decode_deltas(d, ref).numpy(), boxes.numpy(), atol=1e-5)


def test_grid_anchors_layout():
    a = grid_anchors((2, 1, 1), 4, torch.tensor([[2.0, 2, 2], [4, 4, 4]]))
    np.testing.assert_allclose(
        a.numpy(), [[1, 1, 1, 3, 3, 3], [0, 0, 0, 4, 4, 4], [5, 1, 1, 7, 3, 3], [4, 0, 0, 8, 4, 4]]
    )


def test_match_anchors_and_sampling():
    anchors = torch.tensor(
        [[0.0, 0, 0, 4, 4, 4], [0, 0, 0, 4, 4, 2], [10, 10, 10, 12, 12, 12], [0, 0, 0, 4, 4, 1]]
    )
    gt = torch.tensor([[0.0, 0, 0, 4, 4, 4], [9.0, 9, 9, 13, 13, 13]])
    labels, match = match_anchors(anchors, gt, positive_iou=0.6, negative_iou=0.3)
    # IoUs with gt 0: 1, 0.5, 0, 0.25; anchor 2 is gt 1's best anchor (IoU 8/64).
    assert labels.tolist() == [1, -1, 1, 0]
    assert match[0] == 0 and match[2] == 1
    idx = sample_labels(
        torch.tensor([1, 1, 1, 0, 0, 0, 0, -1]), 4, 0.5, torch.Generator().manual_seed(0)
    )
    lab = torch.tensor([1, 1, 1, 0, 0, 0, 0, -1])[idx]
    assert (lab == 1).sum() == 2 and (lab == 0).sum() == 2


def test_roi_pool_matches_hand_values():
    # Feature value = x index of the stride-1 cell; max over the samples of a bin is the
    # largest sampled x, interpolated linearly between cell centres.
    X, Y, Z = 8, 4, 4
    feature = torch.arange(X, dtype=torch.float32).reshape(1, 1, X, 1, 1).expand(1, 1, X, Y, Z)
    pooled = roi_pool_3d(
        feature.contiguous(),
        torch.tensor([[0.0, 0, 0, 8, 4, 4]]),
        stride=1,
        output_size=4,
        samples=2,
    )
    assert pooled.shape == (1, 1, 4, 4, 4)
    # Bin b covers x in [2b, 2b + 2); samples at 2b + 0.5 and 2b + 1.5 -> value x - 0.5.
    np.testing.assert_allclose(pooled[0, 0, :, 0, 0].numpy(), [1.0, 3.0, 5.0, 7.0], atol=1e-5)
    # With stride 2 the same box covers 4 cells; coordinate x maps to cell x / 2.
    pooled2 = roi_pool_3d(
        feature[:, :, :4, :2, :2].contiguous(), torch.tensor([[0.0, 0, 0, 8, 4, 4]]), stride=2
    )
    np.testing.assert_allclose(pooled2[0, 0, :, 0, 0].numpy(), [0.25, 1.25, 2.25, 3.0], atol=1e-5)


def test_losses_hand_made():
    assert float(L.objectness_loss(torch.zeros(4), torch.tensor([0, 1, 0, 1]))) == pytest.approx(
        math.log(2)
    )
    # Huber: 0.5 * 0.5^2 + (3 - 0.5) = 2.625 for one box, summed over its values.
    d = torch.tensor([[0.5, 3.0, 0, 0, 0, 0]])
    assert float(L.box_loss(d, torch.zeros(1, 6))) == pytest.approx(0.125 + 2.5)
    logits = torch.tensor([[2.0, 0.0, 0.0]])
    expect = -math.log(math.exp(2) / (math.exp(2) + 2))
    assert float(L.classification_loss(logits, torch.tensor([0]))) == pytest.approx(expect)
    pred = [torch.zeros(2, 2, 2), torch.full((1, 1, 2), 10.0)]
    target = [torch.ones(2, 2, 2, dtype=torch.bool), torch.ones(1, 1, 2, dtype=torch.bool)]
    expect = 0.5 * (math.log(2) + math.log1p(math.exp(-10)))
    assert float(L.completion_loss(pred, target)) == pytest.approx(expect, rel=1e-5)
    assert float(L.proxy_loss(torch.zeros(2, 2, 2), torch.zeros(2, 2, 2))) == pytest.approx(
        math.log(2)
    )
    assert float(L.box_loss(torch.zeros(0, 6), torch.zeros(0, 6))) == 0.0
    with pytest.raises(ValueError, match='prediction'):
        L.completion_loss([torch.zeros(2, 2, 2)], [torch.zeros(2, 2, 1)])


def test_soft_iou_term_of_the_completion_loss():
    target = torch.zeros(4, 4, 4, dtype=torch.bool)
    target[1, :, :] = True  # a one-voxel-thick wall of 16
    shifted = torch.zeros(4, 4, 4, dtype=torch.bool)
    shifted[2, :, :] = True  # the same wall one voxel off
    # Hard masks: IoU (with the one-voxel smoothing) of equal and disjoint walls.
    assert float(L.soft_iou(target.float(), target)) == pytest.approx(1.0)
    assert float(L.soft_iou(shifted.float(), target)) == pytest.approx(1 / 33)
    half = torch.full((4, 4, 4), 0.5)
    assert float(L.soft_iou(half, target)) == pytest.approx((8 + 1) / (32 + 16 - 8 + 1))
    right = torch.where(target, 6.0, -6.0)
    wrong = torch.where(shifted, 6.0, -6.0)
    bce = [float(L.completion_loss([p], [target])) for p in (right, wrong)]
    with_iou = [
        float(L.completion_loss([p], [target], soft_iou_weight=0.5)) for p in (right, wrong)
    ]
    iou = [float(L.soft_iou(torch.sigmoid(p), target)) for p in (right, wrong)]
    for b, w, i in zip(bce, with_iou, iou):
        assert w == pytest.approx(b + 0.5 * (1 - i), rel=1e-5)
    # The voxel-mean BCE of the one-voxel-off wall is small; the IoU term makes it count.
    assert with_iou[1] - with_iou[0] > bce[1] - bce[0] + 0.4
    logits = torch.zeros(4, 4, 4, requires_grad=True)
    L.completion_loss([logits], [target], soft_iou_weight=1.0).backward()
    assert (logits.grad[target] < 0).all() and (logits.grad[~target] > 0).all()


def test_kmeans_anchors_recovers_clusters():
    rng = np.random.default_rng(0)
    truth = np.array([[6, 6, 8], [12, 12, 18], [40, 20, 16]], np.float32)
    sizes = np.concatenate([t + rng.normal(0, 0.3, size=(50, 3)) for t in truth])
    anchors = kmeans_anchors(sizes, 3, seed=1)
    np.testing.assert_allclose(anchors, truth, atol=0.3)
    small, large = split_anchors(anchors, 0.0469)
    assert small.tolist() == [True, True, False] and large.tolist() == [False, False, True]
    with pytest.raises(ValueError, match='at least'):
        kmeans_anchors(sizes[:2], 3)


def test_default_anchors_split_like_the_paper(tmp_path):
    small, large = split_anchors(DEFAULT_ANCHORS_VOX, 0.0469)
    assert small.sum() == 4 and large.sum() == 5  # paper: 4 small, 5 large on ScanNet
    path = tmp_path / 'anchors.json'
    save_anchors(str(path), DEFAULT_ANCHORS_VOX, 0.0469)
    np.testing.assert_allclose(load_anchors(str(path)), DEFAULT_ANCHORS_VOX)
    path.write_text('{"nope": 1}')
    with pytest.raises(ValueError, match='anchors'):
        load_anchors(str(path))


def test_configs():
    assert PAPER.stream_channels == 32 and PAPER.encoder_channels == 128
    assert PAPER.f5_channels == 32 and PAPER.rpn_channels == 256
    assert PAPER.mlp_channels == (256, 128, 128)
    assert ModelConfig.from_dict(PAPER.to_dict()) == PAPER
    assert get_config('lite', use_color=False).use_color is False
    with pytest.raises(ValueError, match='unknown model configuration'):
        get_config('huge')
    with pytest.raises(ValueError, match='unknown ModelConfig'):
        ModelConfig.from_dict({'bogus': 1})
    with pytest.raises(ValueError, match='completion_iou_loss_weight'):
        get_config('lite', completion_iou_loss_weight=-1.0)
    with pytest.raises(ValueError, match='completion_iou_loss_weight'):
        get_config('lite', completion_iou_loss_weight=float('nan'))


def test_completion_crop_grows_by_the_margin_and_stays_in_the_grid():
    box = torch.tensor([4.3, 0.5, 2.0, 9.7, 6.0, 5.5])
    assert box_crop_bounds(box, (20, 20, 20)) == ([4, 0, 2], [10, 6, 6])
    assert box_crop_bounds(box, (20, 20, 20), margin=2) == ([2, 0, 0], [12, 8, 8])
    assert box_crop_bounds(box, (11, 7, 20), margin=2) == ([2, 0, 0], [11, 7, 8])
    with pytest.raises(ValueError, match='margin'):
        box_crop_bounds(box, (20, 20, 20), margin=-1)
    with pytest.raises(ValueError, match='completion_margin_vox'):
        get_config('lite', completion_margin_vox=-1)
    head = CompletionHead(4, 4, 3, (3, 1), margin_vox=2)
    ((logits, lo),) = head(torch.zeros(1, 4, 20, 20, 20), box[None], torch.tensor([1]))
    assert lo == [2, 0, 0] and tuple(logits.shape) == (10, 8, 8)
    # A checkpoint written before the field existed loads with the default margin.
    old = {k: v for k, v in LITE.to_dict().items() if k != 'completion_margin_vox'}
    assert ModelConfig.from_dict(old).completion_margin_vox == LITE.completion_margin_vox == 2


def _scene(dims=(36, 28, 20)):
    X, Y, Z = dims
    x = torch.full((1, 2, X, Y, Z), 3.0)
    x[0, 1] = 1.0
    x[0, 0, :, :, :2] = -1.0
    x[0, 0, 4:14, 4:12, 2:12] = 0.0
    x[0, 0, 18:34, 6:26, 2:18] = 0.0
    boxes = torch.tensor([[4.0, 4, 2, 14, 12, 12], [18, 6, 2, 34, 26, 18]])
    complete = torch.zeros(2, X, Y, Z, dtype=torch.bool)
    complete[0, 4:14, 4:12, 2:12] = True
    complete[1, 18:34, 6:26, 2:18] = True
    return x, Targets(boxes, torch.tensor([5, 1]), complete)


def _views_for(dims, origin=(0.0, 0.0, 0.0), vs=0.0469, V=3):
    H, W = 120, 160
    K = np.array([[120.0, 0, 79.5], [0, 120.0, 59.5], [0, 0, 1]], np.float32)
    center = np.asarray(origin) + np.asarray(dims) * vs / 2
    T = np.stack(
        [
            look_at(center + [2.0 * math.cos(a), 2.0 * math.sin(a), 1.0], center)
            for a in np.linspace(0, 2, V)
        ]
    )
    depth = np.full((V, H, W), 1.5, np.float32)
    return ColorViews(
        torch.rand(V, 3, H, W),
        torch.from_numpy(depth),
        torch.from_numpy(np.repeat(K[None], V, 0)),
        torch.from_numpy(T),
        origin,
        vs,
    )


@pytest.mark.slow
def test_gradients_reach_every_parameter():
    torch.manual_seed(0)
    cfg = get_config('lite', surface_band_vox=4.0, depth_tolerance_vox=40.0)
    # Anchors sized like the two objects so both RPN levels get positives.
    model = build_model(cfg, np.array([[10, 8, 10], [6, 6, 6], [16, 26, 16], [30, 30, 20]]))
    x, targets = _scene()
    views = _views_for(x.shape[2:])
    out = model(x, views, targets, generator=torch.Generator().manual_seed(0))
    assert set(out) >= {'objectness', 'box', 'class', 'completion', 'proxy', 'total'}
    assert out['num_completion'] >= 2
    out['total'].backward()
    missing = [
        n
        for n, p in model.named_parameters()
        if p.grad is None or not torch.isfinite(p.grad).all() or p.grad.abs().sum() == 0
    ]
    assert missing == []
    assert any(n.startswith('color_encoder') for n, _ in model.named_parameters())


@pytest.mark.parametrize('dims', [(36, 28, 20), (21, 18, 13)])
def test_detect_any_size(dims):
    torch.manual_seed(0)
    model = build_model(LITE, DEFAULT_ANCHORS_VOX).eval()
    x = torch.full((1, 2, *dims), 3.0)
    x[0, 1] = 1
    x[0, 0, :, :, 1] = 0
    det = model.detect(x, _views_for(dims), _plain(max_objects=5))
    assert 0 < det.boxes_vox.shape[0] <= 5
    assert (det.boxes_vox[:, :3] >= 0).all()
    assert (det.boxes_vox[:, 3:] <= torch.tensor(dims, dtype=torch.float32)).all()
    for mask, lo in zip(det.masks, det.offsets):
        assert mask.dtype == torch.bool
        assert all(0 <= lo[a] and lo[a] + mask.shape[a] <= dims[a] for a in range(3))
    assert det.scores.tolist() == sorted(det.scores.tolist(), reverse=True)


def test_mask_box_spans_the_centres_of_the_extreme_voxels():
    # Voxels 1..5 along x: the extreme surface points lie somewhere in [1, 2) and [5, 6), so
    # the box spans the centres 1.5 .. 5.5 (expected error 1/4 voxel, outer faces: 1/2).
    mask = np.zeros((8, 4, 4), dtype=bool)
    mask[1:6, 1, 1] = True
    mask[3, 2, 1] = True
    box = mask_box_np(mask, [10, 20, 30])
    assert box.tolist() == [11.5, 21.5, 31.5, 15.5, 22.5, 31.5]
    assert mask_box_np(np.zeros((2, 2, 2), dtype=bool), [0, 0, 0]) is None


@pytest.mark.slow
def test_detect_moves_boxes_towards_the_completed_masks():
    torch.manual_seed(0)
    model = build_model(LITE, DEFAULT_ANCHORS_VOX).eval()
    x, _ = _scene()
    base = model.detect(x, None, _plain(max_objects=5))
    full = model.detect(x, None, _plain(max_objects=5, mask_box_weight=1.0))
    half = model.detect(x, None, _plain(max_objects=5, mask_box_weight=0.5))
    assert base.boxes_vox.shape[0] > 0 and any(bool(m.any()) for m in base.masks)
    for k, (mask, lo) in enumerate(zip(full.masks, full.offsets)):
        assert torch.equal(mask, base.masks[k])
        idx = torch.nonzero(mask)
        if idx.shape[0] == 0:
            assert torch.equal(full.boxes_vox[k], base.boxes_vox[k])
            continue
        lo_t = torch.tensor(lo, dtype=torch.float32)
        # From the centre of the lowest voxel to the centre of the highest one.
        expect = torch.cat([idx.min(0).values + lo_t + 0.5, idx.max(0).values + lo_t + 0.5])
        assert torch.allclose(full.boxes_vox[k], expect)
        assert torch.allclose(half.boxes_vox[k], 0.5 * (expect + base.boxes_vox[k]))
    with pytest.raises(ValueError, match='mask_box_weight'):
        model.detect(x, None, DetectionConfig(mask_box_weight=1.5))


@pytest.mark.slow
def test_recomplete_completes_again_on_the_blended_boxes():
    torch.manual_seed(0)
    model = build_model(LITE, DEFAULT_ANCHORS_VOX).eval()
    x, _ = _scene()
    dims = tuple(x.shape[2:])
    once = model.detect(x, None, _plain(max_objects=5, mask_box_weight=0.75))
    twice = model.detect(x, None, _plain(max_objects=5, mask_box_weight=0.75, recomplete=True))
    assert torch.equal(once.scores, twice.scores) and torch.equal(once.classes, twice.classes)
    with torch.no_grad():
        f5 = model.features(x, None)['f5']
        heads = model.completion_head(f5, once.boxes_vox, once.classes, dims)
    assert len(heads) == len(twice.masks) > 0
    moved = 0
    for k, (logit, lo) in enumerate(heads):
        # The second pass crops at the first pass's final (blended) boxes ...
        assert twice.offsets[k] == lo
        assert torch.equal(twice.masks[k], torch.sigmoid(logit) > 0.5)
        # ... and its boxes are blended again with the second masks.
        expect = blend_mask_boxes(
            once.boxes_vox[k : k + 1].double().numpy(), [twice.mask_probs[k].numpy()], [lo], 0.75
        )[0]
        assert np.allclose(twice.boxes_vox[k].numpy(), expect, atol=1e-5)
        moved += int(twice.offsets[k] != once.offsets[k])
    assert moved > 0
    # Without the mask box there is nothing to complete again on.
    plain = model.detect(x, None, _plain(max_objects=5, recomplete=True))
    base = model.detect(x, None, _plain(max_objects=5))
    assert all(torch.equal(a, b) for a, b in zip(plain.masks, base.masks))


@pytest.mark.slow
def test_mask_scoring_multiplies_by_the_mask_confidence():
    torch.manual_seed(0)
    model = build_model(LITE, DEFAULT_ANCHORS_VOX).eval()
    x, _ = _scene()
    base = model.detect(x, None, _plain(max_objects=6))
    scored = model.detect(x, None, _plain(max_objects=6, mask_scoring=True))
    with torch.no_grad():
        f5 = model.features(x, None)['f5']
        heads = model.completion_head(f5, base.boxes_vox, base.classes, tuple(x.shape[2:]))
    expect = []
    for score, (logit, _) in zip(base.scores, heads):
        prob = torch.sigmoid(logit)
        expect.append(float(score) * (float(prob[prob > 0.5].mean()) if (prob > 0.5).any() else 0))
    assert base.scores.shape[0] == len(expect) > 1
    assert scored.scores.tolist() == pytest.approx(sorted(expect, reverse=True), rel=1e-5)
    for k, score in enumerate(scored.scores.tolist()):  # boxes and masks follow their scores
        j = int(np.argmin([abs(e - score) for e in expect]))
        assert torch.equal(scored.boxes_vox[k], base.boxes_vox[j])
        assert torch.equal(scored.masks[k], base.masks[j])
    threshold = float(np.median(expect))
    high = model.detect(
        x, None, _plain(score_threshold=threshold, max_objects=6, mask_scoring=True)
    )
    assert (high.scores >= threshold).all() and len(high.masks) == high.scores.shape[0]


def test_ablation_switches_change_the_model():
    x, targets = _scene()
    no_color = build_model(get_config('lite', use_color=False), DEFAULT_ANCHORS_VOX)
    assert no_color.color_encoder is None and no_color.backbone.color is None
    with torch.no_grad():
        out = no_color(x, None, targets)
    assert float(out['total']) == pytest.approx(
        float(sum(out[k] for k in ('objectness', 'box', 'class', 'completion', 'proxy'))), rel=1e-5
    )
    no_proxy = build_model(
        get_config('lite', use_proxy_loss=False, use_color=False), DEFAULT_ANCHORS_VOX
    )
    with torch.no_grad():
        out = no_proxy(x, None, targets)
    assert float(out['total']) == pytest.approx(
        float(sum(out[k] for k in ('objectness', 'box', 'class', 'completion'))), rel=1e-5
    )
    no_comp = build_model(
        get_config('lite', use_completion=False, use_color=False), DEFAULT_ANCHORS_VOX
    ).eval()
    assert no_comp.completion_head is None
    det = no_comp.detect(x, None, _plain(max_objects=3))
    surface = torch.from_numpy(observed_surface(x[0, 0].numpy(), x[0, 1].numpy() > 0.5))
    for mask, lo in zip(det.masks, det.offsets):
        sx, sy, sz = mask.shape
        assert torch.equal(
            mask, surface[lo[0] : lo[0] + sx, lo[1] : lo[1] + sy, lo[2] : lo[2] + sz]
        )
