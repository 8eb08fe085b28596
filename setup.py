from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'revealnet'
here = os.path.dirname(os.path.abspath(__file__))


def read_requirements(name):
    """Pinned requirements from requirements/<name>.txt, the one place they are listed."""
    with open(os.path.join(here, 'requirements', f'{name}.txt')) as f:
        return [line.strip() for line in f if line.strip() and not line.startswith('#')]


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'bench']),
    package_data={
        'revealnet_core': ['weights/*.pt', 'weights/*.md', 'weights/*.json'],
        # The interface packages built by revealnet_ros.interfaces.build (and their .msg texts,
        # registered into the replay's rosbags typestore).
        'revealnet_ros.interfaces': ['*/package.xml', '*/CMakeLists.txt', '*/msg/*.msg'],
    },
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*')),
        ('share/' + package_name + '/launch', glob('launch/*')),
    ],
    install_requires=['setuptools'],
    extras_require={
        'core': read_requirements('core'),
        'ros': read_requirements('ros'),
        'dev': read_requirements('dev'),
    },
    zip_safe=True,
    maintainer='RevealNet ROS maintainers',
    maintainer_email='revealnet@example.org',
    description='RevealNet semantic instance completion of RGB-D scans for ROS 2.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'revealnet = revealnet_ros.cli:main',
            'revealnet_node = revealnet_ros.node:main',
        ],
    },
)
