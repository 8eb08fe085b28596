"""
RevealNet assembled from its parts (detectron2 style: the parts are passed in).

``build_model(config, anchors_vox)`` translates a :class:`ModelConfig` into the parts. The model
works on one scene or crop at a time, ``x: (1, 2, X, Y, Z)`` of any size: it pads to a multiple
of the stride (unobserved voxels: tsdf -3, known 0) and crops the results back. Boxes are in
input-voxel coordinates ``(min_xyz, max_xyz)``, voxel ``i`` spanning ``[i, i + 1)``.
"""

from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn
import torch.nn.functional as F

from revealnet_core.fusion.surface import observed_surface
from revealnet_core.geometry.boxes import box_iou, nms_3d
from revealnet_core.model import losses as L
from revealnet_core.model.anchors import split_anchors
from revealnet_core.model.backbone import Backbone
from revealnet_core.model.color import back_project, ColorEncoder, ColorViews, surface_candidates
from revealnet_core.model.config import ModelConfig
from revealnet_core.model.detection_config import DetectionConfig
from revealnet_core.model.heads import box_crop_bounds, ClassificationHead, CompletionHead
from revealnet_core.model.instance_completion import complete_detections, PassFeatures
from revealnet_core.model.precision import autocast, kernel_shape_multiple, memory_format
from revealnet_core.model.roi import roi_pool_3d
from revealnet_core.model.rpn import (
    decode_deltas,
    encode_deltas,
    match_anchors,
    RPN,
    sample_labels,
    select_proposals,
)

LOSS_NAMES = ('objectness', 'box', 'class', 'completion', 'proxy')


@dataclass
class Targets:
    """Ground truth of one crop: boxes ``(G, 6)`` voxels, classes ``(G,)``, ``(G, X, Y, Z)``."""

    boxes_vox: torch.Tensor
    classes: torch.Tensor
    complete: torch.Tensor


@dataclass
class BoxDetections:
    """
    Boxes of one pass before completion, in input-voxel coordinates: boxes_vox ``(K, 6)``
    float64, scores ``(K,)`` float64 (class probabilities), classes ``(K,)`` int64.
    """

    boxes_vox: np.ndarray
    scores: np.ndarray
    classes: np.ndarray

    def __len__(self) -> int:
        return int(self.scores.shape[0])

    def take(self, index: np.ndarray) -> 'BoxDetections':
        """The detections ``index`` (an index or bool array)."""
        return BoxDetections(self.boxes_vox[index], self.scores[index], self.classes[index])


@dataclass
class Detections:
    """
    Detections of one scene, in input-voxel coordinates.

    boxes_vox ``(K, 6)``, scores ``(K,)``, classes ``(K,)``; masks: per detection a bool
    ``(dx, dy, dz)`` occupancy whose voxel (0, 0, 0) is input voxel ``offsets[k]`` ``(3,)``;
    mask_probs: the completion head's occupancy probabilities of the same crops (``masks`` is
    ``mask_probs > 0.5``; empty for the 'no completion' ablation).
    """

    boxes_vox: torch.Tensor
    scores: torch.Tensor
    classes: torch.Tensor
    masks: list[torch.Tensor]
    offsets: list[list[int]]
    mask_probs: list[torch.Tensor] = field(default_factory=list)


