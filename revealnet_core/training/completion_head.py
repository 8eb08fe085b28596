"""
Retrain the completion head alone, on a frozen network: a new head architecture (the factorised
kernels of ``ModelConfig.completion_factorised``) without retraining the backbone, RPN and box
head, whose weights and outputs stay bit-identical.

Two phases, each resumable:

1. :func:`build_head_cache`: the frozen network sees ``crops_per_scene`` augmented training crops
   of every scene (the crops of ``revealnet train``); per crop it keeps, for the GT boxes and the
   network's own detections (``detect_boxes``, the boxes the head completes at inference), the
   head's input (F5 inside the box grown by the margin, fp16), the old head's logits there
   (the teacher), the GT occupancy of the matched object (none for a detection that matches no
   object) and the class channel. Written per scene file, so an interrupted build goes on.
2. :func:`train_head`: a new head learns from those crops with Adam: per crop the paper's
   completion loss against the GT (with the source configuration's soft-IoU term) and a
   distillation BCE against the teacher's probabilities (also on detections of no object, so
   that mask-scored confidences keep their meaning). The backbone never runs, so a step costs
   the head's forward and backward only. Validation: mean mask IoU at 0.5 against the GT, per
   validation folder, the teacher's beside it; ``best.pt`` keeps the student with the best mean
   over the folders.

:func:`export_head_weights` writes the source weights with the new head in place and
``completion_factorised`` set, a checkpoint every command loads.
"""

from dataclasses import asdict
import glob
import os
import time

import numpy as np
import torch
import torch.nn.functional as F

from revealnet_core.geometry.boxes import box_iou
from revealnet_core.model import losses as L
from revealnet_core.model.checkpoint import (
    _write_state,
    load_checkpoint,
    model_from_checkpoint,
    without_training_state,
)
from revealnet_core.model.config import ModelConfig
from revealnet_core.model.heads import CompletionHead
from revealnet_core.model.precision import to_memory_format
from revealnet_core.training.callbacks import SignalStop
from revealnet_core.training.config import HeadTrainConfig

CACHE_FORMAT = 'revealnet-head-cache'


def _crop(t: torch.Tensor, lo, shape) -> torch.Tensor:
    return t[..., lo[0] : lo[0] + shape[0], lo[1] : lo[1] + shape[1], lo[2] : lo[2] + shape[2]]


@torch.no_grad()
def cache_crop_entries(model, crop_tensors: dict, config: HeadTrainConfig) -> list[dict]:
    """
    The cache entries of one training crop (a ``crop_to_tensors`` dict): per box a dict of
    ``f5`` ``(C, dx, dy, dz)`` fp16, ``teacher`` ``(dx, dy, dz)`` fp16 logits, ``target``
    ``(dx, dy, dz)`` bool or None, ``cls`` int.
    """
    from revealnet_core.training.data import batch_inputs

    x, views, targets = batch_inputs(crop_tensors, 'cpu')
    dims = tuple(x.shape[2:])
    dets, feats = model.detect_boxes(x, views)
    gt = targets.boxes_vox.float().reshape(-1, 6)
    det_boxes = torch.from_numpy(dets.boxes_vox).float()
    boxes, classes, which = [gt], [targets.classes], [torch.arange(gt.shape[0])]
    if len(dets):
        if gt.shape[0]:
            iou, match = box_iou(det_boxes, gt).max(dim=1)
            good = iou >= config.match_iou
        else:  # no object in the crop: every detection is unmatched
            match = torch.zeros(len(dets), dtype=torch.long)
            good = torch.zeros(len(dets), dtype=torch.bool)
        bad = torch.nonzero(~good)[:, 0][: config.max_unmatched]
        det_cls = torch.from_numpy(dets.classes)
        boxes += [det_boxes[good], det_boxes[bad]]
        classes += [det_cls[good], det_cls[bad]]
        which += [match[good], torch.full((bad.numel(),), -1)]
    boxes, classes, which = torch.cat(boxes), torch.cat(classes), torch.cat(which)
    head = model.completion_head
    preds = head(feats['f5'], boxes, classes, dims)
    entries = []
    for (logits, lo), cls, g in zip(preds, classes.tolist(), which.tolist()):
        shape = tuple(logits.shape)
        entries.append(
            {
                'f5': _crop(feats['f5'][0], lo, shape).half().contiguous(),
                'teacher': logits.half().contiguous(),
                'target': None if g < 0 else _crop(targets.complete[g], lo, shape).clone(),
                'cls': int(cls),
            }
        )
    return entries


