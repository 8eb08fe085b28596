"""
:class:`TrainConfig`: every training setting and its default, in one frozen dataclass.

No torch import here, so that ``revealnet train --help`` can show the defaults without loading
the network.
"""

from dataclasses import dataclass

from revealnet_core.model.config import ModelConfig


@dataclass(frozen=True)
class TrainConfig:
    """
    Settings of one training run (the model's own settings are in :class:`ModelConfig`).

    Stored as a dict in every checkpoint (``train_config``, with the resolved optimizer name and
    learning rate). Steps count optimizer updates (one crop per process and step).
    """

    steps: int = 20000  # total steps of the run, a resumed one included
    # 'sgd' (the paper: lr 0.005, momentum 0.9) or 'adam'. None picks adam for 'lite': with one
    # small crop per step on a CPU, SGD at the paper's rate needs ~10x more steps to get the
    # completion head off the ground, Adam (lr 1e-3) converges within a CPU-hour budget.
    optimizer: str | None = None
    lr: float | None = None  # None: 0.005 for sgd, 0.001 for adam
    # On resume, an explicit ``lr`` restarts at that rate (else the saved rate goes on).
    momentum: float = 0.9  # SGD only
    weight_decay: float = 0.0  # L2 factor of the optimizer
    lr_decay_steps: int = 100_000  # step decay (paper: x0.1 every 100k of 200k steps)
    lr_decay_gamma: float = 0.1  # factor of each decay
    grad_clip: float = 10.0  # max global gradient L2 norm; <= 0: no clipping
    checkpoint_every_s: float = 300.0  # wall-clock seconds between two saves of last.pt
    log_every: int = 10  # a log.csv row every this many steps (and at every validation)
    val_every: int = 500  # validation every this many steps (and at the last one)
    val_crops: int = 8  # fixed validation crops
    seed: int = 0  # model init, anchors k-means, crops, per-step torch seeds
    num_workers: int = 1  # DataLoader worker processes sampling crops (0: in the main one)
    # Replaces the model configuration's completion_iou_loss_weight (new or resumed run); None
    # keeps it. Stored in the checkpoint's configuration like every model field.
    completion_iou_loss_weight: float | None = None
    # Compute precision: 'fp32', 'bf16' (the colour encoder and backbone under autocast in
    # channels_last_3d; heads, fp32 master weights, optimizer and losses in fp32) or 'auto'
    # (bf16 where the device runs it natively). Checkpoints are fp32 either way, so a run may
    # change it on resume. fp32 by default: the shipped weights were trained in fp32.
    precision: str = 'fp32'

    def optimizer_name(self, model_config: ModelConfig) -> str:
        """``'sgd'`` or ``'adam'``: :attr:`optimizer`, else adam for ``lite``, sgd otherwise."""
        name = self.optimizer or ('adam' if model_config.name == 'lite' else 'sgd')
        if name not in ('sgd', 'adam'):
            raise ValueError(f"optimizer must be 'sgd' or 'adam', got {name!r}")
        return name

    def learning_rate(self, model_config: ModelConfig) -> float:
        """The initial learning rate: :attr:`lr`, else 0.005 for sgd and 0.001 for adam."""
        if self.lr is not None:
            return self.lr
        return 0.005 if self.optimizer_name(model_config) == 'sgd' else 0.001


@dataclass(frozen=True)
class HeadTrainConfig:
    """
    Settings of a retraining of the completion head alone on a frozen network
    (:mod:`revealnet_core.training.completion_head`: the cache of crops, then the training).
    """

    factorised: bool = True  # the new head's kernels above 3 factorised (ModelConfig field)
    channels: int = 0  # the new head's width (ModelConfig.completion_channels); 0: the source's
    crops_per_scene: int = 2  # augmented crops of each training scene in the cache
    match_iou: float = 0.5  # a detection with this IoU to a GT box is completed against it
    max_unmatched: int = 2  # detections of no object kept per crop (teacher target only)
    steps: int = 3000
    boxes_per_step: int = 8
    lr: float = 1e-3
    lr_decay_steps: int = 1500  # x0.1 every this many steps
    distill_weight: float = 0.5  # loss = (1 - w) * GT loss + w * teacher BCE (GT-less: teacher)
    val_every: int = 250
    checkpoint_every_s: float = 120.0
    seed: int = 0

    def __post_init__(self):
        if not 0.0 <= self.distill_weight <= 1.0:
            raise ValueError(f'distill_weight must be in [0, 1], got {self.distill_weight}')
        if self.channels < 0 or self.channels == 1:
            raise ValueError(f"channels must be 0 (the source's) or >= 2, got {self.channels}")
        if self.crops_per_scene < 1 or self.boxes_per_step < 1 or self.steps < 1:
            raise ValueError('crops_per_scene, boxes_per_step and steps must be >= 1')
