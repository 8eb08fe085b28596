"""
Parameters of the ``revealnet`` node: one table, one frozen config.

``PARAMETERS`` is the single list of ``(name, default, description)``; the node declares it in one
``declare_parameters`` call, ``config/revealnet.yaml`` mirrors it (a test checks that), and
``NodeConfig.from_values`` turns the declared values into the frozen config the node is built
from. Units are in the names (``_m``, ``_s``, ``_hz``, ``_mb``, ``_px``, ``_deg``).
"""

from dataclasses import dataclass, fields
import textwrap

POSE_TYPES = ('pose_stamped', 'transform_stamped', 'odometry')
RELIABILITIES = ('best_effort', 'reliable')

# (name, default, description). The default's Python type is the parameter's ROS type.
PARAMETERS: tuple[tuple[str, object, str], ...] = (
    (
        'world_frame',
        'map',
        'Fixed frame of the poses and of every output; poses in another frame are dropped.',
    ),
    (
        'pose_type',
        'pose_stamped',
        'Message type on the pose topic: pose_stamped, transform_stamped or odometry. The pose is '
        'T_world_cam of the depth camera optical frame (no tf2 here, so it comes on a topic).',
    ),
    ('voxel_size_m', 0.0469, 'TSDF voxel edge length (the paper uses 4.69 cm).'),
    ('truncation_voxels', 3.0, 'TSDF truncation distance in voxels.'),
    ('min_depth_m', 0.1, 'Depth readings closer than this are ignored.'),
    ('max_depth_m', 4.0, 'Depth readings farther than this are ignored.'),
    ('max_weight', 64.0, 'Cap of the per-voxel fusion weight (running average window).'),
    (
        'max_memory_mb',
        4096.0,
        'Volume memory cap; frames that would grow the volume past it are dropped.',
    ),
    (
        'integrate_stride_px',
        1,
        'Fuse every n-th depth pixel in each direction (1 = full resolution).',
    ),
    (
        'sync_slop_s',
        0.02,
        'Largest stamp difference between paired depth, colour and pose messages.',
    ),
    (
        'queue_size',
        15,
        'Synchronised frames waiting for fusion; when full the oldest frame is dropped.',
    ),
    (
        'input_qos_reliability',
        'best_effort',
        'Reliability of the input subscriptions: best_effort (sensor data) or reliable.',
    ),
    ('input_qos_depth', 10, 'History depth of the input subscriptions.'),
    ('max_keyframes', 60, 'Colour keyframes kept for the network colour stream.'),
    ('keyframe_width_px', 160, 'Keyframes are stored resized to this width.'),
    ('keyframe_height_px', 120, 'Keyframes are stored resized to this height.'),
    (
        'keyframe_min_translation_m',
        0.25,
        'A frame becomes a keyframe after the camera moved this far ...',
    ),
    ('keyframe_min_rotation_deg', 15.0, '... or turned this much since the last keyframe.'),
    ('weights_path', '', "Network checkpoint; '' = the shipped weights."),
    (
        'untrained_model',
        False,
        'Use a small randomly initialised network instead of weights (tests, no weights).',
    ),
    ('device', 'cpu', 'Torch device for fusion and inference (cpu, cuda, cuda:0, ...).'),
    (
        'torch_threads',
        1,
        'Torch CPU threads of the node (0 = torch default). 1 keeps fusion fast on a shared CPU: '
        'with 2 threads on 2 busy cores one integration took 200-500 ms instead of 10 ms.',
    ),
    ('score_threshold', 0.5, 'Detections scoring below this are not reported.'),
    ('max_views', 20, 'Keyframes the network back-projects colour features from.'),
    (
        'augmentations',
        8,
        'Network passes on flipped / rotated copies of the scene, fused (1, 2, 4 or 8): 8 is the '
        'most accurate, 1 about 8x faster.',
    ),
    ('complete_rate_hz', 0.0, 'Run completion periodically at this rate; 0 = only on ~/complete.'),
    (
        'mesh_rate_hz',
        0.0,
        'Also publish the fused surface on ~/scene/mesh at this rate (it is always published '
        'after '
        'a completion); 0 = only after completions.',
    ),
    ('mesh_max_triangles', 20000, 'Most triangles in the ~/scene/mesh marker (evenly thinned).'),
    ('diagnostics_rate_hz', 1.0, 'Publish /diagnostics at this rate.'),
    (
        'volume_path',
        '',
        "Volume file (.npz) written by ~/save and loaded at start-up when it exists; '' = none.",
    ),
    (
        'warn_throttle_s',
        10.0,
        'A warning for the same cause is repeated at most once per this period.',
    ),
)

