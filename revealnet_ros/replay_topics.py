"""
The topics a replay reads from a bag (:func:`select_topics`): found by type and name, raw images
before compressed ones (image_transport's ``.../compressed``, ``.../compressedDepth``); a bag with
the depth images of several cameras needs ``ReplayConfig.camera`` (a namespace) or is an error
listing them.
"""

from msg_adapters.pose import POSE_READERS
from revealnet_ros.replay_config import ReplayConfig

IMAGE = 'sensor_msgs/msg/Image'
COMPRESSED_IMAGE = 'sensor_msgs/msg/CompressedImage'
IMAGE_TYPES = (IMAGE, COMPRESSED_IMAGE)
TRANSPORT_SUFFIXES = ('/compressedDepth', '/compressed')  # image_transport's topic names
CAMERA_INFO = 'sensor_msgs/msg/CameraInfo'
TF_MESSAGE = 'tf2_msgs/msg/TFMessage'
TF_TYPES = (TF_MESSAGE, 'tf/msg/tfMessage')  # ROS 2 and ROS 1 bags (ROS 1's tf2_msgs too)
POSE_TYPES = tuple(POSE_READERS)
ROLES = ('color', 'depth', 'camera_info', 'pose', 'tf', 'tf_static')


def _has(name: str, *words: str) -> bool:
    name = name.lower()
    return any(word in name for word in words)


def _pick(role: str, candidates: list, prefer) -> str | None:
    if len(candidates) <= 1:
        return candidates[0].name if candidates else None
    preferred = [t for t in candidates if prefer(t.name)]
    if len(preferred) == 1:
        return preferred[0].name
    listing = ', '.join(f'{t.name} ({t.msgtype})' for t in candidates)
    raise ValueError(
        f'ambiguous {role} topic: candidates {listing}; choose one with '
        f'--{role.replace(" ", "-")}-topic'
    )


def base_topic(topic: str) -> str:
    """The image topic of an image_transport topic: ``/cam/image/compressed`` -> ``/cam/image``."""
    for suffix in TRANSPORT_SUFFIXES:
        if topic.endswith(suffix):
            return topic[: -len(suffix)]
    return topic


def _namespace(topic: str | None) -> str:
    return base_topic(topic).rsplit('/', 1)[0] if topic else ''


def camera_namespace(topic: str) -> str:
    """
    The camera an image topic belongs to: the namespace before its first name part that says
    depth / color / colour / rgb / image (``/robot/cam1/aligned_depth_to_color/image_raw`` ->
    ``/robot/cam1``), else the topic's own namespace.
    """
    parts = base_topic(topic).split('/')
    for i, part in enumerate(parts[1:], 1):
        if _has(part, 'depth', 'color', 'colour', 'rgb', 'image'):
            return '/'.join(parts[:i])
    return _namespace(topic)


def _under(topic: str, namespace: str) -> bool:
    namespace = '/' + namespace.strip('/')
    return namespace == '/' or topic == namespace or topic.startswith(namespace + '/')


def _image_candidates(topics: list, depth: bool) -> list:
    """
    Depth (``depth``) or colour image topics: raw Image topics when there are any, else
    CompressedImage ones (depth: ``.../compressedDepth`` preferred over ``.../compressed`` of
    the same image; colour: never a ``compressedDepth`` topic). Names are judged without the
    transport suffix (``/cam/color/image_raw/compressedDepth`` is not a depth image).
    """

    def wanted(t) -> bool:
        return _has(base_topic(t.name), 'depth') == depth

    raw = [t for t in topics if t.msgtype == IMAGE and wanted(t)]
    if raw:
        return raw
    compressed = [
        t
        for t in topics
        if t.msgtype == COMPRESSED_IMAGE
        and wanted(t)
        and (depth or not t.name.endswith('/compressedDepth'))
    ]
    by_image = {}
    for t in compressed:
        held = by_image.get(base_topic(t.name))
        if held is None or t.name.endswith('/compressedDepth'):
            by_image[base_topic(t.name)] = t
    return list(by_image.values())


def _cameras_listing(topics: list, depths: list) -> str:
    colours = _image_candidates(topics, depth=False)
    parts = []
    for namespace in sorted({camera_namespace(t.name) for t in depths}):
        mine = [t.name for t in depths if camera_namespace(t.name) == namespace]
        colour = [t.name for t in colours if camera_namespace(t.name) == namespace]
        parts.append(
            f'{namespace or "/"} (depth {", ".join(mine)}'
            + (f'; color {", ".join(colour)}' if colour else '')
            + ')'
        )
    return ', '.join(parts)


