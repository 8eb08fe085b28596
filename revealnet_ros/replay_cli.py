"""
``revealnet replay BAG --out DIR``: fuse a recording, complete its objects, write the files.

Needs no ROS install: rosbags reads rosbag2 (MCAP, sqlite3) and ROS 1 bags (raw or compressed
images), and ScanNet ``.sens`` scans are read directly. Exit status 0 on success, 1 when the
input is damaged part way (outputs written from the frames read before the damage), 2 on errors
that leave no output. Options that mirror a setting default to None = the config's default.
"""

import sys

from revealnet_core.fusion.tsdf import TSDFConfig
from revealnet_core.geometry.augmentation import AUGMENTATION_COUNTS
from revealnet_core.inference.predictor import InferenceConfig
from revealnet_core.model.detection_config import DetectionConfig
from revealnet_core.model.precision import PRECISIONS
from revealnet_core.settings import option_help, with_values
from revealnet_ros.frame_sync import SyncConfig
from revealnet_ros.replay_config import ReplayConfig
from revealnet_ros.tf_poses import POSE_SOURCES, TFPoseConfig


def add_arguments(parser) -> None:
    parser.add_argument(
        'bag',
        metavar='BAG',
        help='rosbag2 folder (MCAP or sqlite3), a .mcap / .db3 file, a ROS 1 .bag, or a ScanNet '
        '.sens scan',
    )
    parser.add_argument('--out', required=True, metavar='DIR', help='output folder')
    topics = parser.add_argument_group(
        'topics (default: found by type and name; raw images, else compressed ones)'
    )
    for role in ('color', 'depth', 'camera-info', 'pose', 'tf', 'tf-static'):
        topics.add_argument(f'--{role}-topic', default=None, metavar='TOPIC')
    topics.add_argument(
        '--camera',
        default=None,
        metavar='NAMESPACE',
        help='replay the camera under this namespace (e.g. /cam_left) of a bag of several '
        'cameras; without it such a bag is an error that lists them',
    )
    parser.add_argument(
        '--frame-step',
        type=int,
        default=None,
        metavar='N',
        help='fuse every N-th frame (default: 1, every frame)',
    )
    scannet = parser.add_argument_group('ScanNet')
    scannet.add_argument(
        '--scan2cad',
        default=None,
        metavar='FILE',
        help='Scan2CAD full_annotations.json: also write scan2cad_report.md / .json comparing '
        "the detections with the scan's Scan2CAD boxes",
    )
    scannet.add_argument(
        '--scan-id',
        default=None,
        metavar='ID',
        help='the scan in --scan2cad (default: the file name, e.g. scene0000_00)',
    )
    poses = parser.add_argument_group('camera poses')
    poses.add_argument(
        '--pose-source',
        choices=POSE_SOURCES,
        default='auto',
        help='where the camera poses come from: a pose topic (PoseStamped, TransformStamped or '
        'Odometry), or /tf + /tf_static looked up at each depth stamp (world frame <- the depth '
        "image's frame_id); auto: the pose topic when the bag has one, else tf (default: auto)",
    )
    poses.add_argument('--tf-wait-s', type=float, help=option_help(TFPoseConfig, 'tf_wait_s'))
    add_completion_arguments(parser)
    parser.add_argument(
        '--complete-every',
        type=int,
        metavar='N',
        help=option_help(ReplayConfig, 'complete_every'),
    )
    fusion = parser.add_argument_group('fusion')
    fusion.add_argument(
        '--voxel-size-m', type=float, default=None, help="TSDF voxel size (default: the model's)"
    )
    for name in ('min_depth_m', 'max_depth_m', 'max_memory_mb'):
        fusion.add_argument(
            '--' + name.replace('_', '-'), type=float, help=option_help(TSDFConfig, name)
        )
    fusion.add_argument('--slop-s', type=float, help=option_help(SyncConfig, 'slop_s'))
    fusion.add_argument('--max-frames', type=int, default=None)
    fusion.add_argument(
        '--no-undistort', action='store_true', help='fuse distorted images as they are'
    )
    parser.add_argument(
        '--world-frame',
        default=None,
        help="fixed frame of the poses and of the outputs (default: the pose topic's frame id; "
        "with tf poses 'map' when the tf tree has it, else the root of the depth frame's tree)",
    )
    parser.add_argument(
        '--out-bag',
        default=None,
        metavar='PATH',
        help='also write an MCAP bag of the output topics',
    )
    parser.add_argument('--no-progress', action='store_true')


