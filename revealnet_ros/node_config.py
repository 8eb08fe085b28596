"""
Parameters of the ``revealnet`` node: the core's configs plus the node's own, one frozen value.

``NodeConfig`` is composed of the core's ``SessionConfig`` (``tsdf.*``, ``keyframes.*``,
``fusion.*``, ``warn_throttle_s``), the synchroniser's ``SyncConfig`` (``sync.*``) and
``InferenceConfig`` (``inference.*``), plus the node's own settings. Every default, description
and range is declared once, on the dataclass field (:func:`revealnet_core.settings.setting`);
from those this module derives the ROS parameter table (:func:`parameter_table`: dotted names,
types, descriptors with ranges and read-only flags), ``config/revealnet.yaml``
(:func:`parameters_yaml`; a test checks the shipped file is what it writes) and the ``--help``
text. Units are in the names (``_m``, ``_s``, ``_hz``, ``_mb``, ``_px``, ``_deg``).
"""

from dataclasses import dataclass
import textwrap

from revealnet_core.inference.predictor import InferenceConfig
from revealnet_core.pipeline.session import SessionConfig
from revealnet_core.settings import (
    config_from_flat,
    flat_settings,
    flat_values,
    FlatSetting,
    group,
    setting,
    validate,
)
from revealnet_ros.frame_sync import SyncConfig
from revealnet_ros.tf_poses import TFPoseConfig

POSE_TYPES = ('pose_stamped', 'transform_stamped', 'odometry')
NODE_POSE_SOURCES = ('tf', 'topic')
RELIABILITIES = ('best_effort', 'reliable')
IMAGE_TRANSPORTS = ('raw', 'compressed')


@dataclass(frozen=True)
class ImageTransportConfig:
    """How the images arrive (image_transport's transports and topic names)."""

    color: str = setting(
        'raw',
        'Colour image transport: raw (sensor_msgs/Image on color/image) or compressed '
        '(sensor_msgs/CompressedImage, JPEG or PNG, on color/image/compressed; remapping '
        'color/image remaps it too).',
        choices=IMAGE_TRANSPORTS,
    )
    depth: str = setting(
        'raw',
        'Depth image transport: raw (sensor_msgs/Image on depth/image) or compressed '
        '(sensor_msgs/CompressedImage on depth/image/compressedDepth: compressedDepth PNG of '
        '16UC1 millimetres or 32FC1 inverse depth, or a 16-bit PNG; remapping depth/image '
        'remaps it too).',
        choices=IMAGE_TRANSPORTS,
    )

    def __post_init__(self):
        validate(self)


@dataclass(frozen=True)
class NodeConfig:
    """The node's parameters as one frozen value (see each field's description)."""

    world_frame: str = setting(
        'map', 'Fixed frame of the poses and of every output; poses in another frame are dropped.'
    )
    pose_source: str = setting(
        'tf',
        'Where camera poses come from: tf (/tf + /tf_static: world_frame <- the depth image '
        "header.frame_id at the image stamp) or topic (the 'pose' topic, see pose_type).",
        choices=NODE_POSE_SOURCES,
    )
    pose_type: str = setting(
        'pose_stamped',
        'Message type on the pose topic (pose_source topic): pose_stamped, transform_stamped or '
        'odometry, the pose of the depth optical frame in world_frame; a TransformStamped or '
        'Odometry of another child frame is composed with the tf extrinsic to the depth frame.',
        choices=POSE_TYPES,
    )
    tf: TFPoseConfig = group(TFPoseConfig, prefix='')
    session: SessionConfig = group(SessionConfig, prefix='')
    sync: SyncConfig = group(SyncConfig)
    queue_size: int = setting(
        15,
        'Synchronised frames waiting for fusion; when full the oldest frame is dropped.',
        low=1,
        high=1000,
    )
    stream_idle_flush_s: float = setting(
        1.0,
        'When no image, pose or /tf has arrived for this long (wall time, s), depth frames still '
        'waiting for colour, a pose or a transform are resolved with what has arrived, as at '
        'the end of a bag (the stream stopped). 0 = never.',
        low=0.0,
        high=3600.0,
    )
    input_qos_reliability: str = setting(
        'best_effort',
        'Reliability of the input subscriptions: best_effort (sensor data) or reliable.',
        choices=RELIABILITIES,
    )
    input_qos_depth: int = setting(
        10, 'History depth of the input subscriptions.', low=1, high=1000
    )
    image_transport: ImageTransportConfig = group(ImageTransportConfig)
    inference: InferenceConfig = group(InferenceConfig)
    untrained_model: bool = setting(
        False,
        'Use a small randomly initialised network instead of weights (tests, no weights).',
    )
    network_process: bool = setting(
        True,
        'Run the network in a child process (its own interpreter and torch threads, a lower '
        "CPU priority than the node's callbacks and fusion); false = a thread of the node.",
    )
    torch_threads: int = setting(
        1,
        'Torch CPU threads of the node and of its network process (0 = torch default). 1 keeps '
        'fusion fast on a shared CPU: with 2 threads on 2 busy cores one integration took '
        '200-500 ms instead of 10 ms.',
        low=0,
        high=256,
    )
    complete_rate_hz: float = setting(
        0.0,
        'Run completion periodically at this rate; 0 = only on ~/complete.',
        low=0.0,
        high=100.0,
        live=True,
    )
    periodic_completion: str = setting(
        'live',
        "What the periodic completion runs: 'live' re-runs the network only on the floor-plan "
        'tiles whose fused voxels changed since their last run (live.*) and publishes what '
        "changed; 'full' the whole volume, as ~/complete does.",
        choices=('live', 'full'),
        live=True,
    )
    mesh_rate_hz: float = setting(
        0.0,
        'Also publish the fused surface on ~/scene/mesh at this rate (it is always published '
        'after a completion); 0 = only after completions.',
        low=0.0,
        high=100.0,
    )
    mesh_max_triangles: int = setting(
        20000,
        'Most triangles in the ~/scene/mesh marker (evenly thinned).',
        low=0,
        high=10_000_000,
    )
    diagnostics_rate_hz: float = setting(
        1.0, 'Publish /diagnostics at this rate.', low=0.01, high=100.0
    )
    volume_path: str = setting(
        '',
        "Volume file (.npz) written by ~/save and loaded at start-up when it exists; '' = none.",
    )
    collision_object_topic: str = setting(
        '/collision_object',
        'moveit_msgs/CollisionObject per object (id revealnet/<id>, ADD on new or changed '
        "objects, REMOVE on objects gone and on ~/reset); MoveIt's planning scene monitor "
        "listens on /collision_object. '' = off.",
    )
    collision_mesh_max_triangles: int = setting(
        2000,
        'Most triangles of a CollisionObject mesh (watertight, enclosing the completed voxels).',
        low=12,
        high=1_000_000,
    )

    def __post_init__(self):
        validate(self)
        if not self.world_frame:
            raise ValueError('world_frame must not be empty')

    @classmethod
    def from_values(cls, values: dict) -> 'NodeConfig':
        """Config from ``{dotted parameter name: value}``; unknown names are an error."""
        return config_from_flat(cls, values)

    def values(self) -> dict:
        """``{dotted parameter name: value}`` of every parameter."""
        return flat_values(self)


