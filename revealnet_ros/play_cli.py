"""
``revealnet play BAG``: publish a bag into a live ROS 2 graph at recorded speed.

``ros2 bag play`` does not exist with the PyPI ROS wheels. This reads the bag with rosbags (MCAP or
sqlite3, damaged files too, see :mod:`revealnet_ros.bag_io`) and publishes each message's raw CDR
bytes with rclpy (no deserialisation), paced by the bag timestamps divided by ``--rate``. Needs
rclpy; it is imported only when the command runs.
"""

import sys
import time


def add_arguments(parser) -> None:
    parser.add_argument('bag', metavar='BAG', help='rosbag2 folder or .mcap / .db3 file')
    parser.add_argument('--rate', type=float, default=1.0, help='speed factor (2 = twice as fast)')
    parser.add_argument(
        '--topics',
        nargs='+',
        default=None,
        metavar='TOPIC',
        help='publish only these topics (default: all)',
    )
    parser.add_argument(
        '--remap',
        nargs='+',
        default=[],
        metavar='FROM:=TO',
        help='publish topic FROM under the name TO',
    )
    parser.add_argument(
        '--start-delay-s',
        type=float,
        default=1.0,
        help='wait this long after creating the publishers (discovery)',
    )
    parser.add_argument('--qos-depth', type=int, default=10)
    parser.add_argument(
        '--best-effort',
        action='store_true',
        help='publish best effort (default reliable, which also reaches best-effort subscribers)',
    )
    parser.add_argument('--loop', action='store_true', help='start again at the end')


def parse_remaps(remaps: list[str]) -> dict[str, str]:
    """``['a:=b', ...]`` -> ``{'a': 'b'}``; ValueError naming a malformed entry."""
    out = {}
    for item in remaps:
        source, sep, target = item.partition(':=')
        if not sep or not source or not target:
            raise ValueError(f'remap must look like FROM:=TO, got {item!r}')
        out[source] = target
    return out


def message_class(msgtype: str):
    """The rclpy class of ``'pkg/msg/Name'``."""
    from msg_adapters.types import rclpy_types

    return rclpy_types().cls(msgtype)


def schedule(stamps_ns: list[int], rate: float) -> list[float]:
    """Seconds after the start at which each message is due (bag time / rate)."""
    if not rate > 0:
        raise ValueError(f'rate must be positive, got {rate}')
    if not stamps_ns:
        return []
    t0 = stamps_ns[0]
    return [(t - t0) / 1e9 / rate for t in stamps_ns]


def run(args) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from revealnet_ros.bag_io import BagReadError, open_bag

    try:
        remaps = parse_remaps(args.remap)
        schedule([0], args.rate)
        source = open_bag(args.bag)
    except ValueError as err:
        print(f'revealnet play: error: {err}', file=sys.stderr)
        return 2
    if source.method.startswith('rosbag1'):  # its bytes are not CDR: never publish them as such
        source.close()
        print(
            f'revealnet play: error: {args.bag} is a ROS 1 bag; play publishes rosbag2 bags only '
            '(revealnet replay reads ROS 1 bags)',
            file=sys.stderr,
        )
        return 2
    topics = [t for t in source.topics if args.topics is None or t.name in args.topics]
    missing = sorted(set(args.topics or ()) - {t.name for t in source.topics})
    if missing or not topics:
        print(
            f'revealnet play: error: topics {missing or args.topics} not in {args.bag}; '
            f'topics: {", ".join(t.name for t in source.topics)}',
            file=sys.stderr,
        )
        return 2
    rclpy.init()
    node = rclpy.create_node('revealnet_play')
    status = 0
    try:
        qos = QoSProfile(
            depth=args.qos_depth,
            reliability=(
                ReliabilityPolicy.BEST_EFFORT if args.best_effort else ReliabilityPolicy.RELIABLE
            ),
        )
        publishers = {}
        for topic in topics:
            try:
                cls = message_class(topic.msgtype)
            except (ImportError, AttributeError, ValueError):
                node.get_logger().warning(f'{topic.name}: no rclpy type {topic.msgtype}, skipped')
                continue
            publishers[topic.name] = node.create_publisher(
                cls, remaps.get(topic.name, topic.name), qos
            )
        time.sleep(max(args.start_delay_s, 0.0))
        while True:
            published, error = _play_once(source, publishers, args.rate)
            node.get_logger().info(f'published {published} messages from {args.bag}')
            if error:
                node.get_logger().error(
                    f'{args.bag}: {error}; published {published} messages before the damage'
                )
                status = 1
                break
            if not args.loop:
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except BagReadError as err:
        print(f'revealnet play: error: {err}', file=sys.stderr)
        status = 1
    finally:
        source.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return status


def _play_once(source, publishers: dict, rate: float) -> tuple[int, str | None]:
    """Publish every message at its due time; returns (count, error text or None)."""
    start_wall = time.monotonic()
    t0 = None
    published = 0
    messages = source.messages(list(publishers))
    while True:
        try:
            topic, stamp_ns, raw = next(messages)
        except StopIteration:
            return published, None
        except Exception as err:  # damaged storage: stop, report
            return published, str(err)
        t0 = stamp_ns if t0 is None else t0
        due = start_wall + schedule([t0, stamp_ns], rate)[1]
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        publishers[topic].publish(bytes(raw))
        published += 1
