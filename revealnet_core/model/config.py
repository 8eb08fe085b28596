"""
Configuration of the network: one frozen dataclass, two named configurations.

``paper`` follows the appendix tables of the paper (32-channel geometry and colour streams,
128-channel F2 / F3, 32-channel F5, 256-channel RPN, a 256-128-128 MLP, a 128-channel colour
encoder). ``lite`` keeps every layer but with fewer channels, so that it trains on a 2-core CPU
(about 0.6 M parameters, a ~2.5 MB weights file).
"""

from dataclasses import asdict, dataclass, fields, replace

from revealnet_core.classes import NUM_CLASSES


@dataclass(frozen=True)
class ModelConfig:
    """All sizes of the network and the settings of its training-time samplers."""

    name: str = 'lite'
    num_classes: int = NUM_CLASSES
    voxel_size_m: float = 0.0469
    # Ablation switches (paper Tables 1-3).
    use_color: bool = True  # colour stream; False = geometry only ('no color')
    use_proxy_loss: bool = True  # scene-level completion loss on F5 ('no proxy')
    use_completion: bool = True  # instance completion head ('no completion')
    # Colour: 2D encoder (RGB 160 x 120 -> stride 4 feature map) and back-projection.
    color_hidden_channels: tuple[int, ...] = (16, 16)
    color_feature_channels: int = 16  # paper: 128 (3D-SIS's ENet features)
    depth_tolerance_vox: float = 1.0  # |voxel camera depth - frame depth| <= this * voxel
    surface_band_vox: float = 1.5  # only voxels with known |tsdf| < this are projected
    # Backbone (stride 4 encoder, decoder back to full resolution).
    stream_channels: int = 8  # geometry0 / color1 (paper 32)
    encoder_channels: int = 32  # F2 / F3 (paper 128)
    decoder_channels: int = 16  # F4 (paper 64)
    f5_channels: int = 16  # F5 (paper 32)
    # RPN.
    rpn_channels: int = 32  # paper 256
    rpn_positive_iou: float = 0.35
    rpn_negative_iou: float = 0.15
    rpn_batch_size: int = 64  # anchors per crop for the objectness loss
    rpn_pre_nms_train: int = 512
    rpn_post_nms_train: int = 64
    rpn_pre_nms_test: int = 2000
    rpn_post_nms_test: int = 128
    rpn_nms_iou: float = 0.5
    # Classification head.
    roi_size: int = 4
    mlp_channels: tuple[int, ...] = (128, 64, 64)  # paper (256, 128, 128)
    cls_batch_size: int = 16  # proposals per crop for the classification loss
    cls_positive_iou: float = 0.5
    cls_positive_fraction: float = 0.5
    # Completion head.
    completion_channels: int = 8  # paper 32 (= F5)
    completion_kernels: tuple[int, ...] = (9, 7, 5, 3, 1)
    # Kernels above 3 as (k,1,1)(1,k,1)(1,1,k) convolutions (heads.FactorisedConv3d; not the
    # paper's): the same receptive field at a fraction of the cost.
    completion_factorised: bool = False
    completion_iou: float = 0.5  # proposals with IoU >= this to a GT box train it
    completion_max_boxes: int = 8  # per crop (GT boxes + positive proposals)
    completion_margin_vox: int = 2  # crop = box grown by this per side (paper: 0)
    completion_iou_loss_weight: float = 0.0  # + w * (1 - soft IoU) per box (paper: 0, BCE only)
    # Anchors: any axis above this is a 'large' anchor on F3 (paper: 1.125 m).
    large_anchor_m: float = 1.125

    def __post_init__(self):
        if self.num_classes < 1:
            raise ValueError(f'num_classes must be >= 1, got {self.num_classes}')
        if self.completion_margin_vox < 0:
            raise ValueError(
                f'completion_margin_vox must be >= 0, got {self.completion_margin_vox}'
            )
        if not self.completion_iou_loss_weight >= 0:
            raise ValueError(
                f'completion_iou_loss_weight must be >= 0, got {self.completion_iou_loss_weight}'
            )
        if len(self.completion_kernels) < 1 or any(k % 2 == 0 for k in self.completion_kernels):
            raise ValueError(f'completion_kernels must be odd, got {self.completion_kernels}')
        for name in (
            'stream_channels',
            'encoder_channels',
            'decoder_channels',
            'f5_channels',
            'rpn_channels',
            'completion_channels',
            'color_feature_channels',
        ):
            if getattr(self, name) < 2:
                raise ValueError(f'{name} must be >= 2, got {getattr(self, name)}')

    @property
    def stride(self) -> int:
        """Total stride of the encoder (inputs are padded to a multiple of it)."""
        return 4

    def to_dict(self) -> dict:
        """Plain dict (lists for tuples) that ``torch.load(weights_only=True)`` can read back."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, values: dict) -> 'ModelConfig':
        """Inverse of :meth:`to_dict`; unknown keys raise ValueError."""
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f'unknown ModelConfig fields: {sorted(unknown)}')
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in values.items()})


LITE = ModelConfig()

PAPER = ModelConfig(
    name='paper',
    color_hidden_channels=(64, 64),
    color_feature_channels=128,
    stream_channels=32,
    encoder_channels=128,
    decoder_channels=64,
    f5_channels=32,
    rpn_channels=256,
    mlp_channels=(256, 128, 128),
    completion_channels=32,
    completion_max_boxes=16,
)

CONFIGS = {'lite': LITE, 'paper': PAPER}


def get_config(name: str, **overrides) -> ModelConfig:
    """A named configuration (``'lite'`` or ``'paper'``), optionally with fields replaced."""
    if name not in CONFIGS:
        raise ValueError(f'unknown model configuration {name!r}, expected {sorted(CONFIGS)}')
    return replace(CONFIGS[name], **overrides)