def select_topics(topics: list, config: ReplayConfig = ReplayConfig()) -> dict[str, str | None]:
    """
    Map roles ``color``, ``depth``, ``camera_info``, ``pose``, ``tf``, ``tf_static`` to topics.

    Image topics with "depth" in the name are depth candidates, the other image topics colour
    candidates (several: the one of the depth image's camera, then the one named "color" or
    "rgb"); raw ``sensor_msgs/Image`` topics are taken when there are any, else
    ``CompressedImage`` ones (image_transport's ``.../compressed``, ``.../compressedDepth``).
    Depth images of several cameras (``camera_namespace``) are an error listing the cameras:
    ``config.camera`` (a namespace) keeps the image and camera-info topics under it. Several
    CameraInfo topics: the one next to the depth topic, else next to the colour topic; several
    pose topics (PoseStamped, TransformStamped, Odometry): the one under the camera, else the one
    named "pose"; TFMessage topics (``tf2_msgs`` or ROS 1 ``tf/tfMessage``) named "...tf_static"
    are ``tf_static`` candidates, the others ``tf`` candidates (several: ``/tf_static``,
    ``/tf``). Overrides in ``config`` win. Colour may be absent (geometry only), and so may tf.
    The pose follows ``config.pose_source``: ``'topic'`` needs a pose topic, ``'tf'`` ignores pose
    topics (``pose`` None) and needs a tf topic, ``'auto'`` takes a pose topic when there is one,
    else tf. Depth and camera info are required. Raises ValueError listing the candidates.
    """
    by_name = {t.name: t for t in topics}
    listing = ', '.join(f'{t.name} ({t.msgtype})' for t in topics) or 'none'
    if config.pose_source == 'tf' and config.pose_topic is not None:
        raise ValueError(f'--pose-topic {config.pose_topic} with --pose-source tf: choose one')
    roles = {
        'color': (config.color_topic, IMAGE_TYPES),
        'depth': (config.depth_topic, IMAGE_TYPES),
        'camera_info': (config.camera_info_topic, (CAMERA_INFO,)),
        'pose': (config.pose_topic, POSE_TYPES),
        'tf': (config.tf_topic, TF_TYPES),
        'tf_static': (config.tf_static_topic, TF_TYPES),
    }
    chosen = {}
    for role, (override, types) in roles.items():
        if override is None:
            continue
        if override not in by_name:
            raise ValueError(
                f'--{role.replace("_", "-")}-topic {override} is not in the bag; topics: {listing}'
            )
        if by_name[override].msgtype not in types:
            raise ValueError(
                f'{override} has type {by_name[override].msgtype}, expected {" or ".join(types)}'
            )
        chosen[role] = override
    camera = config.camera
    in_camera = [
        t
        for t in topics
        if t.name not in chosen.values()
        and (
            camera is None
            or t.msgtype not in IMAGE_TYPES + (CAMERA_INFO,)
            or _under(t.name, camera)
        )
    ]
    if camera is not None and not any(
        t.msgtype in IMAGE_TYPES and _under(t.name, camera) for t in topics
    ):
        raise ValueError(f'--camera {camera}: no image topic under it; topics: {listing}')
    if 'depth' not in chosen:
        depths = _image_candidates(in_camera, depth=True)
        cameras = {camera_namespace(t.name) for t in depths}
        if len(cameras) > 1:
            names = ', '.join(f'{t.name} ({t.msgtype})' for t in depths)
            raise ValueError(
                f'ambiguous depth topic: candidates {names} of {len(cameras)} cameras: '
                f'{_cameras_listing(in_camera, depths)}; choose one with --camera NAMESPACE '
                '(or --depth-topic)'
            )
        chosen['depth'] = _pick('depth', depths, lambda n: not _has(base_topic(n), 'color', 'rgb'))
    if 'color' not in chosen:
        colours = [
            t for t in _image_candidates(in_camera, depth=False) if t.name != chosen['depth']
        ]
        if len(colours) > 1 and chosen['depth']:
            near = [
                t for t in colours if camera_namespace(t.name) == camera_namespace(chosen['depth'])
            ]
            colours = near or colours
        chosen['color'] = _pick(
            'color', colours, lambda n: _has(base_topic(n), 'color', 'colour', 'rgb')
        )
    if 'camera_info' not in chosen:
        infos = [t for t in in_camera if t.msgtype == CAMERA_INFO]
        for anchor in (chosen['depth'], chosen['color']):
            near = [t for t in infos if _namespace(t.name) == _namespace(anchor)]
            if len(infos) > 1 and len(near) == 1:
                chosen['camera_info'] = near[0].name
                break
        else:
            chosen['camera_info'] = _pick('camera info', infos, lambda n: False)
    for role in ('depth', 'camera_info'):
        if chosen[role] is None:
            where = f' under --camera {camera}' if camera is not None else ' in the bag'
            raise ValueError(f'no {role.replace("_", " ")} topic{where}; topics: {listing}')
    tfs = [t for t in topics if t.msgtype in TF_TYPES and t.name not in chosen.values()]
    if 'tf_static' not in chosen:
        chosen['tf_static'] = _pick(
            'tf static',
            [t for t in tfs if t.name.rstrip('/').endswith('tf_static')],
            lambda n: n == '/tf_static',
        )
    if 'tf' not in chosen:
        chosen['tf'] = _pick(
            'tf',
            [t for t in tfs if not t.name.rstrip('/').endswith('tf_static')],
            lambda n: n == '/tf',
        )
    has_tf = chosen['tf'] is not None or chosen['tf_static'] is not None
    if config.pose_source == 'tf':
        chosen['pose'] = None
        if not has_tf:
            raise ValueError(
                f'--pose-source tf: no tf topic ({TF_MESSAGE}) in the bag; topics: {listing}'
            )
    elif 'pose' not in chosen:
        candidates = [t for t in topics if t.msgtype in POSE_TYPES]
        if camera is not None:  # not the poses of another camera; under this one if several
            others = {
                camera_namespace(t.name)
                for t in topics
                if t.msgtype in IMAGE_TYPES and not _under(t.name, camera)
            } - {''}
            candidates = [t for t in candidates if not any(_under(t.name, o) for o in others)]
            candidates = [t for t in candidates if _under(t.name, camera)] or candidates
        if candidates or config.pose_source == 'topic' or not has_tf:
            chosen['pose'] = _pick('pose', candidates, lambda n: n.rstrip('/').endswith('pose'))
        else:
            chosen['pose'] = None  # auto: poses from tf
        if chosen['pose'] is None and (config.pose_source == 'topic' or not has_tf):
            raise ValueError(
                'no pose topic in the bag (PoseStamped, TransformStamped or Odometry)'
                + ('' if config.pose_source == 'topic' else f' and no tf topic ({TF_MESSAGE})')
                + f'; topics: {listing}'
            )
    return {role: chosen.get(role) for role in ROLES}
