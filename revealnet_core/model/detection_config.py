"""
Post-processing of the network's detections: one frozen config, the single source of its defaults.

:meth:`RevealNet.detect <revealnet_core.model.revealnet.RevealNet.detect>` takes a
:class:`DetectionConfig`; the predictor's ``InferenceConfig.detection`` is one, so the defaults
here are what the node, the replay tool, the demo and ``bench/model.py`` run. Every setting is
live: it is read at each call, so a changed value applies from the next completion on.
Importing this module needs no torch.
"""

from dataclasses import dataclass

from revealnet_core.settings import setting, validate


@dataclass(frozen=True)
class DetectionConfig:
    """How detections are thresholded, suppressed, boxed, scored and completed."""

    score_threshold: float = setting(
        0.5,
        'Detections scoring below this are dropped. A score is the class probability (times '
        'the mean occupancy probability of the completed shape with mask_scoring; averaged '
        'over the passes with augmentations > 1).',
        low=0.0,
        high=1.0,
        live=True,
    )
    nms_iou: float = setting(
        0.3,
        'Of two detections of the same class whose boxes overlap by at least this IoU, only the '
        'higher-scoring one is kept (lower = fewer duplicates, but touching objects may merge).',
        low=0.0,
        high=1.0,
        live=True,
    )
    max_objects: int = setting(
        64,
        'Most objects reported per completion (the highest-scoring ones).',
        low=1,
        high=1000,
        live=True,
    )
    mask_box_weight: float = setting(
        0.75,
        "Final box = (1 - w) x the regressed box + w x the box of the object's completed shape; "
        '0 keeps the regressed box.',
        low=0.0,
        high=1.0,
        live=True,
    )
    mask_scoring: bool = setting(
        True,
        "Multiply a detection's class probability by the mean occupancy probability of its "
        'completed shape, so that well-completed objects score higher.',
        live=True,
    )
    recomplete: bool = setting(
        True,
        'Complete each object a second time inside its blended box (needs mask_box_weight > 0): '
        'the first completion, cropped at the regressed box, can cut off part of the object.',
        live=True,
    )

    def __post_init__(self):
        validate(self)
