"""
Two-level 3D region proposal network: small anchors on F2, large anchors on F3 (both stride 4).

Box deltas (paper eq. 1): ``d_xyz = (c - c_anchor) / s_anchor``, ``d_whl = ln(s / s_anchor)``
with centres ``c`` and sizes ``s`` in voxels. Objectness is two logits per anchor (negative,
positive); the positive-minus-negative difference is the objectness logit.
"""

import math

import torch
from torch import nn

from revealnet_core.geometry.boxes import box_iou, nms_3d
from revealnet_core.model.backbone import conv_norm_relu

_MAX_LOG_RATIO = math.log(1000.0 / 16)


def encode_deltas(boxes: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """Deltas ``(N, 6)`` that turn ``reference`` boxes ``(N, 6)`` into ``boxes`` ``(N, 6)``."""
    ref_size = (reference[:, 3:] - reference[:, :3]).clamp(min=1e-3)
    ref_ctr = 0.5 * (reference[:, 3:] + reference[:, :3])
    size = (boxes[:, 3:] - boxes[:, :3]).clamp(min=1e-3)
    ctr = 0.5 * (boxes[:, 3:] + boxes[:, :3])
    return torch.cat([(ctr - ref_ctr) / ref_size, torch.log(size / ref_size)], dim=1)


def decode_deltas(deltas: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`encode_deltas`: boxes ``(N, 6)`` from deltas and reference boxes."""
    ref_size = reference[:, 3:] - reference[:, :3]
    ref_ctr = 0.5 * (reference[:, 3:] + reference[:, :3])
    ctr = ref_ctr + deltas[:, :3] * ref_size
    size = ref_size * torch.exp(deltas[:, 3:].clamp(max=_MAX_LOG_RATIO))
    return torch.cat([ctr - 0.5 * size, ctr + 0.5 * size], dim=1)


def grid_anchors(feature_dims, stride: int, sizes_vox: torch.Tensor) -> torch.Tensor:
    """
    Anchor boxes ``(X * Y * Z * A, 6)`` in input voxels, ordered ``(x, y, z, anchor)``.

    The anchors of feature cell ``i`` are centred at ``(i + 0.5) * stride``.
    """
    axes = [
        (torch.arange(int(n), device=sizes_vox.device, dtype=torch.float32) + 0.5) * stride
        for n in feature_dims
    ]
    ctr = torch.stack(torch.meshgrid(*axes, indexing='ij'), dim=-1).reshape(-1, 1, 3)
    half = 0.5 * sizes_vox.float().reshape(1, -1, 3)
    return torch.cat([ctr - half, ctr + half], dim=-1).reshape(-1, 6)


class RPNLevel(nn.Module):
    """3x3x3 conv -> IN -> ReLU, then 1x1 convs to ``2A`` objectness and ``6A`` deltas."""

    def __init__(self, in_channels: int, channels: int, num_anchors: int):
        super().__init__()
        self.num_anchors = num_anchors
        self.conv = conv_norm_relu(in_channels, channels, 3)
        self.objectness = nn.Conv3d(channels, 2 * num_anchors, 1)
        self.deltas = nn.Conv3d(channels, 6 * num_anchors, 1)
        nn.init.normal_(self.objectness.weight, std=0.01)
        nn.init.zeros_(self.objectness.bias)
        nn.init.normal_(self.deltas.weight, std=0.001)
        nn.init.zeros_(self.deltas.bias)

    def forward(self, feature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(1, C, X, Y, Z)`` -> objectness logits ``(N,)`` and deltas ``(N, 6)``, N = XYZA."""
        A = self.num_anchors
        h = self.conv(feature)
        logits = self.objectness(h)[0].reshape(A, 2, *h.shape[2:]).permute(2, 3, 4, 0, 1)
        deltas = self.deltas(h)[0].reshape(A, 6, *h.shape[2:]).permute(2, 3, 4, 0, 1)
        logits = logits.reshape(-1, 2)
        return logits[:, 1] - logits[:, 0], deltas.reshape(-1, 6)


class RPN(nn.Module):
    """
    Region proposals from F2 (small anchors) and F3 (large anchors).

    ``forward(features)`` returns anchors ``(N, 6)``, objectness logits ``(N,)``, deltas
    ``(N, 6)`` and the level ``(N,)`` (0 = F2, 1 = F3) of all anchors of both levels.
    """

    def __init__(
        self,
        in_channels: int,
        channels: int,
        anchors_small: torch.Tensor,
        anchors_large: torch.Tensor,
        stride: int = 4,
    ):
        super().__init__()
        self.stride = stride
        self.register_buffer('anchors_small', anchors_small.float().reshape(-1, 3))
        self.register_buffer('anchors_large', anchors_large.float().reshape(-1, 3))
        self.small = (
            RPNLevel(in_channels, channels, len(anchors_small)) if len(anchors_small) else None
        )
        self.large = (
            RPNLevel(in_channels, channels, len(anchors_large)) if len(anchors_large) else None
        )

    def forward(self, f2: torch.Tensor, f3: torch.Tensor):
        anchors, logits, deltas, levels = [], [], [], []
        for level, (head, feature, sizes) in enumerate(
            [(self.small, f2, self.anchors_small), (self.large, f3, self.anchors_large)]
        ):
            if head is None:
                continue
            lg, dl = head(feature)
            anchors.append(grid_anchors(feature.shape[2:], self.stride, sizes))
            logits.append(lg)
            deltas.append(dl)
            levels.append(torch.full_like(lg, level, dtype=torch.long))
        return torch.cat(anchors), torch.cat(logits), torch.cat(deltas), torch.cat(levels)


def match_anchors(
    anchors: torch.Tensor, gt_boxes: torch.Tensor, positive_iou: float, negative_iou: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """
    Objectness labels for anchors.

    Returns:
        labels ``(N,)`` long: 1 positive (IoU >= positive_iou, or the best anchor of a ground
        truth box), 0 negative (max IoU < negative_iou), -1 ignored; and the index ``(N,)`` of
        each anchor's best ground-truth box (0 when there are none).
    """
    N = anchors.shape[0]
    labels = torch.zeros(N, dtype=torch.long, device=anchors.device)
    if gt_boxes.shape[0] == 0:
        return labels, torch.zeros_like(labels)
    iou = box_iou(anchors, gt_boxes)  # (N, G)
    best_iou, best_gt = iou.max(dim=1)
    labels[(best_iou >= negative_iou) & (best_iou < positive_iou)] = -1
    labels[best_iou >= positive_iou] = 1
    gt_best = iou.max(dim=0).values  # (G,)
    is_best = (iou == gt_best[None, :]) & (gt_best[None, :] > 0)
    rows, cols = torch.nonzero(is_best, as_tuple=True)
    labels[rows] = 1
    best_gt[rows] = cols
    return labels, best_gt


def sample_labels(
    labels: torch.Tensor,
    batch_size: int,
    positive_fraction: float,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Indices of a random subset: at most ``batch_size * positive_fraction`` positives."""
    pos = torch.nonzero(labels == 1, as_tuple=False)[:, 0]
    neg = torch.nonzero(labels == 0, as_tuple=False)[:, 0]
    n_pos = min(pos.numel(), int(batch_size * positive_fraction))
    n_neg = min(neg.numel(), batch_size - n_pos)
    perm_pos = torch.randperm(pos.numel(), generator=generator)[:n_pos].to(pos.device)
    perm_neg = torch.randperm(neg.numel(), generator=generator)[:n_neg].to(neg.device)
    return torch.cat([pos[perm_pos], neg[perm_neg]])


def select_proposals(
    anchors: torch.Tensor,
    logits: torch.Tensor,
    deltas: torch.Tensor,
    dims,
    pre_nms: int,
    post_nms: int,
    nms_iou: float,
    min_size_vox: float = 1.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """
    Decode the top-scoring anchors, clip them to ``[0, dims]``, drop tiny boxes, apply 3D NMS.

    Returns:
        boxes ``(P, 6)`` in voxels (no gradient) and their objectness probabilities ``(P,)``.
    """
    with torch.no_grad():
        k = min(pre_nms, logits.numel())
        scores, order = logits.topk(k)
        boxes = decode_deltas(deltas[order], anchors[order])
        hi = torch.as_tensor([float(d) for d in dims], device=boxes.device).repeat(2)
        boxes = torch.minimum(boxes.clamp(min=0), hi)
        size = boxes[:, 3:] - boxes[:, :3]
        keep = (size >= min_size_vox).all(dim=1)
        boxes, scores = boxes[keep], scores[keep]
        keep = nms_3d(boxes, scores, nms_iou, max_keep=post_nms)
        return boxes[keep], torch.sigmoid(scores[keep])
