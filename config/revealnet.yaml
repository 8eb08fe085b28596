/**:
  ros__parameters:
    # Fixed frame of the poses and of every output; poses in another frame are dropped.
    world_frame: 'map'
    # Message type on the pose topic: pose_stamped, transform_stamped or odometry. The pose is
    # T_world_cam of the depth camera optical frame (no tf2 here, so it comes on a topic).
    pose_type: 'pose_stamped'
    # TSDF voxel edge length (the paper uses 4.69 cm).
    voxel_size_m: 0.0469
    # TSDF truncation distance in voxels.
    truncation_voxels: 3.0
    # Depth readings closer than this are ignored.
    min_depth_m: 0.1
    # Depth readings farther than this are ignored.
    max_depth_m: 4.0
    # Cap of the per-voxel fusion weight (running average window).
    max_weight: 64.0
    # Volume memory cap; frames that would grow the volume past it are dropped.
    max_memory_mb: 4096.0
    # Fuse every n-th depth pixel in each direction (1 = full resolution).
    integrate_stride_px: 1
    # Largest stamp difference between paired depth, colour and pose messages.
    sync_slop_s: 0.02
    # Synchronised frames waiting for fusion; when full the oldest frame is dropped.
    queue_size: 15
    # Reliability of the input subscriptions: best_effort (sensor data) or reliable.
    input_qos_reliability: 'best_effort'
    # History depth of the input subscriptions.
    input_qos_depth: 10
    # Colour keyframes kept for the network colour stream.
    max_keyframes: 60
    # Keyframes are stored resized to this width.
    keyframe_width_px: 160
    # Keyframes are stored resized to this height.
    keyframe_height_px: 120
    # A frame becomes a keyframe after the camera moved this far ...
    keyframe_min_translation_m: 0.25
    # ... or turned this much since the last keyframe.
    keyframe_min_rotation_deg: 15.0
    # Network checkpoint; '' = the shipped weights.
    weights_path: ''
    # Use a small randomly initialised network instead of weights (tests, no weights).
    untrained_model: false
    # Torch device for fusion and inference (cpu, cuda, cuda:0, ...).
    device: 'cpu'
    # Torch CPU threads of the node (0 = torch default). 1 keeps fusion fast on a shared CPU:
    # with 2 threads on 2 busy cores one integration took 200-500 ms instead of 10 ms.
    torch_threads: 1
    # Detections scoring below this are not reported.
    score_threshold: 0.5
    # Keyframes the network back-projects colour features from.
    max_views: 20
    # Network passes on flipped / rotated copies of the scene, fused (1, 2, 4 or 8): 8 is the
    # most accurate, 1 about 8x faster.
    augmentations: 8
    # Run completion periodically at this rate; 0 = only on ~/complete.
    complete_rate_hz: 0.0
    # Also publish the fused surface on ~/scene/mesh at this rate (it is always published after
    # a completion); 0 = only after completions.
    mesh_rate_hz: 0.0
    # Most triangles in the ~/scene/mesh marker (evenly thinned).
    mesh_max_triangles: 20000
    # Publish /diagnostics at this rate.
    diagnostics_rate_hz: 1.0
    # Volume file (.npz) written by ~/save and loaded at start-up when it exists; '' = none.
    volume_path: ''
    # A warning for the same cause is repeated at most once per this period.
    warn_throttle_s: 10.0
