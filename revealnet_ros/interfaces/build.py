"""
Build the shipped interface packages into a prefix (the venv) with the rosidl + ament wheels.

    python -m revealnet_ros.interfaces.build --prefix .venv

``make setup`` runs it after the pip installs (requirements/ros_build.txt brings ament_cmake and
the rosidl generators; cmake, a C++ compiler and ninja or make come from the system). Each package
of :data:`revealnet_ros.interfaces.PACKAGES` is

- skipped when it already imports with the shipped messages and their type support: built here
  earlier from the same files (the stamp ``PREFIX/share/revealnet_interfaces/stamp.json`` holds a
  digest of each package's files), or provided by the environment (a real ROS install, where
  rosdep brings the released packages);
- otherwise configured, built and installed with cmake into the prefix, the layout of the ROS
  wheels: the Python package into ``lib/python3.X/site-packages``, the libraries into ``lib``
  (which the wheels' ``.pth`` hook puts on ``LD_LIBRARY_PATH`` for every Python process of the
  venv), the .msg/.idl/.json files and the ament index entries into ``share``. So
  ``import vision_msgs.msg`` works in the venv's Python with no environment set up by the user.

Before building, the wheels' exported CMake files, which name the Python and numpy include folders
of the machine that built the wheels, are pointed at this Python's (idempotent). The build folders
are kept under ``build/interfaces`` (git-ignored) so a rebuild is incremental; a log per package is
written there.
"""

import argparse
import hashlib
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import time

from revealnet_ros.interfaces import INTERFACES_DIR, message_names, PACKAGES

# Part of every package digest: raise it when a change here must rebuild installed packages.
BUILD_RECIPE_VERSION = '1'
STAMP_PATH = Path('share', 'revealnet_interfaces', 'stamp.json')
REPO = INTERFACES_DIR.parents[1]
# Paths of the wheels' build machine in their exported CMake files.
WHEEL_PYTHON_INCLUDE = '/opt/python/cp311-cp311/include/python3.11'
WHEEL_NUMPY_INCLUDE = '/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include'

# Run by the prefix's Python: the package imports and every shipped message loads its C type
# support (the generated extension module and the libraries in PREFIX/lib).
IMPORT_CHECK = """
import importlib
import sys

package, names = sys.argv[1], sys.argv[2:]
module = importlib.import_module(package + '.msg')
for name in names:
    cls = getattr(module, name)
    type(cls).__import_type_support__()
    if getattr(cls, '_TYPE_SUPPORT', None) is None:
        raise SystemExit(f'{package}/msg/{name}: no type support')
print(module.__file__)
"""


class BuildError(RuntimeError):
    """A build that cannot go on; the message says why and what to do."""


def package_digest(package: str) -> str:
    """A digest of the package's files (names and bytes) and of the build recipe."""
    digest = hashlib.sha256(BUILD_RECIPE_VERSION.encode())
    root = INTERFACES_DIR / package
    for path in sorted(p for p in root.rglob('*') if p.is_file()):
        digest.update(str(path.relative_to(root)).encode() + b'\0')
        digest.update(path.read_bytes() + b'\0')
    return digest.hexdigest()


def read_stamp(prefix: Path) -> dict[str, str]:
    try:
        return json.loads((prefix / STAMP_PATH).read_text())
    except (OSError, ValueError):
        return {}


def write_stamp(prefix: Path, stamp: dict[str, str]) -> None:
    path = prefix / STAMP_PATH
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(stamp, indent=2, sort_keys=True) + '\n')


def prefix_python(prefix: Path) -> str:
    """The prefix's own Python (a venv), else the one running this."""
    python = prefix / 'bin' / 'python'
    return str(python) if python.exists() else sys.executable


def child_env(prefix: Path) -> dict[str, str]:
    """This environment with the prefix first on the ament and CMake search paths."""
    env = dict(os.environ)
    # Let the wheels' bootstrap hook of a child Python set LD_LIBRARY_PATH for its own prefix.
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    for var in ('AMENT_PREFIX_PATH', 'CMAKE_PREFIX_PATH'):
        parts = [p for p in env.get(var, '').split(os.pathsep) if p and p != str(prefix)]
        env[var] = os.pathsep.join([str(prefix), *parts])
    return env


