"""
The ROS interface packages the node needs that ROS 2 Jazzy from PyPI lacks, as released.

Each folder here is an ament_cmake interface package (``package.xml``, ``CMakeLists.txt``,
``msg/*.msg``) holding the released Jazzy definitions, or the subset the node uses, of
``tf2_msgs``, ``vision_msgs``, ``object_recognition_msgs`` and ``moveit_msgs``. A type hash
(RIHS01) depends only on a type and the types nested in it, so a subset package gives the same
hashes as the real one. ``make setup`` builds them into the venv with the rosidl wheels
(``python -m revealnet_ros.interfaces.build``); a real ROS install gets the real packages from
the distribution (rosdep) and the build skips them. The same .msg texts register into a rosbags
typestore (:func:`register_bag_types`), so bags written without ROS carry the same definitions.
"""

from pathlib import Path

INTERFACES_DIR = Path(__file__).resolve().parent

# In build order: a package comes after the ones it depends on.
PACKAGES = ('tf2_msgs', 'vision_msgs', 'object_recognition_msgs', 'moveit_msgs')


def msg_files(package: str) -> list[Path]:
    """The shipped ``.msg`` files of ``package``, sorted by name."""
    return sorted((INTERFACES_DIR / package / 'msg').glob('*.msg'))


def message_names(package: str) -> list[str]:
    """The message names shipped for ``package`` (``['TF2Error', 'TFMessage']`` ...)."""
    return [path.stem for path in msg_files(package)]


def message_definitions() -> dict[str, str]:
    """``{'pkg/msg/Name': msg text}`` for every shipped message, in build order."""
    return {
        f'{package}/msg/{path.stem}': path.read_text(encoding='utf-8')
        for package in PACKAGES
        for path in msg_files(package)
    }


def register_bag_types(typestore):
    """
    Register every shipped message into the rosbags ``typestore`` and return it.

    The definitions are parsed as ROS 2 .msg text (relative names resolve inside their own
    package). A type the store already holds (``tf2_msgs`` is in the Jazzy store) must have
    the same definition, otherwise rosbags raises ``TypesysError``.
    """
    from rosbags.typesys import get_types_from_msg

    types = {}
    for name, text in message_definitions().items():
        types.update(get_types_from_msg(text, name))
    typestore.register(types)
    return typestore
