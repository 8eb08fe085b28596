"""
Axis-aligned 3D boxes as ``(*, 6)`` tensors ``(min_x, min_y, min_z, max_x, max_y, max_z)``.

Units are whatever the caller uses (voxels inside the model, metres at the API).
"""

import torch


def box_volume(boxes: torch.Tensor) -> torch.Tensor:
    """Volumes ``(*,)``; inverted boxes have volume 0."""
    extent = (boxes[..., 3:] - boxes[..., :3]).clamp(min=0)
    return extent.prod(dim=-1)


def box_iou(boxes_a: torch.Tensor, boxes_b: torch.Tensor) -> torch.Tensor:
    """
    Pairwise IoU between ``(N, 6)`` and ``(M, 6)`` boxes.

    Returns:
        ``(N, M)`` IoU in [0, 1]; pairs whose union is empty get 0.
    """
    if boxes_a.shape[-1] != 6 or boxes_b.shape[-1] != 6:
        raise ValueError(
            f'boxes must have shape (N, 6), got {tuple(boxes_a.shape)} and {tuple(boxes_b.shape)}'
        )
    lo = torch.maximum(boxes_a[:, None, :3], boxes_b[None, :, :3])
    hi = torch.minimum(boxes_a[:, None, 3:], boxes_b[None, :, 3:])
    inter = (hi - lo).clamp(min=0).prod(dim=-1)
    union = box_volume(boxes_a)[:, None] + box_volume(boxes_b)[None, :] - inter
    return torch.where(union > 0, inter / union.clamp(min=1e-12), torch.zeros_like(inter))


def nms_3d(
    boxes: torch.Tensor, scores: torch.Tensor, iou_threshold: float, max_keep: int | None = None
) -> torch.Tensor:
    """
    Greedy non-maximum suppression.

    Args:
        boxes: ``(N, 6)``.
        scores: ``(N,)``; higher is kept first (ties keep the lower index first).
        iou_threshold: a box is suppressed when its IoU with a kept box is above this.
        max_keep: stop after this many kept boxes.

    Returns:
        ``(K,)`` long indices into ``boxes``, by decreasing score.
    """
    if boxes.shape[0] != scores.shape[0]:
        raise ValueError(f'{boxes.shape[0]} boxes but {scores.shape[0]} scores')
    order = torch.argsort(scores, descending=True, stable=True)
    if order.numel() == 0:
        return order
    # One kept box against the boxes still in the running at a time: O(kept x N) work instead
    # of the full N x N IoU matrix (2000 RPN proposals of which at most 128 are kept).
    sorted_boxes = boxes[order].detach().cpu()
    volumes = box_volume(sorted_boxes)
    remaining = torch.arange(order.numel())
    keep = []
    while remaining.numel():
        i = remaining[0]
        keep.append(int(i))
        if max_keep is not None and len(keep) >= max_keep:
            break
        rest = remaining[1:]
        lo = torch.maximum(sorted_boxes[i, :3], sorted_boxes[rest, :3])
        hi = torch.minimum(sorted_boxes[i, 3:], sorted_boxes[rest, 3:])
        inter = (hi - lo).clamp(min=0).prod(dim=-1)
        union = volumes[i] + volumes[rest] - inter
        iou = torch.where(union > 0, inter / union.clamp(min=1e-12), torch.zeros_like(inter))
        remaining = rest[iou <= iou_threshold]
    return order[torch.tensor(keep, dtype=torch.long, device=boxes.device)]
