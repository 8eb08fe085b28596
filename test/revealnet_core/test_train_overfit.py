"""End-to-end learning check: the whole network overfits two generated crops on the CPU."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from revealnet_core.data.crops import CropConfig, CropSampler
from revealnet_core.data.sample import save_sample
from revealnet_core.data.synthetic.scene import generate_scene, SCAN_KEYFRAMES, SceneConfig
from revealnet_core.evaluation.metrics import average_precision, greedy_match
from revealnet_core.model.config import get_config
from revealnet_core.model.detection_config import DetectionConfig
from revealnet_core.model.revealnet import build_model
from revealnet_core.training.data import batch_inputs, crop_to_tensors

pytestmark = pytest.mark.slow


def _crops(tmp_path):
    config = SceneConfig(
        render_width=160,
        render_height=120,
        num_frames=24,
        keyframes=replace(SCAN_KEYFRAMES, max_keyframes=12),
    )
    path = str(tmp_path / 'scene_1.npz')
    save_sample(path, generate_scene(1, config))
    sampler = CropSampler([path], CropConfig(size_vox=(32, 32, 24), max_views=3, augment=False))
    crops = [
        c for c in (sampler.sample(np.random.default_rng(i)) for i in range(24)) if len(c.classes)
    ]
    # Prefer two crops showing different objects.
    picked = [crops[0]]
    for c in crops[1:]:
        if set(c.classes.tolist()) != set(picked[0].classes.tolist()):
            picked.append(c)
            break
    return picked if len(picked) == 2 else crops[:2]


def completion_map(model, crops, batches) -> float:
    """Mean over classes of the VOC AP of complete masks at mask IoU 0.5 (class must match)."""
    scores, tps, num_gt = {}, {}, {}
    detection = DetectionConfig(
        score_threshold=0.05,
        max_objects=10,
        mask_box_weight=0.0,
        mask_scoring=False,
        recomplete=False,
    )
    model.eval()
    for crop, batch in zip(crops, batches):
        x, views, _ = batch_inputs(batch, 'cpu')
        det = model.detect(x, views, detection)
        dims = crop.complete.shape[1:]
        iou = np.zeros((len(det.masks), len(crop.classes)))
        for p, (mask, lo) in enumerate(zip(det.masks, det.offsets)):
            full = np.zeros(dims, bool)
            full[
                lo[0] : lo[0] + mask.shape[0],
                lo[1] : lo[1] + mask.shape[1],
                lo[2] : lo[2] + mask.shape[2],
            ] = mask.numpy()
            for g, gt_class in enumerate(crop.classes):
                if int(det.classes[p]) == int(gt_class):
                    inter = (full & crop.complete[g]).sum()
                    iou[p, g] = inter / max(1, (full | crop.complete[g]).sum())
        match = greedy_match(iou, det.scores.numpy())
        for cls in set(crop.classes.tolist()) | set(det.classes.tolist()):
            sel = det.classes.numpy() == cls
            scores.setdefault(cls, []).extend(det.scores.numpy()[sel].tolist())
            tps.setdefault(cls, []).extend((match[sel] >= 0).tolist())
            num_gt[cls] = num_gt.get(cls, 0) + int((crop.classes == cls).sum())
    model.train()
    aps = [
        average_precision(np.array(scores[c]), np.array(tps[c], bool), num_gt[c])
        for c in scores
        if num_gt[c]
    ]
    return float(np.mean(aps))


@pytest.mark.timeout(400)
def test_network_overfits_two_crops(tmp_path):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small tensors: one thread is faster on a busy 2-core machine
    try:
        crops = _crops(tmp_path)
        batches = [crop_to_tensors(c) for c in crops]
        torch.manual_seed(0)
        anchors = np.array([[8, 8, 13], [12, 12, 18], [29, 13, 23], [12, 30, 20]], np.float32)
        model = build_model(get_config('lite'), anchors)
        before = completion_map(model, crops, batches)
        opt = torch.optim.Adam(model.parameters(), lr=2e-3)
        totals = []
        for step in range(60):
            x, views, targets = batch_inputs(batches[step % 2], 'cpu')
            out = model(x, views, targets, generator=torch.Generator().manual_seed(step))
            opt.zero_grad()
            out['total'].backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            opt.step()
            totals.append(float(out['total'].detach()))
        after = completion_map(model, crops, batches)
    finally:
        torch.set_num_threads(threads)
    assert np.mean(totals[-6:]) < 0.4 * np.mean(totals[:2])
    assert before <= 0.2
    assert after >= 0.5, f'completion mAP {after:.2f} (before training {before:.2f})'