def build_head_cache(
    weights: str,
    data_dirs: list[str],
    out_dir: str,
    config: HeadTrainConfig,
    crop_config=None,
    log=print,
) -> list[str]:
    """
    Cache files (``out_dir/<folder>_<scene>.pt``, ``<folder>`` the data folder's parent and
    name, e.g. ``clean-train``) of every scene of ``data_dirs``, crops of ``crop_config``
    (default: the training crops); existing files are kept, so an interrupted build resumes.
    Returns the paths of all of them.
    """
    from revealnet_core.data.crops import CropConfig, CropSampler
    from revealnet_core.training.data import crop_to_tensors, scene_paths

    crop_config = CropConfig() if crop_config is None else crop_config

    model, _ = model_from_checkpoint(load_checkpoint(weights), 'cpu', weights)
    model = to_memory_format(model, torch.float32).eval()  # the predictor's layout
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for d in data_dirs:
        tag = os.path.basename(os.path.normpath(os.path.dirname(os.path.normpath(d)))) + '-'
        tag += os.path.basename(os.path.normpath(d))
        scenes = scene_paths(d)
        t0 = time.perf_counter()
        for i, scene in enumerate(scenes):
            name = os.path.splitext(os.path.basename(scene))[0]
            path = os.path.join(out_dir, f'{tag}_{name}.pt')
            paths.append(path)
            if os.path.exists(path):
                continue
            sampler = CropSampler([scene], crop_config, seed=config.seed)
            entries = []
            for k in range(config.crops_per_scene):
                rng = np.random.default_rng([config.seed, i, k])
                entries += cache_crop_entries(model, crop_to_tensors(sampler.sample(rng)), config)
            _write_state(path, {'format': CACHE_FORMAT, 'folder': tag, 'entries': entries})
            if (i + 1) % 20 == 0 or i + 1 == len(scenes):
                log(f'cache {tag}: {i + 1}/{len(scenes)} scenes, {time.perf_counter() - t0:.0f} s')
    return paths


def load_cache(paths: list[str]) -> dict[str, list[dict]]:
    """``folder tag -> entries`` of cache files."""
    out: dict[str, list[dict]] = {}
    for path in paths:
        state = torch.load(path, weights_only=True)
        if state.get('format') != CACHE_FORMAT:
            raise ValueError(f'{path} is not a completion-head cache file')
        out.setdefault(state['folder'], []).extend(state['entries'])
    return out


def entry_loss(
    head: CompletionHead, entry: dict, soft_iou_weight: float, distill_weight: float
) -> torch.Tensor:
    """The retraining loss of one cached box (see the module docstring)."""
    logits = head.crop_logits(entry['f5'].float()[None])[0, entry['cls']]
    teacher = torch.sigmoid(entry['teacher'].float())
    distill = F.binary_cross_entropy_with_logits(logits, teacher)
    if entry['target'] is None:
        return distill
    gt = L.completion_loss([logits], [entry['target']], soft_iou_weight)
    return (1.0 - distill_weight) * gt + distill_weight * distill


@torch.no_grad()
def mask_iou(head: CompletionHead | None, entries: list[dict]) -> float:
    """Mean IoU of ``sigmoid > 0.5`` masks with the GT over the entries that have one
    (``head`` None: the cached teacher logits)."""
    ious = []
    for e in entries:
        if e['target'] is None:
            continue
        if head is None:
            pred = e['teacher'].float() > 0
        else:
            pred = head.crop_logits(e['f5'].float()[None])[0, e['cls']] > 0
        t = e['target']
        union = (pred | t).sum().item()
        ious.append((pred & t).sum().item() / union if union else 1.0)
    return float(np.mean(ious)) if ious else float('nan')


def _new_head(source: ModelConfig, config: HeadTrainConfig) -> CompletionHead:
    return CompletionHead(
        source.f5_channels,
        config.channels or source.completion_channels,
        source.num_classes,
        source.completion_kernels,
        source.completion_margin_vox,
        config.factorised,
    )