def parameter_table() -> list[FlatSetting]:
    """Every node parameter: dotted name, default, type and its ``Setting``, in order."""
    return flat_settings(NodeConfig)


def parameter_descriptor(param: FlatSetting):
    """The ``rcl_interfaces/ParameterDescriptor`` of one parameter (range, read-only)."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    meta = param.setting
    descriptor = ParameterDescriptor(
        name=param.name, description=meta.description, read_only=not meta.live
    )
    if meta.choices is not None:
        descriptor.additional_constraints = f'one of: {", ".join(map(str, meta.choices))}'
    elif param.type is float and meta.low is not None and meta.high is not None:
        descriptor.floating_point_range = [
            FloatingPointRange(from_value=float(meta.low), to_value=float(meta.high), step=0.0)
        ]
    elif param.type is int and meta.low is not None and meta.high is not None:
        descriptor.integer_range = [
            IntegerRange(from_value=int(meta.low), to_value=int(meta.high), step=1)
        ]
    return descriptor


def help_text() -> str:
    """The parameter part of ``revealnet_node --help``."""
    lines = []
    for p in parameter_table():
        meta = p.setting
        extra = 'live' if meta.live else 'read-only'
        if meta.choices is not None or meta.low is not None or meta.high is not None:
            extra = f'{meta.range_text()}, {extra}'
        lines.append(f'  {p.name} (default {p.default!r}; {extra}): {meta.description}')
    return '\n'.join(lines)


def parameters_yaml(node_name: str = '/**') -> str:
    """The text of ``config/revealnet.yaml``: every parameter, nested by group, commented."""
    lines = [f'{node_name}:', '  ros__parameters:']
    open_groups: list[str] = []
    for p in parameter_table():
        *groups, leaf = p.name.split('.')
        common = 0
        while (
            common < min(len(groups), len(open_groups)) and groups[common] == open_groups[common]
        ):
            common += 1
        for depth in range(common, len(groups)):
            lines.append(' ' * (4 + 2 * depth) + f'{groups[depth]}:')
        open_groups = groups
        indent = ' ' * (4 + 2 * len(groups))
        text = p.setting.description
        if p.setting.choices is None and (p.setting.low is not None or p.setting.high is not None):
            text += f' Range {p.setting.range_text()}.'
        if p.setting.live:
            text += ' Live (ros2 param set applies it).'
        lines.extend(
            textwrap.wrap(
                text,
                99 - len(indent) - 2,
                initial_indent=indent + '# ',
                subsequent_indent=indent + '# ',
            )
        )
        lines.append(f'{indent}{leaf}: {_yaml_scalar(p.default)}')
    return '\n'.join(lines) + '\n'


def _yaml_scalar(value) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return "''" if value == '' else f"'{value}'"
    return repr(value)
