"""
The frame pipeline shared by the node, the replay and the demo: frames in, objects out.

``Frame`` (one converted RGB-D frame), ``ScanSession`` (validate, fuse, keep keyframes, count
drops, complete, hold the objects) and its ``SessionConfig``; ``PipelineStats`` counts.
"""

from revealnet_core.pipeline.frame import Frame, FrameRejected
from revealnet_core.pipeline.session import (
    Completion,
    CompletionError,
    depth_camera,
    FusionConfig,
    ScanSession,
    SessionConfig,
    strided_intrinsics,
)
from revealnet_core.pipeline.stats import (
    DROP_CAUSES,
    PipelineStats,
    StatsSnapshot,
    WarnThrottle,
)

__all__ = [
    'DROP_CAUSES',
    'Completion',
    'CompletionError',
    'Frame',
    'FrameRejected',
    'FusionConfig',
    'PipelineStats',
    'ScanSession',
    'SessionConfig',
    'StatsSnapshot',
    'WarnThrottle',
    'depth_camera',
    'strided_intrinsics',
]
