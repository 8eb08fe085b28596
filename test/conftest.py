"""
The ``ros`` marker, set at collection so that no test file has to carry it.

A test is marked ``ros`` (it needs rclpy's runtime or a live ROS graph) when it uses the ROS
fixtures of ``test/revealnet_ros/conftest.py`` (``ros_env``, which ``start_node`` and ``graph``
request), or when it imports rclpy, at the top of its module or in its own body. Tests that only
build ROS message classes are not ``ros``. ``slow`` (more than a few seconds each) is set in the
test files. Both are registered in ``pytest.ini``; ``make check`` leaves both out.
"""

import ast
import functools
import inspect
import textwrap

import pytest

ROS_FIXTURES = frozenset({'ros_env'})


def _imports_rclpy(statements) -> bool:
    """Whether an ``import rclpy...`` / ``from rclpy... import`` is among ``statements``."""
    for node in statements:
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names = [node.module or '']
        else:
            continue
        if any(name.split('.')[0] == 'rclpy' for name in names):
            return True
    return False


def _top_level(tree: ast.Module):
    """The module's statements outside functions and classes (``if`` / ``try`` bodies included)."""
    stack = list(tree.body)
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            continue
        yield node
        stack.extend(ast.iter_child_nodes(node))


@functools.cache
def _module_imports_rclpy(path: str) -> bool:
    with open(path, encoding='utf-8') as f:
        return _imports_rclpy(_top_level(ast.parse(f.read(), path)))


def _function_imports_rclpy(function) -> bool:
    try:
        source = textwrap.dedent(inspect.getsource(function))
    except (OSError, TypeError):
        return False
    return _imports_rclpy(ast.walk(ast.parse(source)))


def needs_ros(item) -> bool:
    if ROS_FIXTURES.intersection(getattr(item, 'fixturenames', ())):
        return True
    path = str(item.path)
    if path.endswith('.py') and _module_imports_rclpy(path):
        return True
    function = getattr(item, 'function', None)
    return function is not None and _function_imports_rclpy(function)


def pytest_collection_modifyitems(config, items):
    for item in items:
        if needs_ros(item):
            item.add_marker(pytest.mark.ros)