class RevealNet(nn.Module):
    """Colour encoder + back-projection, backbone, RPN, classification and completion heads."""

    def __init__(
        self,
        config: ModelConfig,
        backbone: Backbone,
        rpn: RPN,
        box_head: ClassificationHead,
        completion_head: CompletionHead | None = None,
        color_encoder: ColorEncoder | None = None,
    ):
        super().__init__()
        self.config = config
        self.backbone = backbone
        self.rpn = rpn
        self.box_head = box_head
        self.completion_head = completion_head
        self.color_encoder = color_encoder
        shapes = backbone.output_shape()
        self.stride = shapes['f2'][1]
        self.large_vox = config.large_anchor_m / config.voxel_size_m

    # ---------------------------------------------------------------- features
    def features(
        self,
        x: torch.Tensor,
        views: ColorViews | None = None,
        compute_dtype: torch.dtype = torch.float32,
        training_layout: bool = False,
    ) -> dict:
        """
        Backbone feature maps of the padded input (see :meth:`Backbone.forward`), fp32.

        With ``compute_dtype`` bf16 the 2D colour encoder and the backbone run under autocast in
        ``channels_last_3d``; the back-projection (index operations) stays fp32. With
        ``training_layout`` (the training forward) fp32 inputs are also in
        ``precision.memory_format``'s layout: on CPUs without AVX-512 oneDNN's fp32 convolution
        backward is faster in ``channels_last_3d`` (1.0 -> 0.44 s for the backbone's
        full-resolution 3^3 convolution of a 96 x 96 x 48 crop on an AVX2 AMD EPYC).
        """
        if x.ndim != 5 or x.shape[:2] != (1, 2):
            raise ValueError(f'x must be (1, 2, X, Y, Z), got {tuple(x.shape)}')
        dims = x.shape[2:]
        pad = [(-n) % self.stride for n in dims]
        amp = compute_dtype != torch.float32
        color = None
        if self.color_encoder is not None:
            C = self.color_encoder.out_channels
            if views is not None and len(views) > 0:
                candidates = surface_candidates(
                    x[0, 0], x[0, 1] > 0.5, self.config.surface_band_vox
                )
                feat2d = views.image_features
                if feat2d is None:
                    feat2d = self.encode_images(views.images.to(x.device), compute_dtype)
                color = back_project(feat2d, views, candidates, self.config.depth_tolerance_vox)[
                    None
                ]
            else:
                color = x.new_zeros(1, C, *dims)
            color = F.pad(color, (0, pad[2], 0, pad[1], 0, pad[0]))
        geo = F.pad(x[:, :1], (0, pad[2], 0, pad[1], 0, pad[0]), value=-3.0)
        known = F.pad(x[:, 1:], (0, pad[2], 0, pad[1], 0, pad[0]), value=0.0)
        inputs = torch.cat([geo, known], dim=1)
        if not amp and not training_layout:
            return self.backbone(inputs, color)
        fmt = memory_format(compute_dtype, inputs.device)
        inputs = inputs.contiguous(memory_format=fmt)
        if color is not None:
            color = color.contiguous(memory_format=fmt)
        if not amp:
            return self.backbone(inputs, color)
        with autocast(compute_dtype, x.device):
            feats = self.backbone(inputs, color)
        return {k: v.float().contiguous() for k, v in feats.items()}

    def encode_images(
        self, images: torch.Tensor, compute_dtype: torch.dtype = torch.float32
    ) -> torch.Tensor:
        """2D colour features ``(V, C, H / 4, W / 4)`` fp32 of ``(V, 3, H, W)`` images."""
        if self.color_encoder is None:
            raise ValueError('this model has no colour encoder (use_color is off)')
        with autocast(compute_dtype, images.device):
            return self.color_encoder(images).float()

    def _pool(self, feats: dict, boxes: torch.Tensor) -> torch.Tensor:
        """RoI features ``(N, C, 4, 4, 4)``: F3 for large boxes (any axis > 1.125 m), else F2."""
        large = ((boxes[:, 3:] - boxes[:, :3]) > self.large_vox).any(dim=1)
        s = self.config.roi_size
        pooled = feats['f2'].new_zeros(boxes.shape[0], feats['f2'].shape[1], s, s, s)
        for mask, name in ((~large, 'f2'), (large, 'f3')):
            if mask.any():
                pooled[mask] = roi_pool_3d(feats[name], boxes[mask], self.stride, s)
        return pooled

    # ---------------------------------------------------------------- training
    def forward(
        self,
        x: torch.Tensor,
        views: ColorViews | None,
        targets: Targets,
        generator: torch.Generator | None = None,
        compute_dtype: torch.dtype = torch.float32,
    ) -> dict[str, torch.Tensor]:
        """
        Training losses of one crop.

        Returns ``{'objectness', 'box', 'class', 'completion', 'proxy', 'total'}`` scalars
        (disabled parts give 0) plus ``'num_completion'`` (boxes that trained the completion).
        ``compute_dtype`` bf16 runs the colour encoder, the backbone (:meth:`features`) and the
        completion head under autocast; the RPN, the classification head, anchor matching,
        sampling, box encoding and the losses stay fp32, as in :meth:`detect`, and so do the
        weights.
        """
        cfg = self.config
        dims = tuple(x.shape[2:])
        gt = targets.boxes_vox.to(x.device).float().reshape(-1, 6)
        gt_cls = targets.classes.to(x.device).long().reshape(-1)
        complete = targets.complete.to(x.device).bool()
        if complete.shape != (gt.shape[0], *dims):
            raise ValueError(
                f'targets.complete must be ({gt.shape[0]}, {dims}), got {tuple(complete.shape)}'
            )
        feats = self.features(x, views, compute_dtype, training_layout=True)
        out = {}
        # RPN.
        anchors, logits, deltas, _ = self.rpn(feats['f2'], feats['f3'])
        labels, match = match_anchors(anchors, gt, cfg.rpn_positive_iou, cfg.rpn_negative_iou)
        idx = sample_labels(labels, cfg.rpn_batch_size, 0.5, generator)
        out['objectness'] = L.objectness_loss(logits[idx], labels[idx])
        pos = idx[labels[idx] == 1]
        rpn_box = L.box_loss(deltas[pos], encode_deltas(gt[match[pos]], anchors[pos]))
        proposals, _ = select_proposals(
            anchors,
            logits,
            deltas,
            dims,
            cfg.rpn_pre_nms_train,
            cfg.rpn_post_nms_train,
            cfg.rpn_nms_iou,
        )
        # Classification and box refinement on sampled proposals plus the GT boxes.
        rois = torch.cat([proposals, gt])
        if gt.shape[0]:
            roi_iou, roi_gt = box_iou(rois, gt).max(dim=1)
        else:
            roi_iou = rois.new_zeros(rois.shape[0])
            roi_gt = torch.zeros(rois.shape[0], dtype=torch.long, device=x.device)
        positive = roi_iou >= cfg.cls_positive_iou
        sel = sample_labels(
            positive.long(), cfg.cls_batch_size, cfg.cls_positive_fraction, generator
        )
        cls_logits, cls_deltas = self.box_head(self._pool(feats, rois[sel]))
        cls_labels = torch.where(
            positive[sel],
            gt_cls[roi_gt[sel]] if gt.shape[0] else roi_gt[sel],
            torch.full_like(roi_gt[sel], cfg.num_classes),
        )
        out['class'] = L.classification_loss(cls_logits, cls_labels)
        p = torch.nonzero(positive[sel], as_tuple=False)[:, 0]
        refine = cls_deltas[p, cls_labels[p]]
        refine_box = L.box_loss(refine, encode_deltas(gt[roi_gt[sel][p]], rois[sel][p]))
        out['box'] = rpn_box + refine_box
        # Instance completion on GT boxes plus proposals with IoU >= 0.5 (paper section 5.2).
        out['completion'] = x.new_zeros(())
        num_completion = 0
        if self.completion_head is not None and gt.shape[0]:
            prop_iou, prop_gt = (
                box_iou(proposals, gt).max(dim=1)
                if proposals.shape[0]
                else (proposals.new_zeros(0), roi_gt[:0])
            )
            good = torch.nonzero(prop_iou >= cfg.completion_iou, as_tuple=False)[:, 0]
            gt_order = torch.randperm(gt.shape[0], generator=generator).to(x.device)
            prop_order = good[torch.randperm(good.numel(), generator=generator).to(x.device)]
            boxes = torch.cat([gt[gt_order], proposals[prop_order]])[: cfg.completion_max_boxes]
            which = torch.cat([gt_order, prop_gt[prop_order]])[: cfg.completion_max_boxes]
            multiple = kernel_shape_multiple(compute_dtype, x.device)
            with autocast(compute_dtype, x.device):
                preds = self.completion_head(feats['f5'], boxes, gt_cls[which], dims, multiple)
            preds = [(p.float(), lo) for p, lo in preds]
            targets_c = [
                complete[
                    g,
                    lo[0] : lo[0] + p.shape[0],
                    lo[1] : lo[1] + p.shape[1],
                    lo[2] : lo[2] + p.shape[2],
                ]
                for g, (p, lo) in zip(which.tolist(), preds)
            ]
            out['completion'] = L.completion_loss(
                [p for p, _ in preds], targets_c, cfg.completion_iou_loss_weight
            )
            num_completion = len(preds)
        # Scene-level proxy completion on F5.
        proxy = feats['proxy'][0, 0, : dims[0], : dims[1], : dims[2]]
        union = complete.any(dim=0) if gt.shape[0] else torch.zeros_like(proxy, dtype=torch.bool)
        out['proxy'] = L.proxy_loss(proxy, union)
        total = out['objectness'] + out['box'] + out['class']
        if cfg.use_completion:
            total = total + out['completion']
        if cfg.use_proxy_loss:
            total = total + out['proxy']
        else:
            total = total + 0.0 * out['proxy']  # keeps the proxy conv in the graph for DDP
        out['total'] = total
        out['num_completion'] = torch.tensor(float(num_completion))
        return out

    # ---------------------------------------------------------------- inference
    @torch.no_grad()
    def detect_boxes(
        self,
        x: torch.Tensor,
        views: ColorViews | None = None,
        config: DetectionConfig = DetectionConfig(),
        compute_dtype: torch.dtype = torch.float32,
    ) -> tuple[BoxDetections, dict]:
        """
        The first stage of :meth:`detect`: boxes, scores and classes of one scene, and its
        feature maps (:meth:`features`; ``'f5'`` feeds the completion).

        Detections scoring below ``score_threshold`` (the class probability) or under one voxel
        on an axis are dropped and class-wise NMS at ``nms_iou`` keeps at most ``max_objects``.
        The RPN, the classification head, decoding and NMS run in fp32.
        """
        cfg = self.config
        dims = tuple(x.shape[2:])
        feats = self.features(x, views, compute_dtype)
        anchors, logits, deltas, _ = self.rpn(feats['f2'], feats['f3'])
        proposals, _ = select_proposals(
            anchors,
            logits,
            deltas,
            dims,
            cfg.rpn_pre_nms_test,
            cfg.rpn_post_nms_test,
            cfg.rpn_nms_iou,
        )
        cls_logits, cls_deltas = self.box_head(self._pool(feats, proposals))
        probs = torch.softmax(cls_logits, dim=1)[:, : cfg.num_classes]
        scores, classes = probs.max(dim=1) if probs.shape[0] else (probs[:, 0], probs[:, 0].long())
        refined = decode_deltas(cls_deltas[torch.arange(classes.numel()), classes], proposals)
        hi = torch.as_tensor([float(d) for d in dims], device=x.device).repeat(2)
        refined = torch.minimum(refined.clamp(min=0), hi)
        big_enough = ((refined[:, 3:] - refined[:, :3]) >= 1).all(dim=1)
        ok = (scores >= config.score_threshold) & big_enough
        refined, scores, classes = refined[ok], scores[ok], classes[ok]
        # Class-wise NMS: shift each class far apart along x so boxes of different classes
        # never overlap.
        shift = (classes.float() * (max(dims) + 10.0))[:, None]
        keep = nms_3d(
            refined + torch.cat([shift, shift.new_zeros(shift.shape[0], 2)] * 2, 1),
            scores,
            config.nms_iou,
            max_keep=config.max_objects,
        )
        boxes = BoxDetections(
            refined[keep].cpu().numpy().astype(np.float64),
            scores[keep].cpu().numpy().astype(np.float64),
            classes[keep].cpu().numpy().astype(np.int64),
        )
        return boxes, feats

    @torch.no_grad()
    def detect(
        self,
        x: torch.Tensor,
        views: ColorViews | None = None,
        config: DetectionConfig = DetectionConfig(),
        compute_dtype: torch.dtype = torch.float32,
    ) -> Detections:
        """
        Detect and complete the objects of one scene: :meth:`detect_boxes`, then
        :func:`revealnet_core.model.instance_completion.complete_detections` on its F5.

        ``config`` sets the post-processing; its defaults are the predictor's. With the
        completion head, each final box is ``(1 - mask_box_weight) * regressed box +
        mask_box_weight * box of its completed mask`` (an empty mask keeps the regressed box).
        With ``mask_scoring`` a detection's score is its class probability times the mean
        occupancy probability of its mask's voxels (0 for an empty mask), and detections below
        ``score_threshold`` after that are dropped. With ``recomplete`` (and ``mask_box_weight >
        0``) the completion head runs a second time, on the boxes moved towards their first
        masks, and those second masks are the output (the final box is blended with the second
        mask's box; the scores stay those of the first pass): the first crop, from a regressed
        box, can cut off part of the object.

        ``compute_dtype`` bf16 runs the colour encoder, the backbone (:meth:`features`) and the
        completion head in bf16 (:mod:`revealnet_core.model.precision`); the RPN, the
        classification head, decoding, NMS and thresholds stay fp32.
        """
        dims = tuple(x.shape[2:])
        boxes, feats = self.detect_boxes(x, views, config, compute_dtype)
        if self.completion_head is not None and self.config.use_completion:
            done = complete_detections(
                self.completion_head,
                boxes.boxes_vox,
                boxes.scores,
                boxes.classes,
                [PassFeatures.identity(feats['f5'], dims)],
                config,
                compute_dtype,
            )
            probs = [torch.from_numpy(p).to(x.device) for p in done.probs]
            return Detections(
                torch.from_numpy(done.boxes_vox).float().to(x.device),
                torch.from_numpy(done.scores).float().to(x.device),
                torch.from_numpy(done.classes).to(x.device),
                [p > 0.5 for p in probs],
                [[int(v) for v in lo] for lo in done.offsets],
                probs,
            )
        # 'No completion' ablation: the object is its observed surface inside the box.
        surface = torch.from_numpy(
            observed_surface(x[0, 0].cpu().numpy(), x[0, 1].cpu().numpy() > 0.5)
        ).to(x.device)
        refined = torch.from_numpy(boxes.boxes_vox).float().to(x.device)
        masks, offsets = [], []
        for box in refined:
            lo, hi_b = box_crop_bounds(box, dims)
            masks.append(surface[lo[0] : hi_b[0], lo[1] : hi_b[1], lo[2] : hi_b[2]].clone())
            offsets.append(lo)
        return Detections(
            refined,
            torch.from_numpy(boxes.scores).float().to(x.device),
            torch.from_numpy(boxes.classes).to(x.device),
            masks,
            offsets,
        )