def check_import(python: str, package: str, env: dict[str, str]) -> tuple[bool, str]:
    """Whether ``package`` imports with all its shipped messages; its path or the error."""
    result = subprocess.run(
        [python, '-c', IMPORT_CHECK, package, *message_names(package)],
        env=env,
        cwd=str(Path.home()) if Path.home().is_dir() else None,
        capture_output=True,
        text=True,
        timeout=120,
    )
    if result.returncode == 0:
        return True, result.stdout.strip()
    lines = (result.stderr or result.stdout).strip().splitlines()
    return False, lines[-1] if lines else f'exit status {result.returncode}'


def find_tools() -> dict[str, str]:
    """cmake, a generator and a C++ compiler, or a BuildError that says what to install."""
    cmake = shutil.which('cmake')
    if cmake is None:
        raise BuildError(
            'cmake not found: the interface packages (tf2_msgs, vision_msgs, ...) are built '
            'with cmake >= 3.8. Install it (Debian/Ubuntu: apt-get install cmake) and run '
            'make setup again.'
        )
    compiler = os.environ.get('CXX') or shutil.which('c++') or shutil.which('g++')
    if not compiler or not shutil.which(compiler):
        raise BuildError(
            'no C++ compiler found (c++ / g++, or set CXX): the interface packages compile '
            'generated C/C++ type support. Install one (Debian/Ubuntu: apt-get install g++) and '
            'run make setup again.'
        )
    if shutil.which('ninja'):
        generator = 'Ninja'
    elif shutil.which('make'):
        generator = 'Unix Makefiles'
    else:
        raise BuildError('neither ninja nor make found: install one (apt-get install ninja-build)')
    return {'cmake': cmake, 'compiler': shutil.which(compiler), 'generator': generator}


def check_build_requirements(prefix: Path) -> None:
    for package in ('ament_cmake', 'rosidl_default_generators', 'python_cmake_module'):
        if not (prefix / 'share' / package / 'cmake').is_dir():
            raise BuildError(
                f'{package} is not installed in {prefix}: install the build requirements first '
                f'({prefix_python(prefix)} -m pip install -r requirements/ros_build.txt).'
            )


