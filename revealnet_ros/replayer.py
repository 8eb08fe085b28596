"""
:class:`Replayer`: one recording's messages or frames into a
:class:`~revealnet_core.pipeline.ScanSession` (the node's frame synchroniser and tf pose stage,
the decoding of synced frames, the live (periodic) and final completions, the frame counts).
"""

from collections import Counter
from dataclasses import replace
import logging

from msg_adapters.camera_info import camera_from_info
from msg_adapters.compressed import depth_m_from_message, rgb_from_message
from msg_adapters.image import decode_drop_cause
from msg_adapters.pose import POSE_READERS
from msg_adapters.types import header_stamp_ns
from revealnet_core.pipeline import Completion, CompletionError, Frame, ScanSession
from revealnet_ros.frame_sync import FrameSynchronizer
from revealnet_ros.replay_config import ReplayConfig
from revealnet_ros.tf_poses import (
    compose_pose_with_extrinsic,
    PoseFrameError,
    TFPoseSource,
    TFPoseUpdate,
)

log = logging.getLogger('revealnet.replay')


class Replayer:
    """
    Feeds one recording into a :class:`ScanSession`: bag messages through :meth:`add` /
    :meth:`flush` (synchroniser, tf poses) and :meth:`frame` (decoding), or ready frames (a
    ``.sens`` scan); :func:`run_replay` drives it with a frame source.
    """

    def __init__(self, config: ReplayConfig, predictor, expect_color: bool = True):
        self.config = config
        session = config.session
        voxel = config.voxel_size_m or float(predictor.model.config.voxel_size_m)
        device = str(getattr(predictor, 'device', session.fusion.device))
        session = replace(
            session,
            tsdf=replace(session.tsdf, voxel_size_m=voxel),
            fusion=replace(session.fusion, device=device),
        )
        self.session = ScanSession(session, predictor=predictor, warn=log.warning)
        self.sync = FrameSynchronizer(replace(config.sync, expect_color=expect_color))
        self.counts = Counter()  # messages per role, undecodable messages, messages read
        self.camera = None
        self.pose_source = 'topic'  # 'topic' or 'tf' (run_replay resolves 'auto')
        self.pose_type = None
        self.pose_child = ''  # child_frame_id of the topic poses ('' for PoseStamped)
        self.tf_poses = TFPoseSource(config.tf, world_frame=config.world_frame)
        self.world_frame = config.world_frame
        self.completions = []  # the full completions (the final one)
        self.live_completions = []  # every live completion's live_completion_entry
        self._live_refused = set()  # CompletionError causes of live completions, warned once

    @property
    def objects(self) -> list:
        return self.session.objects

    def add(self, role: str, msg) -> list:
        """Feed one deserialised message; returns the synced frames it completed."""
        self.counts[f'{role} messages'] += 1
        if role in ('tf', 'tf_static'):
            return self._posed(self.tf_poses.add_tf(msg, static=role == 'tf_static'))
        if role in ('depth', 'color', 'pose'):
            self.session.received(role)
        stamp = header_stamp_ns(msg)
        if role == 'camera_info':
            try:
                self.camera = camera_from_info(msg)
            except ValueError as err:
                self.session.drop('bad_camera_info', f'camera info: {err}')
            return []
        if role == 'pose':
            try:
                T = self.session.valid_pose(POSE_READERS[self.pose_type](msg))
            except ValueError as err:
                self.session.drop('bad_pose', f'pose: {err}')
                return []
            if T is None:
                return []
            if self.world_frame is None and msg.header.frame_id:
                self.world_frame = str(msg.header.frame_id)
            self.pose_child = str(getattr(msg, 'child_frame_id', '') or '')
            return self._synced(self.sync.add_pose(stamp, T))
        if role == 'color':
            return self._synced(self.sync.add_color(stamp, msg))
        if self.pose_source == 'tf':
            return self._posed(self.tf_poses.add_depth(stamp, msg.header.frame_id, msg))
        return self._synced(self.sync.add_depth(stamp, msg))

    def _posed(self, update: TFPoseUpdate) -> list:
        """
        Count the drops and refused transforms of a tf update; its ready depth frames go to the
        synchroniser with their pose. Returns the synced frames completed.
        """
        update.report(self.session.drop)
        for notice in update.notices:
            self.counts[f'tf {notice}'] += 1
        if self.world_frame is None and self.tf_poses.world_frame and self.pose_source == 'tf':
            self.world_frame = self.tf_poses.world_frame
            log.info('world frame %r (from the tf tree)', self.world_frame)
        return self._synced(update.to_synchronizer(self.sync))

    def _synced(self, frames: list) -> list:
        """Count the synchroniser's new drops under the session's causes; pass ``frames`` on."""
        jumps = self.sync.report_drops(self.session.drop, log.warning)
        if jumps:
            self.session.stats.time_jumped(jumps)
        return frames

    def flush(self) -> list:
        """The frames still waiting (for tf, in the synchroniser), resolved (bag end)."""
        frames = self._posed(self.tf_poses.flush()) if self.pose_source == 'tf' else []
        return frames + self._synced(self.sync.flush())

    def frame(self, synced) -> Frame | None:
        """
        The :class:`Frame` of a synced frame, its images decoded (raw or compressed); None when
        it had to be dropped (counted). A colour image that does not decode is dropped alone.
        """
        T_world_cam = synced.T_world_cam
        if self.pose_source == 'topic' and self.pose_child:
            try:
                T_world_cam = compose_pose_with_extrinsic(
                    T_world_cam,
                    self.pose_child,
                    synced.depth.header.frame_id,
                    self.tf_poses.buffer,
                    synced.stamp_ns,
                )
            except PoseFrameError as err:
                self.session.drop(err.cause, str(err))
                return None
        try:
            depth_m = depth_m_from_message(synced.depth)
        except ValueError as err:
            self.session.drop(decode_drop_cause(err), f'depth image: {err}')
            return None
        rgb = None
        if synced.color is not None:
            try:
                rgb = rgb_from_message(synced.color)
            except ValueError as err:
                self.session.drop(
                    decode_drop_cause(err), f'colour image: {err}; fusing depth only'
                )
        return Frame(synced.stamp_ns, depth_m, T_world_cam, self.camera, color_rgb=rgb)

    def fuse(self, synced) -> bool:
        """Decode and fuse one synced frame; False (and counted) when it had to be dropped."""
        frame = self.frame(synced)
        return frame is not None and self.session.fuse(frame)

    def complete(self) -> Completion:
        """The full completion of the fused volume, recorded in ``completions``."""
        completion = self.session.complete()
        self.completions.append(
            {
                'frames_fused': completion.frames_fused,
                'stamp_ns': completion.stamp_ns or 0,
                'objects': len(completion.objects),
                'ids': [int(o.id) for o in completion.objects],  # persistent across completions
                'seconds': round(completion.seconds, 3),
            }
        )
        return completion

    def complete_live(self) -> Completion | None:
        """
        A live completion (``ScanSession.complete_live``: only the changed tiles re-run),
        recorded in ``live_completions`` and logged as :func:`live_completion_line`; None when
        it could not run (a ``CompletionError``, warned once per cause: the replay goes on).
        """
        try:
            completion = self.session.complete_live()
        except CompletionError as err:
            if err.cause not in self._live_refused:
                self._live_refused.add(err.cause)
                log.warning(
                    'live completion at frame %d: %s; fusing on without it',
                    self.session.frames_fused,
                    err,
                )
            return None
        entry = live_completion_entry(completion)
        self.live_completions.append(entry)
        log.info(live_completion_line(len(self.live_completions), entry))
        return completion

    @property
    def last_stamp_ns(self) -> int:
        return self.session.newest_stamp_ns or 0

    def frame_counts(self) -> Counter:
        """Messages read per role, frames fused (with / without colour) and drops by cause."""
        snapshot = self.session.snapshot()
        counts = Counter(self.counts)
        counts['frames fused'] = snapshot.frames_fused
        counts['frames fused without color'] = snapshot.frames_fused_without_color
        for cause, n in snapshot.dropped.items():
            if n:
                counts[f'dropped: {cause}'] = n
        if snapshot.time_jumps:
            counts['time jumps'] = snapshot.time_jumps
        return counts


