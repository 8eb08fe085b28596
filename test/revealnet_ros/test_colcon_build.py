"""
``colcon build`` of the package in a temporary workspace, and the built executable starts.

colcon-core + colcon-ros (from the venv) identify the ament_python package from package.xml and
build it with setup.py; ament_package is not needed for that. The built ``revealnet_node`` is run
from the install space (PYTHONPATH = its site-packages, ahead of the editable checkout).
"""

import ast
import os
import shutil
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PACKAGE_ITEMS = (
    'setup.py',
    'setup.cfg',
    'package.xml',
    'resource',
    'config',
    'launch',
    'requirements',
    'revealnet_core',
    'msg_adapters',
    'revealnet_ros',
)


@pytest.fixture(scope='module')
def install_space(tmp_path_factory):
    workspace = tmp_path_factory.mktemp('colcon_ws')
    source = workspace / 'src' / 'revealnet'
    source.mkdir(parents=True)
    ignore = shutil.ignore_patterns('__pycache__', '*.pyc', '*.egg-info')
    for item in PACKAGE_ITEMS:
        path = os.path.join(REPO, item)
        if os.path.isdir(path):
            shutil.copytree(path, source / item, ignore=ignore)
        else:
            shutil.copy2(path, source / item)
    colcon = os.path.join(os.path.dirname(sys.executable), 'colcon')
    result = subprocess.run(
        [
            colcon,
            '--log-base',
            str(workspace / 'log'),
            'build',
            '--base-paths',
            'src',
            '--event-handlers',
            'console_direct+',
        ],
        cwd=workspace,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'Finished <<< revealnet' in result.stdout + result.stderr
    return workspace / 'install' / 'revealnet'


def installed_env(install, ros_env) -> dict:
    site = next((install / 'lib').glob('python3*/site-packages'))
    return dict(ros_env, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(install))


@pytest.mark.slow
def test_install_space_layout(install_space):
    share = install_space / 'share' / 'revealnet'
    for path in (
        share / 'package.xml',
        share / 'config' / 'revealnet.yaml',
        share / 'config' / 'fastdds_shm.xml',
        share / 'launch' / 'revealnet.launch.py',
        install_space / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'revealnet',
    ):
        assert path.is_file(), path
    assert os.access(install_space / 'lib' / 'revealnet' / 'revealnet_node', os.X_OK)


@pytest.mark.slow
def test_built_executable_help_runs_from_install(install_space, ros_env):
    env = installed_env(install_space, ros_env)
    exe = str(install_space / 'lib' / 'revealnet' / 'revealnet_node')
    result = subprocess.run([exe, '--help'], env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert 'tsdf.voxel_size_m (default 0.0469' in result.stdout
    where = subprocess.run(
        [sys.executable, '-c', 'import revealnet_ros.node as n; print(n.__file__)'],
        env=env,
        cwd=str(install_space),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert where.stdout.strip().startswith(str(install_space)), where.stdout + where.stderr


@pytest.mark.slow
def test_built_executable_starts(install_space, ros_env, start_node, node_params):
    env = installed_env(install_space, ros_env)
    exe = str(install_space / 'lib' / 'revealnet' / 'revealnet_node')
    node = start_node(
        dict(node_params, mesh_rate_hz=0.0), name='installed', executable=[exe], env_extra=env
    )
    assert node.alive()
    assert node.stop() == 0


def test_launch_file_is_valid_python():
    path = os.path.join(REPO, 'launch', 'revealnet.launch.py')
    with open(path) as f:
        tree = ast.parse(f.read(), path)
    names = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in names
    text = ast.unparse(tree)
    assert "executable='revealnet_node'" in text and 'revealnet.yaml' in text
