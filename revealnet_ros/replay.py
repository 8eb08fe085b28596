r"""
Offline replay of a recording: fuse, complete, export (``revealnet replay``; no ROS needed).

Recordings: rosbag2 bags (MCAP, sqlite3), ROS 1 bags and ScanNet ``.sens`` scans. A *frame
source* turns each into :class:`~revealnet_core.pipeline.Frame`\ s for one ``Replayer``:
a bag's messages are deserialised by the bag's source (CDR with the ROS 2 Jazzy types, or the
ROS 1 serialisation with the bag's own message definitions), paired by header stamp with the
node's :class:`FrameSynchronizer` and decoded (``sensor_msgs/Image`` or ``CompressedImage``:
JPEG / PNG colour, ``compressedDepth``, 16-bit PNG depth; :mod:`msg_adapters.compressed`); a
``.sens`` scan's frames are streamed with their poses and depth intrinsics. Either way the
frames go to the same :class:`~revealnet_core.pipeline.ScanSession` the node uses (validation,
fusion, keyframes, drop counters, completion), completed at the end. With ``complete_every``
N a *live* completion (``ScanSession.complete_live``: the network re-run only on the tiles whose
fused voxels changed, as the node's periodic completion) runs after every N-th fused frame: one
log line each, recorded in ``run.live_completions`` of ``objects.json``, its objects written to
the output bag when something changed; the final full completion follows them, so the ids
persist across all of them. Results go to files through :mod:`revealnet_core.io.results` and,
optionally, to an MCAP bag of the node's output topics (markers, points, detections, collision
objects and the mesh; its typestore also holds the project's interfaces,
``revealnet_ros.interfaces.register_bag_types``); with ``scan2cad`` a report against the scan's
Scan2CAD boxes (:mod:`revealnet_ros.scan2cad_report`).

One module per part: :mod:`~revealnet_ros.replay_config` (:class:`ReplayConfig`),
:mod:`~revealnet_ros.replay_topics` (the topics of a bag), :mod:`~revealnet_ros.frame_sources`
(bag and ``.sens`` frames), :mod:`~revealnet_ros.replayer` (:class:`Replayer`: frames into the
session), :mod:`~revealnet_ros.replay_output` (the ``--out`` folder check, the output bag); this
one runs them (:func:`run_replay`) and re-exports their public names.

Topics (:func:`~revealnet_ros.replay_topics.select_topics`): found by type and name, raw images
before compressed ones; a bag with the depth images of several cameras needs ``camera`` (a
namespace) or is an error listing them.

Camera poses (``pose_source``): ``'topic'`` reads a pose topic (PoseStamped, TransformStamped or
Odometry of the camera in the world frame; a pose of another child frame, e.g. ``base_link``, is
composed with the tf extrinsic to the depth frame,
:func:`~revealnet_ros.tf_poses.compose_pose_with_extrinsic`, else dropped as
``pose_frame_mismatch``); ``'tf'`` looks ``world_frame <- depth frame_id`` up at each depth stamp
in ``/tf`` + ``/tf_static`` (:class:`~revealnet_ros.tf_poses.TFPoseSource`, the node's stage),
the frames waiting up to ``tf_wait_s`` of stream time for their transform. ``'auto'``
(the default) is ``'topic'`` when the bag has a pose topic, else ``'tf'``. Either way the tf
topics are read in bag order when the bag has them. With tf poses the world frame defaults to
``'map'`` when the tree has it, else the root of the depth frame's tree (e.g. ``'odom'``). A
``.sens`` scan carries its own poses (world frame ``'world'`` unless ``world_frame`` says).

A recording damaged part way is not fatal: the frames read before the damage are fused and
exported and the result carries an ``error`` naming the file and how much was read.
"""

from collections import Counter
from dataclasses import dataclass, field
import os

from revealnet_core.io.atomic import replaced_folder
from revealnet_core.io.results import write_results
from revealnet_core.pipeline import Frame
from revealnet_ros.bag_io import BagReadError
from revealnet_ros.frame_sources import is_sens, open_frame_source
from revealnet_ros.replay_config import ReplayConfig
from revealnet_ros.replay_output import check_output_dir, OUTPUT_TOPICS, OutputBag
from revealnet_ros.replay_topics import base_topic, camera_namespace, select_topics
from revealnet_ros.replayer import Replayer
from revealnet_ros.tf_poses import POSE_SOURCES


@dataclass
class ReplayResult:
    objects: list
    summary: dict  # what objects.json holds
    counts: Counter = field(default_factory=Counter)
    error: str | None = None  # damage met while reading the bag
    volume: object = None  # the fused TSDFVolume
    report: dict | None = None  # the Scan2CAD comparison (``scan2cad``)