def add_completion_arguments(parser) -> None:
    """``--weights``, ``--device``, ``--score-threshold``, ``--augmentations`` (replay, demo)."""
    model = parser.add_argument_group('completion')
    model.add_argument(
        '--weights', default=None, metavar='PATH', help='checkpoint (default: the shipped weights)'
    )
    model.add_argument('--device', help=option_help(InferenceConfig, 'device'))
    model.add_argument(
        '--score-threshold', type=float, help=option_help(DetectionConfig, 'score_threshold')
    )
    model.add_argument(
        '--augmentations',
        type=int,
        choices=AUGMENTATION_COUNTS,
        help=option_help(InferenceConfig, 'augmentations'),
    )
    model.add_argument(
        '--precision', choices=PRECISIONS, help=option_help(InferenceConfig, 'precision')
    )


def inference_config(args) -> InferenceConfig:
    """The ``InferenceConfig`` of the completion options (None = the config's default)."""
    config = InferenceConfig()
    detection = with_values(config.detection, score_threshold=args.score_threshold)
    return with_values(
        config,
        weights_path=args.weights,
        device=args.device,
        augmentations=args.augmentations,
        precision=args.precision,
        detection=detection,
    )


def config_from_args(args) -> ReplayConfig:
    base = ReplayConfig()
    session = base.session
    tsdf = with_values(
        session.tsdf,
        min_depth_m=args.min_depth_m,
        max_depth_m=args.max_depth_m,
        max_memory_mb=args.max_memory_mb,
    )
    fusion = with_values(session.fusion, undistort=False if args.no_undistort else None)
    return with_values(
        base,
        color_topic=args.color_topic,
        depth_topic=args.depth_topic,
        camera_info_topic=args.camera_info_topic,
        pose_topic=args.pose_topic,
        tf_topic=args.tf_topic,
        tf_static_topic=args.tf_static_topic,
        pose_source=args.pose_source,
        tf=with_values(base.tf, tf_wait_s=args.tf_wait_s),
        session=with_values(session, tsdf=tsdf, fusion=fusion),
        sync=with_values(base.sync, slop_s=args.slop_s),
        voxel_size_m=args.voxel_size_m,
        complete_every=args.complete_every,
        max_frames=args.max_frames,
        world_frame=args.world_frame,
        camera=args.camera,
        frame_step=args.frame_step,
        scan2cad=args.scan2cad,
        scan_id=args.scan_id,
        out_bag=args.out_bag,
        progress=not args.no_progress,
    )


def run(args) -> int:
    import logging

    from revealnet_core.inference import RevealNetPredictor
    from revealnet_ros.replay import frame_stats, run_replay

    logging.basicConfig(level=logging.INFO, format='%(levelname)s %(name)s: %(message)s')
    try:
        config = config_from_args(args)
        predictor = RevealNetPredictor(inference_config(args))
        result = run_replay(args.bag, args.out, predictor, config)
    except (ValueError, FileNotFoundError) as err:
        print(f'revealnet replay: error: {err}', file=sys.stderr)
        return 2
    print(
        f'{frame_stats(result)}; wrote {args.out}'
        + (f' and {args.out_bag}' if args.out_bag else '')
    )
    for entry in result.summary['objects']:
        print(
            f'  {entry["id"]:3d} {entry["class"]:10s} score {entry["score"]:.2f} '
            f'voxels {entry["voxels"]:6d} observed {entry["observed_fraction"]:.2f}'
        )
    if result.report is not None:
        from revealnet_ros.scan2cad_report import report_table

        print(report_table(result.report).split('\n', 1)[0])
    if result.error:
        print(f'revealnet replay: error: {result.error}', file=sys.stderr)
        return 1
    return 0