def live_completion_entry(completion: Completion) -> dict:
    """
    What ``objects.json`` records of a live completion: frames fused, the newest frame's stamp
    (ns), the tiles re-run (0: nothing changed) and the dims (voxels, x y z) of the grid they ran
    on (None), the seconds, the object count and ids, and the ids added / updated / removed.
    """
    region, tracks = completion.region, completion.tracks
    return {
        'frames_fused': int(completion.frames_fused),
        'stamp_ns': int(completion.stamp_ns or 0),
        'tiles': len(region.tiles),
        'dims': None if region.grid is None else [int(n) for n in region.grid.dims],
        'seconds': round(completion.seconds, 3),
        'objects': len(completion.objects),
        'ids': [int(o.id) for o in completion.objects],
        'added': [int(i) for i in tracks.added],
        'updated': [int(i) for i in tracks.updated],
        'removed': [int(i) for i in tracks.removed],
    }


def live_completion_line(number: int, entry: dict) -> str:
    """The log line of the ``number``-th live completion (1-based) of ``entry``."""
    if entry['dims'] is None:
        rerun = 'nothing changed, 0 tiles re-run'
    else:
        rerun = f'{entry["tiles"]} tiles re-run on {" x ".join(map(str, entry["dims"]))} voxels'
    return (
        f'live completion {number} at frame {entry["frames_fused"]}: {rerun} in '
        f'{entry["seconds"]:.2f} s; objects {entry["objects"]} (added {entry["added"]}, '
        f'updated {entry["updated"]}, removed {entry["removed"]})'
    )
