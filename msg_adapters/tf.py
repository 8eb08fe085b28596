"""
``tf2_msgs/TFMessage`` (``/tf``, ``/tf_static``) -> ``StampedTransform`` records, and into a
``TFBuffer`` (both from ``revealnet_core.geometry.tf_buffer``).

Duck-typed on field names, so rclpy messages and rosbags-deserialized ones both work: each of
``msg.transforms`` is a ``geometry_msgs/TransformStamped`` giving ``T_parent_child`` from
``header.frame_id`` (parent) to ``child_frame_id``, translation in metres, rotation ``(x, y, z,
w)``, stamp ``header.stamp`` (nanoseconds here).
"""

from dataclasses import dataclass, field

from msg_adapters.types import header_stamp_ns
from revealnet_core.geometry.tf_buffer import StampedTransform, TFBuffer, TFError, TFInvalidError


def transform_from_stamped(msg) -> StampedTransform:
    """The record of one ``geometry_msgs/TransformStamped`` (the buffer checks the values)."""
    t, q = msg.transform.translation, msg.transform.rotation
    return StampedTransform(
        parent=str(msg.header.frame_id),
        child=str(msg.child_frame_id),
        stamp_ns=header_stamp_ns(msg),
        translation=(float(t.x), float(t.y), float(t.z)),
        quaternion_xyzw=(float(q.x), float(q.y), float(q.z), float(q.w)),
    )


def transforms_from_tf_message(msg) -> list[StampedTransform]:
    """The records of every transform of a ``tf2_msgs/TFMessage``, in message order."""
    return [transform_from_stamped(ts) for ts in msg.transforms]


@dataclass
class FeedResult:
    """What :func:`feed` did with one message's transforms."""

    stored: int = 0  # transforms stored (notices included)
    errors: list[TFError] = field(default_factory=list)  # refused ones, in message order
    notices: list[str] = field(default_factory=list)  # 'reparent' / 'time_jump' of stored ones

    @property
    def error_causes(self) -> list[str]:
        """The ``cause`` of each refused transform (``SET_CAUSES``)."""
        return [e.cause for e in self.errors]


def feed(buffer: TFBuffer, msg, static: bool) -> FeedResult:
    """
    Add every transform of a ``tf2_msgs/TFMessage`` to ``buffer`` (``static``: from
    ``/tf_static``). A bad transform is refused alone: the others are still stored.
    """
    result = FeedResult()
    for ts in msg.transforms:
        try:
            record = transform_from_stamped(ts)
        except (TypeError, ValueError) as exc:
            result.errors.append(TFInvalidError('bad_transform', f'unreadable transform: {exc}'))
            continue
        try:
            notice = buffer.set_transform(
                record.parent,
                record.child,
                record.stamp_ns,
                record.translation,
                record.quaternion_xyzw,
                static,
            )
        except TFError as exc:
            result.errors.append(exc)
            continue
        result.stored += 1
        if notice is not None:
            result.notices.append(notice)
    return result