def build_model(config: ModelConfig, anchors_vox) -> RevealNet:
    """Assemble a :class:`RevealNet` from a configuration and ``(A, 3)`` anchor sizes (voxels)."""
    anchors = np.asarray(anchors_vox, dtype=np.float32)
    small, large = split_anchors(anchors, config.voxel_size_m, config.large_anchor_m)
    color_channels = config.color_feature_channels if config.use_color else 0
    backbone = Backbone(
        config.stream_channels,
        config.encoder_channels,
        config.decoder_channels,
        config.f5_channels,
        color_channels,
    )
    shapes = backbone.output_shape()
    rpn = RPN(
        shapes['f2'][0],
        config.rpn_channels,
        torch.from_numpy(anchors[small]),
        torch.from_numpy(anchors[large]),
        stride=shapes['f2'][1],
    )
    box_head = ClassificationHead(
        shapes['f2'][0] * config.roi_size**3, config.mlp_channels, config.num_classes
    )
    completion = (
        CompletionHead(
            shapes['f5'][0],
            config.completion_channels,
            config.num_classes,
            config.completion_kernels,
            config.completion_margin_vox,
            config.completion_factorised,
        )
        if config.use_completion
        else None
    )
    encoder = (
        ColorEncoder(config.color_hidden_channels, config.color_feature_channels)
        if config.use_color
        else None
    )
    return RevealNet(config, backbone, rpn, box_head, completion, encoder)
