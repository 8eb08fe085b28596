"""
Where a replay's results go: the ``--out`` folder, checked before the recording is read
(:func:`check_output_dir`; :mod:`revealnet_core.io.results` writes it), and the optional MCAP bag
of the node's output topics (:class:`OutputBag`).
"""

import os
import shutil

from msg_adapters.collision import collision_object_from_object, collision_remove
from msg_adapters.detections import detection3d_array_from_objects
from msg_adapters.mesh import mesh_marker_from_trimesh
from msg_adapters.objects import marker_array_from_objects, point_cloud_from_objects
from revealnet_core.io.results import RESULT_ENTRIES

REPORT_ENTRIES = ('scan2cad_report.md', 'scan2cad_report.json')  # --scan2cad, in --out
OUTPUT_TOPICS = {
    'markers': ('/revealnet/objects/markers', 'visualization_msgs/msg/MarkerArray'),
    'points': ('/revealnet/objects/points', 'sensor_msgs/msg/PointCloud2'),
    'mesh': ('/revealnet/scene/mesh', 'visualization_msgs/msg/Marker'),
    'detections': ('/revealnet/detections', 'vision_msgs/msg/Detection3DArray'),
    'collision': ('/collision_object', 'moveit_msgs/msg/CollisionObject'),
}


class OutputBag:
    """
    MCAP bag of the node's output topics, written with rosbags types.

    The bag is written in ``.<name>.partial/<name>`` beside ``path`` and moved to ``path`` when
    closed, so ``path`` only ever holds a finished bag; a crashed run leaves the partial folder,
    which the next run removes (it used to leave a 43-byte bag that blocked every later run).
    ``types`` is the Jazzy typestore plus the project's interfaces (``vision_msgs``,
    ``moveit_msgs``, ...: ``revealnet_ros.interfaces.register_bag_types``).
    """

    def __init__(self, path: str):
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import get_typestore, Stores

        from msg_adapters.types import RosbagsTypes
        from revealnet_ros.interfaces import register_bag_types

        self.path = os.path.abspath(path)
        if os.path.exists(self.path):
            raise ValueError(f'--out-bag {path} already exists')
        self._name = name = os.path.basename(self.path.rstrip(os.sep))
        self._partial = os.path.join(os.path.dirname(self.path), f'.{name}.partial')
        if os.path.isdir(self._partial):
            shutil.rmtree(self._partial)  # left by a run that crashed
        os.makedirs(self._partial)
        self.types = RosbagsTypes(register_bag_types(get_typestore(Stores.ROS2_JAZZY)))
        self._writer = Writer(
            os.path.join(self._partial, name), version=9, storage_plugin=StoragePlugin.MCAP
        )
        self._writer.open()
        self._connections = {
            key: self._writer.add_connection(topic, msgtype, typestore=self.types.typestore)
            for key, (topic, msgtype) in OUTPUT_TOPICS.items()
        }
        self.messages = 0

    def write(self, key: str, stamp_ns: int, msg) -> None:
        msgtype = OUTPUT_TOPICS[key][1]
        raw = self.types.typestore.serialize_cdr(msg, msgtype)
        self._writer.write(self._connections[key], int(stamp_ns), raw)
        self.messages += 1

    def write_objects(self, objects, frame_id: str, stamp_ns: int, tracks=None) -> None:
        """
        The objects as the node publishes them, at ``stamp_ns`` (ns), in frame ``frame_id``:
        markers, points, detections and, with ``tracks`` (the completion's ``TrackUpdate``), a
        CollisionObject ADD per object added or updated and a REMOVE per id removed.
        """
        types = self.types
        self.write(
            'markers',
            stamp_ns,
            marker_array_from_objects(objects, frame_id, stamp_ns, types=types),
        )
        self.write(
            'points', stamp_ns, point_cloud_from_objects(objects, frame_id, stamp_ns, types=types)
        )
        self.write(
            'detections',
            stamp_ns,
            detection3d_array_from_objects(objects, frame_id, stamp_ns, types=types),
        )
        if tracks is None:
            return
        changed = set(tracks.added) | set(tracks.updated)
        for obj in objects:  # ADD replaces an object of the same id in MoveIt's scene
            if obj.id in changed:
                self.write(
                    'collision',
                    stamp_ns,
                    collision_object_from_object(obj, frame_id, stamp_ns, types=types),
                )
        for object_id in tracks.removed:
            self.write(
                'collision', stamp_ns, collision_remove(object_id, frame_id, stamp_ns, types)
            )

    def write_mesh(self, mesh, frame_id: str, stamp_ns: int) -> None:
        """The scene mesh (a trimesh) at ``stamp_ns`` (ns), in frame ``frame_id``."""
        self.write(
            'mesh', stamp_ns, mesh_marker_from_trimesh(mesh, frame_id, stamp_ns, types=self.types)
        )

    def close(self) -> None:
        """Finish the bag and move it to its path."""
        self._writer.close()
        os.replace(os.path.join(self._partial, self._name), self.path)
        os.rmdir(self._partial)


def check_output_dir(
    out_dir: str, out_bag: str | None = None, keep_entries: tuple[str, ...] = ()
) -> None:
    """
    Raise ValueError naming the problem when ``out_dir`` cannot take the outputs (a file, under
    a file, not writable, or a folder holding files that are not a replay result, which the
    swap of the whole folder would delete); checked before the bag is read, so a long replay
    never fails at the end. Nothing is created here.
    """
    path = os.path.abspath(out_dir)
    if os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f'--out {out_dir} is a file, not a folder')
    existing = path
    while not os.path.exists(existing):
        existing = os.path.dirname(existing)
    if not os.path.isdir(existing):
        raise ValueError(f'--out {out_dir}: {existing} is a file, not a folder')
    parent = os.path.dirname(path) if existing == path else existing
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(
            f'--out {out_dir}: {parent} is not writable (the result is written beside '
            'the folder and swapped in when complete)'
        )
    if os.path.isdir(path):
        foreign = sorted(
            name
            for name in os.listdir(path)
            if name not in RESULT_ENTRIES + REPORT_ENTRIES
            and name not in keep_entries
            and not (name.startswith('.') and name.endswith('.tmp'))
        )
        if foreign:
            raise ValueError(
                f'--out {out_dir} holds files that are not a replay result '
                f'({", ".join(foreign[:5])}{", ..." if len(foreign) > 5 else ""}); the whole '
                'folder is replaced by the new result: choose a new or empty folder'
            )
    if out_bag:
        bag = os.path.abspath(out_bag)
        if os.path.commonpath([bag, path]) == path:
            raise ValueError(
                f'--out-bag {out_bag} must not be inside --out {out_dir} (the folder is '
                'replaced as a whole)'
            )
