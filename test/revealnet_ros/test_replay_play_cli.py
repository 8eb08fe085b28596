"""`revealnet play` helpers that need no ROS graph: remaps, pacing, message classes, arguments."""

import argparse

import pytest

from revealnet_ros.play_cli import add_arguments, message_class, parse_remaps, schedule


def test_parse_remaps():
    assert parse_remaps(['/a:=/b', 'c:=d']) == {'/a': '/b', 'c': 'd'}
    with pytest.raises(ValueError, match="FROM:=TO, got '/a=/b'"):
        parse_remaps(['/a=/b'])


def test_schedule_follows_bag_time_and_rate():
    stamps = [5_000_000_000, 5_100_000_000, 5_400_000_000]
    assert schedule(stamps, 1.0) == pytest.approx([0.0, 0.1, 0.4])
    assert schedule(stamps, 2.0) == pytest.approx([0.0, 0.05, 0.2])
    assert schedule([], 1.0) == []
    with pytest.raises(ValueError, match='rate must be positive'):
        schedule(stamps, 0.0)


def test_message_class_and_arguments():
    from sensor_msgs.msg import Image

    assert message_class('sensor_msgs/msg/Image') is Image
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(['bag', '--rate', '2', '--topics', '/a', '/b', '--best-effort'])
    assert (args.bag, args.rate, args.topics, args.best_effort) == ('bag', 2.0, ['/a', '/b'], True)
