"""Incremental TSDF fusion and the colour keyframe store."""

from revealnet_core.fusion.keyframes import KeyframeConfig, KeyframeStore, select_keyframes
from revealnet_core.fusion.tsdf import (
    IntegrationStats,
    TSDFConfig,
    TSDFVolume,
    VolumeCrop,
    VolumeMemoryError,
)

__all__ = [
    'IntegrationStats',
    'KeyframeConfig',
    'KeyframeStore',
    'TSDFConfig',
    'TSDFVolume',
    'VolumeCrop',
    'VolumeMemoryError',
    'select_keyframes',
]