def run_replay(
    bag_path: str, out_dir: str, predictor, config: ReplayConfig = ReplayConfig()
) -> ReplayResult:
    """
    Replay ``bag_path`` (a rosbag2 folder or file, a ROS 1 ``.bag``, a ScanNet ``.sens``) into
    ``out_dir`` (see the module docstring).

    Raises ValueError (``BagReadError`` included) when the input cannot be opened, its topics
    cannot be chosen, or nothing could be fused; damage after some frames is returned in
    ``ReplayResult.error`` with the outputs written from the frames read before it.
    """
    import time

    from tqdm import tqdm
    from tqdm.contrib.logging import logging_redirect_tqdm

    bag_path = os.fspath(bag_path)
    check_output_dir(out_dir, config.out_bag, config.keep_entries)
    scan = None
    if config.scan2cad:  # read before the scan: a wrong file or id fails now
        from revealnet_ros.scan2cad_report import load_scan

        scan = load_scan(config.scan2cad, config.scan_id or scan_id_of(bag_path))
    source = open_frame_source(bag_path, config)
    try:
        replayer = Replayer(config, predictor, expect_color=source.expect_color)
        source.start(replayer)
        out_bag = OutputBag(config.out_bag) if config.out_bag else None
        started = time.perf_counter()
        with (
            tqdm(
                total=source.total, unit=source.unit, desc='replay', disable=not config.progress
            ) as bar,
            logging_redirect_tqdm(),  # log lines (live completions) above the bar
        ):
            for frame in source.frames(replayer, bar):
                if _fuse_one(replayer, frame, out_bag):
                    break
        stream_s = time.perf_counter() - started
        source.finish(replayer)
        error = source.error
        counts = replayer.frame_counts()
        if replayer.session.frames_fused == 0:
            if out_bag is not None:
                out_bag.close()
            raise BagReadError(
                f'{bag_path}: no frame could be fused ({source.what_was_read()}; '
                f'{dict(counts)})' + (f'; {error}' if error else '')
            )
        completion = replayer.complete()
        objects = completion.objects
        if out_bag is not None:
            frame_id, stamp_ns = replayer.world_frame or 'world', replayer.last_stamp_ns
            out_bag.write_objects(objects, frame_id, stamp_ns, completion.tracks)
            out_bag.write_mesh(replayer.session.mesh(), frame_id, stamp_ns)
            out_bag.close()
        run = dict(
            source.run_info(replayer),
            world_frame=replayer.world_frame or 'world',
            completions=replayer.completions,
            **({'live_completions': replayer.live_completions} if config.complete_every else {}),
            error=error,
            out_bag=config.out_bag,
            # reading, decoding and fusing (live completions included), not the final one
            stream_seconds=round(stream_s, 3),
        )
        report = None
        if scan is not None:
            from revealnet_ros.scan2cad_report import compare_with_scan2cad

            report = compare_with_scan2cad(objects, scan)
            run['scan2cad'] = {k: report[k] for k in ('file', 'scan', 'summary')}
        counts = replayer.frame_counts()
        with replaced_folder(out_dir) as new_dir:  # the previous result stays until complete
            summary = write_results(
                new_dir,
                objects,
                replayer.session.volume,
                replayer.session.keyframe_store.keyframes(),
                frame_counts={k: int(v) for k, v in sorted(counts.items())},
                extra=run,
            )
            if report is not None:
                from revealnet_ros.scan2cad_report import write_report

                write_report(new_dir, report)
            for name in config.keep_entries:
                if os.path.lexists(os.path.join(out_dir, name)):
                    os.rename(os.path.join(out_dir, name), os.path.join(new_dir, name))
        return ReplayResult(objects, summary, counts, error, replayer.session.volume, report)
    finally:
        source.close()


def scan_id_of(path: str) -> str:
    """The ScanNet scan id of a recording's path: ``.../scene0000_00.sens`` -> ``scene0000_00``."""
    name = os.path.basename(os.path.normpath(path))
    return name.split('.', 1)[0] if name else name


def _fuse_one(replayer: Replayer, frame: Frame, out_bag: OutputBag | None) -> bool:
    """Fuse a frame, run the live completion; True when ``max_frames`` is reached."""
    config = replayer.config
    if not replayer.session.fuse(frame):
        return False
    fused = replayer.session.frames_fused
    if config.complete_every and fused % config.complete_every == 0:
        completion = replayer.complete_live()
        # as the node: nothing is published when nothing changed
        if out_bag is not None and completion is not None and len(completion.region.tiles):
            out_bag.write_objects(
                completion.objects,
                replayer.world_frame or 'world',
                replayer.last_stamp_ns,
                completion.tracks,
            )
    return config.max_frames is not None and fused >= config.max_frames


def frame_stats(result: ReplayResult) -> str:
    """One line for the terminal."""
    c = result.counts
    drops = sum(v for k, v in c.items() if k.startswith('dropped'))
    read = (
        f'{c["messages read"]} messages'
        if 'messages read' in c
        else f'{c["sens frames read"]} scan frames'
    )
    return (
        f'{read}, {c["frames fused"]} frames fused '
        f'({c["frames fused without color"]} without colour), {drops} dropped, '
        f'{len(result.objects)} objects'
    )


__all__ = [
    'base_topic',
    'camera_namespace',
    'is_sens',
    'OUTPUT_TOPICS',
    'POSE_SOURCES',
    'ReplayConfig',
    'ReplayResult',
    'Replayer',
    'frame_stats',
    'run_replay',
    'select_topics',
]
