"""ament_python package neuro_mrac.

`ros2 run neuro_mrac <node>` looks for an executable named <node> under
``<prefix>/lib/neuro_mrac/``. A wheel installs console scripts in ``bin/`` only,
so each node also ships as a small POSIX-shell launcher installed as a data
file into ``lib/neuro_mrac/``. The launcher runs the interpreter of its own
prefix when there is one (a virtualenv), else ``python3`` (a colcon install), with
``-P``: the working directory is never put on ``sys.path``, so a node imports the
installed package (or what ``PYTHONPATH`` names) even when started from the
repository root, beside a ``neuro_mrac/`` source tree that may differ.

The per-sample MLP kernel (``neuro_mrac/core/_mlp_kernel.c``) is an optional
extension: where it cannot be compiled the package runs the numpy reference of
the same equations. It is built into the install only; the tests and benchmarks
run the installed package too (``test/conftest.py`` refuses an install that
differs from the source tree), so nothing is copied back into the source tree.
"""

import ast
import hashlib
import os
import stat
from glob import glob

from setuptools import Extension, find_packages, setup

package_name = 'neuro_mrac'

HERE = os.path.dirname(os.path.abspath(__file__))


def _node_table() -> tuple[tuple[str, ...], ...]:
    """``NODE_TABLE`` of neuro_mrac/registry.py, read as data, not imported.

    The package is not importable while setup.py runs: colcon and pip run it first.
    """
    path = os.path.join(HERE, package_name, 'registry.py')
    with open(path) as f:
        tree = ast.parse(f.read(), path)
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == 'NODE_TABLE' for t in node.targets):
            return ast.literal_eval(node.value)
    raise SystemExit(f'{path}: no NODE_TABLE literal')


# executable name -> module providing main(): one launcher a row of the node registry.
NODE_EXECUTABLES = {row[0]: row[1] for row in _node_table()}

LAUNCHER = """#!/bin/sh
# ros2 run launcher for {module}
prefix="$(cd "$(dirname "$0")/../.." && pwd)"
if [ -x "$prefix/bin/python3" ]; then py="$prefix/bin/python3"; else py=python3; fi
exec "$py" -P -m {module} "$@"
"""


def _write_launchers() -> list[str]:
    out_dir = os.path.join('build', 'ros2_run_launchers')
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for exe, module in NODE_EXECUTABLES.items():
        path = os.path.join(out_dir, exe)
        with open(path, 'w') as f:
            f.write(LAUNCHER.format(module=module))
        os.chmod(path, os.stat(path).st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
        paths.append(path)
    return paths


KERNEL_SOURCE = 'neuro_mrac/core/_mlp_kernel.c'
# The module carries the hash of the file it was compiled from: core/mlp.py checks it
# against the source installed beside it and refuses a stale build.
with open(os.path.join(HERE, KERNEL_SOURCE), 'rb') as f:
    KERNEL_SHA256 = hashlib.sha256(f.read()).hexdigest()

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench']),
    package_data={'neuro_mrac.core': ['_mlp_kernel.c']},
    ext_modules=[Extension('neuro_mrac.core._mlp_kernel', [KERNEL_SOURCE],
                           define_macros=[('NEURO_MRAC_KERNEL_SOURCE_SHA256',
                                           f'"{KERNEL_SHA256}"')],
                           extra_compile_args=['-O3'], optional=True)],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/config/paper', glob('config/paper/*.yaml')),
        ('lib/' + package_name, _write_launchers()),
    ],
    install_requires=['numpy>=1.24', 'PyYAML>=6', 'mcap>=1.2', 'mcap-ros2-support>=0.5',
                      'matplotlib>=3.7', 'setuptools'],
    extras_require={
        # rclpy with Fast DDS, std_msgs (every topic), lifecycle_msgs (plant_hw is a managed
        # node; rclpy pulls it in too), diagnostic_msgs (/diagnostics).
        'ros': ['ros-rclpy==9.1.2', 'ros-std-msgs==5.5.1', 'ros-rmw-fastrtps-cpp==9.3.3',
                'ros-lifecycle-msgs==2.3.0', 'ros-diagnostic-msgs==5.5.1'],
        # `neuro-mrac sweep --scheduler`: runs on an existing dask.distributed cluster.
        'cluster': ['dask>=2024.1', 'distributed>=2024.1'],
        # device drivers of plant_hw (Modbus, serial line)
        'hardware': ['pymodbus==3.11.4', 'pyserial==3.5'],
        # The tests also run a sweep on a two-worker LocalCluster and the drivers against
        # a Modbus server and a pty, hence dask, pymodbus and pyserial here too.
        'test': ['pytest>=7', 'rosbags>=0.10', 'ruff', 'colcon-core', 'colcon-ros',
                 'dask>=2024.1', 'distributed>=2024.1', 'pymodbus==3.11.4', 'pyserial==3.5'],
    },
    zip_safe=False,
    maintainer='neuro_mrac maintainers',
    maintainer_email='neuro-mrac@example.com',
    description='Online neuro-adaptive model-reference control as a ROS 2 node graph.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'neuro-mrac = neuro_mrac.cli:main',
        ],
    },
)