def include_dirs(python: str) -> tuple[str, str]:
    """This Python's include folder and numpy's, as the prefix's Python reports them."""
    code = (
        'import sysconfig, numpy\n'
        'print(sysconfig.get_paths()["include"])\n'
        'print(numpy.get_include())'
    )
    result = subprocess.run([python, '-c', code], capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise BuildError(f'{python} cannot report its include folders: {result.stderr.strip()}')
    python_include, numpy_include = result.stdout.split()
    return python_include, numpy_include


def patch_wheel_cmake_paths(prefix: Path, python: str) -> int:
    """Point the wheels' exported CMake files at this Python's include folders; files changed."""
    python_include, numpy_include = include_dirs(python)
    replacements = [
        (WHEEL_PYTHON_INCLUDE, python_include),
        (WHEEL_NUMPY_INCLUDE, numpy_include),
    ]
    replacements = [(old, new) for old, new in replacements if old != new]
    changed = 0
    for path in sorted((prefix / 'share').rglob('*.cmake')):
        text = path.read_text(encoding='utf-8', errors='surrogateescape')
        patched = text
        for old, new in replacements:
            patched = patched.replace(old, new)
        if patched != text:
            path.write_text(patched, encoding='utf-8', errors='surrogateescape')
            changed += 1
    return changed


def run_logged(command: list[str], log, env: dict[str, str], cwd: Path) -> None:
    log.write(f'$ {" ".join(command)}\n')
    log.flush()
    result = subprocess.run(command, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=cwd)
    if result.returncode != 0:
        raise subprocess.CalledProcessError(result.returncode, command)


def build_package(
    package: str,
    prefix: Path,
    python: str,
    build_root: Path,
    tools: dict[str, str],
    jobs: int,
    env: dict[str, str],
) -> None:
    """cmake configure, build and install of one package into ``prefix``; log in build_root."""
    source = INTERFACES_DIR / package
    build_dir = build_root / package
    build_dir.mkdir(parents=True, exist_ok=True)
    log_path = build_root / f'{package}.log'
    cache = build_dir / 'CMakeCache.txt'
    if cache.exists() and generator_of(cache) not in (None, tools['generator']):
        shutil.rmtree(build_dir)  # configured with another generator earlier
        build_dir.mkdir(parents=True)
    configure = [
        tools['cmake'],
        '-S',
        str(source),
        '-B',
        str(build_dir),
        '-G',
        tools['generator'],
        f'-DCMAKE_INSTALL_PREFIX={prefix}',
        f'-DCMAKE_PREFIX_PATH={prefix}',
        f'-DCMAKE_CXX_COMPILER={tools["compiler"]}',
        '-DCMAKE_BUILD_TYPE=Release',
        f'-DPython3_EXECUTABLE={python}',
        '-DBUILD_TESTING=OFF',
    ]
    with open(log_path, 'w') as log:
        try:
            run_logged(configure, log, env, build_dir)
            compile_ = [tools['cmake'], '--build', str(build_dir), '-j', str(jobs)]
            run_logged(compile_, log, env, build_dir)
            run_logged([tools['cmake'], '--install', str(build_dir)], log, env, build_dir)
        except subprocess.CalledProcessError as error:
            log.close()
            tail = ''.join(log_path.read_text(errors='replace').splitlines(True)[-40:])
            raise BuildError(
                f'{package}: `{" ".join(error.cmd[:3])} ...` failed (exit {error.returncode}); '
                f'full log: {log_path}\n{tail}'
            ) from None


def generator_of(cache: Path) -> str | None:
    for line in cache.read_text(errors='replace').splitlines():
        if line.startswith('CMAKE_GENERATOR:INTERNAL='):
            return line.split('=', 1)[1]
    return None


def default_build_dir() -> Path:
    if (REPO / 'setup.py').exists():
        return REPO / 'build' / 'interfaces'
    return Path.cwd() / 'build' / 'interfaces'


def build(
    prefix: Path,
    build_root: Path,
    packages: tuple[str, ...] = PACKAGES,
    force: bool = False,
    jobs: int | None = None,
    echo=print,
) -> dict[str, str]:
    """Bring ``packages`` up to date in ``prefix``; ``{package: what was done}``."""
    prefix = prefix.resolve()
    build_root = build_root.resolve()
    python = prefix_python(prefix)
    env = child_env(prefix)
    stamp = read_stamp(prefix)
    jobs = jobs or os.cpu_count() or 2
    done: dict[str, str] = {}
    prepared = None
    for package in packages:
        digest = package_digest(package)
        importable, where = check_import(python, package, env)
        if importable and not force:
            if stamp.get(package) == digest:
                done[package] = 'up to date'
                continue
            if package not in stamp:
                done[package] = f'provided by the environment ({where})'
                echo(f'{package}: already imports from {where}, not built')
                continue
        if prepared is None:
            tools = find_tools()
            check_build_requirements(prefix)
            patched = patch_wheel_cmake_paths(prefix, python)
            if patched:
                echo(f'pointed {patched} CMake files of the ROS wheels at this Python')
            prepared = tools
        echo(f'{package}: building into {prefix} (log: {build_root / (package + ".log")})')
        start = time.monotonic()
        build_package(package, prefix, python, build_root, prepared, jobs, env)
        importable, where = check_import(python, package, env)
        if not importable:
            raise BuildError(f'{package} was built and installed but does not import: {where}')
        stamp[package] = digest
        write_stamp(prefix, stamp)
        done[package] = f'built in {time.monotonic() - start:.0f} s'
        echo(f'{package}: {done[package]}')
    return done


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='python -m revealnet_ros.interfaces.build',
        description='Build the interface packages the ROS wheels lack (tf2_msgs, vision_msgs, '
        'object_recognition_msgs, moveit_msgs) into a prefix; skip those that already import.',
    )
    parser.add_argument('--prefix', type=Path, default=Path(sys.prefix), help='install prefix')
    parser.add_argument(
        '--build-dir', type=Path, default=None, help='build folder (default: build/interfaces)'
    )
    parser.add_argument('--force', action='store_true', help='rebuild even what already imports')
    parser.add_argument('--jobs', '-j', type=int, default=None, help='parallel compile jobs')
    parser.add_argument('packages', nargs='*', help=f'only these of {", ".join(PACKAGES)}')
    args = parser.parse_args(argv)
    unknown = sorted(set(args.packages) - set(PACKAGES))
    if unknown:
        parser.error(f'unknown package(s) {", ".join(unknown)}; choose from {", ".join(PACKAGES)}')
    packages = tuple(p for p in PACKAGES if not args.packages or p in args.packages)
    start = time.monotonic()
    try:
        done = build(
            args.prefix, args.build_dir or default_build_dir(), packages, args.force, args.jobs
        )
    except BuildError as error:
        print(f'revealnet interfaces: {error}', file=sys.stderr)
        return 1
    built = [p for p, what in done.items() if what.startswith('built')]
    summary = ', '.join(f'{p}: {what}' for p, what in done.items())
    if built:
        print(f'revealnet interfaces: {summary} ({time.monotonic() - start:.0f} s)')
    else:
        print(f'revealnet interfaces: nothing to build ({summary})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
