"""Layers: the core never imports the ROS layer, the message adapters or rclpy."""

import os
import subprocess
import sys

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

CHECK = r"""
import importlib, pkgutil, sys
import revealnet_core
names = ['revealnet_core'] + [m.name for m in pkgutil.walk_packages(
    revealnet_core.__path__, 'revealnet_core.')]
for name in names:
    importlib.import_module(name)
outer = sorted(m for m in sys.modules
               if m.split('.')[0] in ('rclpy', 'msg_adapters', 'revealnet_ros'))
print(len(names), outer)
"""


def test_core_modules_import_nothing_of_the_outer_layers():
    result = subprocess.run(
        [sys.executable, '-c', CHECK],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    count, outer = result.stdout.strip().split(' ', 1)
    assert int(count) > 40  # every module was imported
    assert outer == '[]', outer


def test_nothing_refers_outside_the_repository():
    """No file names a folder beside the checkout (e.g. a shared design folder)."""
    result = subprocess.run(
        # the patterns are assembled so that this file does not match itself
        ['git', 'grep', '-n', '-I', '-F', '-e', '..' + '/shared', '-e', '/wo' + 'rk/'],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    hits = result.stdout.splitlines()
    assert hits == [], hits
