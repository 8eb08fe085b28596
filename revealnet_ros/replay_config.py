"""
:class:`ReplayConfig`: the settings of one replay (topics, poses, session, frames, outputs).
"""

from dataclasses import dataclass, field

from revealnet_core.pipeline import SessionConfig
from revealnet_core.settings import setting, validate
from revealnet_ros.frame_sync import SyncConfig
from revealnet_ros.tf_poses import POSE_SOURCES, TFPoseConfig


@dataclass(frozen=True)
class ReplayConfig:
    """Replay of one bag (topics None = found by type and name)."""

    color_topic: str | None = None
    depth_topic: str | None = None
    camera_info_topic: str | None = None
    pose_topic: str | None = None
    tf_topic: str | None = None
    tf_static_topic: str | None = None
    pose_source: str = 'auto'  # 'topic', 'tf', or 'auto': topic when the bag has a pose topic
    tf: TFPoseConfig = field(default_factory=TFPoseConfig)  # tf poses: wait, TF buffer
    session: SessionConfig = field(default_factory=SessionConfig)  # fusion, keyframes
    sync: SyncConfig = field(default_factory=SyncConfig)
    voxel_size_m: float | None = None  # None: the predictor's voxel size (else session's tsdf)
    complete_every: int = setting(
        0,
        'Also run a live completion (session.live.*: the network re-run only on the floor-plan '
        'tiles whose fused voxels changed) after every N-th fused frame, logged and written to '
        '--out-bag; 0 = only the full completion at the end.',
        low=0,
    )
    max_frames: int | None = None  # stop after this many fused frames
    world_frame: str | None = None  # None: the poses' frame id; tf: 'map', else the tree's root
    camera: str | None = None  # namespace of the camera to replay (a bag of several cameras)
    frame_step: int = 1  # fuse every N-th frame (synced frames of a bag, frames of a .sens)
    scan2cad: str | None = None  # Scan2CAD full_annotations.json: report against its boxes
    scan_id: str | None = None  # the scan's id in it (None: the file name, e.g. scene0000_00)
    out_bag: str | None = None  # MCAP bag of the output topics
    # entries of the --out folder that belong to the caller (e.g. the demo's bag and report):
    # allowed there, and carried into the new result folder when it is swapped in
    keep_entries: tuple[str, ...] = ()
    progress: bool = True

    def __post_init__(self):
        validate(self)
        if self.pose_source not in POSE_SOURCES:
            raise ValueError(
                f'pose_source must be one of {POSE_SOURCES}, got {self.pose_source!r}'
            )
        if self.world_frame is not None and not self.world_frame.lstrip('/'):
            raise ValueError(f'world_frame must name a frame, got {self.world_frame!r}')
        if self.max_frames is not None and self.max_frames < 1:
            raise ValueError(f'max_frames must be >= 1, got {self.max_frames}')
        if self.voxel_size_m is not None and not self.voxel_size_m > 0:
            raise ValueError(f'voxel_size_m must be positive, got {self.voxel_size_m}')
        if self.frame_step < 1:
            raise ValueError(f'frame_step must be >= 1, got {self.frame_step}')
        if self.camera is not None and not self.camera.strip('/'):
            raise ValueError(f'camera must name a namespace, got {self.camera!r}')