def train_head(
    weights: str,
    train_cache: list[str],
    val_cache: list[str],
    out_dir: str,
    config: HeadTrainConfig,
    resume: bool = False,
    log=print,
) -> dict:
    """
    Train a new completion head on cached crops; ``out_dir/last.pt`` (resumable: head,
    optimizer, step, best score) every ``checkpoint_every_s`` and at the end, ``best.pt`` the
    head of the best validation mean IoU. SIGINT / SIGTERM stop it after the current step with
    ``last.pt`` saved. Returns ``{'step', 'best_iou', 'teacher_iou', 'interrupted'}``.
    """
    source = ModelConfig.from_dict(dict(load_checkpoint(weights)['config']))
    train = [e for es in load_cache(train_cache).values() for e in es]
    val = load_cache(val_cache)
    if not train:
        raise ValueError('the training cache has no boxes')
    torch.manual_seed(config.seed)
    head = _new_head(source, config)
    opt = torch.optim.Adam(head.parameters(), lr=config.lr)
    sched = torch.optim.lr_scheduler.StepLR(opt, config.lr_decay_steps, 0.1)
    step, best = 0, -1.0
    last = os.path.join(out_dir, 'last.pt')
    if resume and os.path.exists(last):
        state = torch.load(last, weights_only=True)
        head.load_state_dict(state['head'])
        opt.load_state_dict(state['optimizer'])
        sched.load_state_dict(state['scheduler'])
        step, best = int(state['step']), float(state['best_iou'])
        log(f'resumed at step {step} (best val IoU {best:.4f})')
    teacher = {k: mask_iou(None, v) for k, v in val.items()}
    log('teacher val IoU: ' + ', '.join(f'{k} {v:.4f}' for k, v in teacher.items()))

    def save(path, extra=None):
        _write_state(
            path,
            {
                'head': head.state_dict(),
                'optimizer': opt.state_dict(),
                'scheduler': sched.state_dict(),
                'step': step,
                'best_iou': best,
                'config': asdict(config),
                **(extra or {}),
            },
        )

    os.makedirs(out_dir, exist_ok=True)
    saved_at, t0, seen = time.perf_counter(), time.perf_counter(), 0
    with SignalStop() as stop:  # SIGINT / SIGTERM: last.pt after the current step
        while step < config.steps and not stop.requested:
            rng = np.random.default_rng([config.seed, step])
            batch = [train[int(i)] for i in rng.integers(len(train), size=config.boxes_per_step)]
            loss = torch.stack(
                [
                    entry_loss(head, e, source.completion_iou_loss_weight, config.distill_weight)
                    for e in batch
                ]
            ).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            step, seen = step + 1, seen + 1
            if step % config.val_every == 0 or step == config.steps:
                scores = {k: mask_iou(head, v) for k, v in val.items()}
                score = float(np.mean(list(scores.values())))
                rate = (time.perf_counter() - t0) / seen
                log(
                    f'step {step}: loss {loss.item():.4f}, {rate:.3f} s/step, val IoU '
                    + ', '.join(f'{k} {v:.4f}' for k, v in scores.items())
                    + f', mean {score:.4f}'
                )
                if score > best:
                    best = score
                    save(os.path.join(out_dir, 'best.pt'))
            if (
                time.perf_counter() - saved_at > config.checkpoint_every_s
                or step == config.steps
                or stop.requested
            ):
                save(last)
                saved_at = time.perf_counter()
    return {
        'step': step,
        'best_iou': best,
        'teacher_iou': teacher,
        'interrupted': stop.requested,
    }


def export_head_weights(weights: str, head_checkpoint: str, dst: str) -> None:
    """``weights`` with its completion head replaced by ``head_checkpoint``'s (``best.pt`` or
    ``last.pt`` of :func:`train_head`) and the configuration's ``completion_factorised`` and
    ``completion_channels`` set to the new head's."""
    state = load_checkpoint(weights)
    head_state = torch.load(head_checkpoint, weights_only=True)
    factorised = bool(head_state['config']['factorised'])
    channels = int(head_state['config']['channels']) or int(state['config']['completion_channels'])
    model = {k: v for k, v in state['model'].items() if not k.startswith('completion_head.')}
    model.update({f'completion_head.{k}': v for k, v in head_state['head'].items()})
    config = dict(state['config'], completion_factorised=factorised, completion_channels=channels)
    out = without_training_state(dict(state, model=model, config=config))
    out['extra'] = dict(
        out.get('extra') or {},
        completion_head_retrained=f'{head_state["step"]} steps on a frozen network',
    )
    model_from_checkpoint(out, 'cpu', dst)  # the result must load
    _write_state(dst, out)


def cache_paths(cache_dir: str) -> list[str]:
    """The cache files of a folder (sorted); none is a ValueError naming it."""
    paths = sorted(glob.glob(os.path.join(cache_dir, '*.pt')))
    if not paths:
        raise ValueError(f'no completion-head cache files (*.pt) in {cache_dir}')
    return paths