PARAMETER_NAMES = tuple(name for name, _, _ in PARAMETERS)


@dataclass(frozen=True)
class NodeConfig:
    """The node's parameters as one frozen value (see ``PARAMETERS`` for meanings)."""

    world_frame: str = 'map'
    pose_type: str = 'pose_stamped'
    voxel_size_m: float = 0.0469
    truncation_voxels: float = 3.0
    min_depth_m: float = 0.1
    max_depth_m: float = 4.0
    max_weight: float = 64.0
    max_memory_mb: float = 4096.0
    integrate_stride_px: int = 1
    sync_slop_s: float = 0.02
    queue_size: int = 15
    input_qos_reliability: str = 'best_effort'
    input_qos_depth: int = 10
    max_keyframes: int = 60
    keyframe_width_px: int = 160
    keyframe_height_px: int = 120
    keyframe_min_translation_m: float = 0.25
    keyframe_min_rotation_deg: float = 15.0
    weights_path: str = ''
    untrained_model: bool = False
    device: str = 'cpu'
    torch_threads: int = 1
    score_threshold: float = 0.5
    max_views: int = 20
    augmentations: int = 8
    complete_rate_hz: float = 0.0
    mesh_rate_hz: float = 0.0
    mesh_max_triangles: int = 20000
    diagnostics_rate_hz: float = 1.0
    volume_path: str = ''
    warn_throttle_s: float = 10.0

    def __post_init__(self):
        if self.pose_type not in POSE_TYPES:
            raise ValueError(f'pose_type must be one of {POSE_TYPES}, got {self.pose_type!r}')
        if self.input_qos_reliability not in RELIABILITIES:
            raise ValueError(
                f'input_qos_reliability must be one of {RELIABILITIES}, '
                f'got {self.input_qos_reliability!r}'
            )
        positive = (
            'voxel_size_m',
            'truncation_voxels',
            'max_depth_m',
            'max_weight',
            'max_memory_mb',
            'integrate_stride_px',
            'queue_size',
            'input_qos_depth',
            'max_keyframes',
            'keyframe_width_px',
            'keyframe_height_px',
            'max_views',
            'diagnostics_rate_hz',
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f'{name} must be positive, got {getattr(self, name)!r}')
        non_negative = (
            'min_depth_m',
            'sync_slop_s',
            'keyframe_min_translation_m',
            'keyframe_min_rotation_deg',
            'complete_rate_hz',
            'mesh_rate_hz',
            'warn_throttle_s',
            'mesh_max_triangles',
            'torch_threads',
        )
        for name in non_negative:
            if getattr(self, name) < 0:
                raise ValueError(f'{name} must be >= 0, got {getattr(self, name)!r}')
        if self.min_depth_m >= self.max_depth_m:
            raise ValueError(
                f'min_depth_m ({self.min_depth_m}) must be below max_depth_m ({self.max_depth_m})'
            )
        if self.augmentations not in (1, 2, 4, 8):
            raise ValueError(f'augmentations must be 1, 2, 4 or 8, got {self.augmentations!r}')
        if not self.world_frame:
            raise ValueError('world_frame must not be empty')

    @classmethod
    def from_values(cls, values: dict) -> 'NodeConfig':
        """
        Config from ``{name: value}`` (the declared parameters); unknown names are an error.

        Integers given for float fields are accepted (YAML ``1`` for ``1.0``).
        """
        unknown = set(values) - set(PARAMETER_NAMES)
        if unknown:
            raise ValueError(f'unknown parameters: {sorted(unknown)}')
        types = {f.name: f.type for f in fields(cls)}
        converted = {}
        for name, value in values.items():
            if (
                types[name] in (float, 'float')
                and isinstance(value, int)
                and not isinstance(value, bool)
            ):
                value = float(value)
            converted[name] = value
        return cls(**converted)


def parameters_yaml(node_name: str = '/**') -> str:
    """The text of ``config/revealnet.yaml``: every parameter with its default and description."""
    lines = [f'{node_name}:', '  ros__parameters:']
    for name, default, description in PARAMETERS:
        lines.extend(
            textwrap.wrap(description, 95, initial_indent='    # ', subsequent_indent='    # ')
        )
        lines.append(f'    {name}: {_yaml_scalar(default)}')
    return '\n'.join(lines) + '\n'


def _yaml_scalar(value) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return "''" if value == '' else f"'{value}'"
    return repr(value)
