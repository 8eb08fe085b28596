"""
The five losses of the paper: objectness BCE, box Huber, class CE, instance completion BCE and
proxy (scene-level) completion BCE. Each returns a scalar; an empty input gives an exact zero
that still depends on the prediction tensor (so DDP sees every parameter used).
"""

import torch
import torch.nn.functional as F


def _zero(t: torch.Tensor) -> torch.Tensor:
    return t.sum() * 0.0


def objectness_loss(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Mean BCE of objectness logits ``(N,)`` against labels ``(N,)`` in {0, 1}."""
    if logits.numel() == 0:
        return _zero(logits)
    return F.binary_cross_entropy_with_logits(logits, labels.to(logits.dtype))


def box_loss(
    deltas: torch.Tensor, target_deltas: torch.Tensor, delta: float = 1.0
) -> torch.Tensor:
    """
    Huber loss on box deltas ``(N, 6)``: ``0.5 x^2`` for ``|x| <= delta``, else
    ``delta (|x| - 0.5 delta)``; summed over the six values, averaged over boxes.
    """
    if deltas.shape != target_deltas.shape:
        raise ValueError(f'deltas {tuple(deltas.shape)} vs targets {tuple(target_deltas.shape)}')
    if deltas.numel() == 0:
        return _zero(deltas)
    return F.huber_loss(deltas, target_deltas, reduction='sum', delta=delta) / deltas.shape[0]


def classification_loss(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Mean cross entropy of class logits ``(N, K + 1)`` against labels ``(N,)``."""
    if logits.shape[0] == 0:
        return _zero(logits)
    return F.cross_entropy(logits, labels)


def soft_iou(probs: torch.Tensor, target: torch.Tensor, eps: float = 1.0) -> torch.Tensor:
    """
    Differentiable IoU of occupancy probabilities and a binary target of the same shape:
    ``sum(p t) / sum(p + t - p t)``, smoothed by ``eps`` voxels (1 for two empty masks).
    """
    t = target.to(probs.dtype)
    inter = (probs * t).sum()
    return (inter + eps) / ((probs + t - probs * t).sum() + eps)


def completion_loss(
    logits: list[torch.Tensor], targets: list[torch.Tensor], soft_iou_weight: float = 0.0
) -> torch.Tensor:
    """
    Instance completion: mean over boxes of the per-voxel mean BCE of each box's occupancy
    logits ``(dx, dy, dz)`` against its target (GT complete mask restricted to the box), plus
    ``soft_iou_weight * (1 - soft IoU)`` per box. The IoU term is ours (the paper uses BCE
    only): thin completed surfaces are a small fraction of their box, so the voxel-mean BCE
    barely tells a mask one voxel off from a right one, while the evaluation's mask IoU does.
    """
    if len(logits) != len(targets):
        raise ValueError(f'{len(logits)} predictions for {len(targets)} targets')
    if not logits:
        raise ValueError('completion_loss needs at least one box')
    losses = []
    for pred, target in zip(logits, targets):
        if pred.shape != target.shape:
            raise ValueError(f'prediction {tuple(pred.shape)} vs target {tuple(target.shape)}')
        loss = F.binary_cross_entropy_with_logits(pred, target.to(pred.dtype))
        if soft_iou_weight > 0:
            loss = loss + soft_iou_weight * (1.0 - soft_iou(torch.sigmoid(pred), target))
        losses.append(loss)
    return torch.stack(losses).mean()


def proxy_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Scene-level completion: mean BCE of ``(X, Y, Z)`` logits against the union of objects."""
    if logits.shape != target.shape:
        raise ValueError(f'proxy logits {tuple(logits.shape)} vs target {tuple(target.shape)}')
    return F.binary_cross_entropy_with_logits(logits, target.to(logits.dtype))
