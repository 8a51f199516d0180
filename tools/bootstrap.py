#!/usr/bin/env python3
"""Workspace bootstrap behind ``./maglev`` (standard library only: it runs
before ``.venv`` exists).

    ./maglev setup | build   create .venv, install the pinned wheels, apply the
                             wheel fix, colcon build the packages that changed
    ./maglev test [ARGS]     setup, then pytest ARGS (testpaths = test)
    ./maglev env             setup, then print `export` lines for a shell
    ./maglev lock            re-resolve tools/requirements.in into the lock
                             tools/requirements.txt
    ./maglev CMD [ARGS]      setup, then python -m maglev_bringup.cli CMD ARGS

Setup is incremental and cheap when nothing changed: the venv is reinstalled
only when the lock's hash changes, and a package is rebuilt only when the hash
of its source tree (or of the lock) differs from the one recorded after its
last successful build. A file lock serialises concurrent invocations.
"""

import contextlib
import fcntl
import hashlib
import json
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SRC = ROOT / 'src'
INSTALL = ROOT / 'install'
LOG = ROOT / 'log'
VENV = ROOT / '.venv'
VENV_BIN = VENV / 'bin'
VENV_PYTHON = VENV_BIN / 'python'
PYTHON_VERSION = (3, 11)
SITE_PACKAGES = Path('lib', 'python%d.%d' % PYTHON_VERSION, 'site-packages')

REQUIREMENTS_IN = ROOT / 'tools' / 'requirements.in'
REQUIREMENTS_LOCK = ROOT / 'tools' / 'requirements.txt'
REQUIREMENTS_STAMP = VENV / 'maglev-requirements.sha256'
BUILD_STAMPS = INSTALL / 'maglev-build-stamps.json'
WORKSPACE_LOCK = ROOT / '.maglev.lock'

# Prefix of the Python that the ROS wheels were built with; their exported
# CMake files point into it (see fix_wheel_cmake_exports).
WHEEL_BUILD_PREFIX = '/opt/python/cp311-cp311'

# Tools the build needs, with the Debian/Ubuntu package that provides each.
BUILD_TOOLS = {'cmake': 'cmake', 'gcc': 'gcc', 'g++': 'g++'}

# Not part of a package's build inputs.
IGNORED_DIRS = {'__pycache__', '.pytest_cache'}
IGNORED_SUFFIXES = ('.pyc', '.egg-info')

# Build inputs of a package outside src/<pkg>: maglev_model's setup.py installs
# the workspace's config/*.yaml.
EXTRA_INPUTS = {'maglev_model': [ROOT / 'config']}


class SetupError(Exception):
    """A set-up step failed; the message tells the user what to do."""


def log(message: str) -> None:
    """Progress goes to stderr so that stdout stays clean for `./maglev env`."""
    print(f'maglev: {message}', file=sys.stderr, flush=True)


def tail(path: Path, lines: int = 60) -> str:
    """The last `lines` lines of a text file ('' when it does not exist)."""
    if not path.is_file():
        return ''
    return '\n'.join(path.read_text(errors='replace').splitlines()[-lines:])


def run_logged(command: list, log_file: Path, what: str) -> None:
    """Run `command` with its output in `log_file`; on failure raise with the log's tail."""
    log_file.parent.mkdir(parents=True, exist_ok=True)
    with open(log_file, 'w') as out:
        result = subprocess.run([str(c) for c in command], stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, cwd=ROOT)
    if result.returncode != 0:
        raise SetupError(f'{what} failed (exit {result.returncode}); end of {log_file}:\n'
                         f'{tail(log_file)}')


def check_host() -> None:
    """Fail early, naming what to install, when the interpreter or a build tool is missing."""
    if sys.version_info[:2] != PYTHON_VERSION:
        raise SetupError('Python %d.%d is required (the ROS 2 Jazzy wheels are cp311); '
                         'run ./maglev, which finds python3.11' % PYTHON_VERSION)
    missing = [tool for tool in BUILD_TOOLS if shutil.which(tool) is None]
    if missing:
        packages = ' '.join(sorted({BUILD_TOOLS[tool] for tool in missing}))
        raise SetupError(f'missing build tools: {", ".join(missing)}; '
                         f'install them, e.g. `apt-get install {packages}`')


@contextlib.contextmanager
def workspace_lock():
    """Exclusive lock over set-up and build, so concurrent ./maglev runs do not build at once."""
    with open(WORKSPACE_LOCK, 'a') as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            log('waiting for another ./maglev to finish its set-up ...')
            fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def file_hash(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def tree_hash(roots: list, salt: str) -> str:
    """Hash of every file's path (relative to the repo) and content under `roots`
    (symlinks followed)."""
    digest = hashlib.sha256(salt.encode())
    for root in roots:
        for directory, dirnames, filenames in os.walk(root, followlinks=True):
            dirnames[:] = sorted(d for d in dirnames
                                 if d not in IGNORED_DIRS and not d.endswith(IGNORED_SUFFIXES))
            for name in sorted(filenames):
                if name.endswith(IGNORED_SUFFIXES):
                    continue
                file = Path(directory, name)
                digest.update(str(file.relative_to(ROOT)).encode() + b'\0')
                digest.update(hashlib.sha256(file.read_bytes()).digest())
    return digest.hexdigest()


def source_packages() -> list:
    """Names of the packages under src/ (directories holding a package.xml)."""
    return sorted(p.parent.name for p in SRC.glob('*/package.xml'))


def ensure_venv() -> bool:
    """Create .venv and install the lock when its hash changed; True when work was done."""
    if not VENV_PYTHON.exists():
        log('creating .venv')
        run_logged([sys.executable, '-m', 'venv', VENV], LOG / 'maglev-venv.log',
                   'creating the venv (on Debian/Ubuntu it needs `apt-get install python3.11-venv`)')
    digest = file_hash(REQUIREMENTS_LOCK)
    if REQUIREMENTS_STAMP.is_file() and REQUIREMENTS_STAMP.read_text().strip() == digest:
        return False
    log('installing tools/requirements.txt into .venv (about a minute the first time)')
    run_logged([VENV_PYTHON, '-m', 'pip', 'install', '--quiet', '--disable-pip-version-check',
                '-r', REQUIREMENTS_LOCK], LOG / 'maglev-pip.log', 'pip install')
    fixed = fix_wheel_cmake_exports()
    log(f'wheel fix: rewrote {fixed} CMake export file(s)')
    REQUIREMENTS_STAMP.write_text(digest + '\n')
    return True


def fix_wheel_cmake_exports() -> int:
    """The wheel fix: point the ROS wheels' CMake exports at this venv's Python.

    The ROS 2 wheels are built in a manylinux image whose Python lives in
    /opt/python/cp311-cp311, and the CMake files they export
    (.venv/share/**/*.cmake, e.g. export_std_msgs__rosidl_generator_pyExport.cmake)
    hard-code that interpreter's include directory and numpy's include
    directory. Building any rosidl package against them (maglev_msgs) then
    fails on paths that do not exist. This rewrites both to the venv's
    `sysconfig.get_paths()['include']` and `numpy.get_include()`. Idempotent:
    once rewritten, the old paths no longer occur. Returns the number of files
    changed.
    """
    query = ('import sysconfig, numpy; '
             'print(sysconfig.get_paths()["include"]); print(numpy.get_include())')
    output = subprocess.run([str(VENV_PYTHON), '-c', query], check=True,
                            capture_output=True, text=True).stdout
    python_include, numpy_include = output.split()
    if not Path(python_include, 'Python.h').is_file():
        raise SetupError(f'{python_include}/Python.h not found: install the Python 3.11 headers '
                         '(e.g. `apt-get install python3.11-dev`)')
    replacements = {
        f'{WHEEL_BUILD_PREFIX}/lib/python3.11/site-packages/numpy/_core/include': numpy_include,
        f'{WHEEL_BUILD_PREFIX}/include/python3.11': python_include,
    }
    changed = 0
    for path in sorted((VENV / 'share').rglob('*.cmake')):
        text = path.read_text()
        fixed = text
        for old, new in replacements.items():
            fixed = fixed.replace(old, new)
        if fixed != text:
            path.write_text(fixed)
            changed += 1
    return changed


def build_environment() -> dict:
    """Environment for colcon: the venv is the only ROS prefix."""
    env = dict(os.environ)
    env['PATH'] = os.pathsep.join([str(VENV_BIN), env.get('PATH', '')])
    env['AMENT_PREFIX_PATH'] = str(VENV)
    env['CMAKE_PREFIX_PATH'] = str(VENV)
    return env


def build_changed_packages() -> list:
    """colcon build the packages whose source hash changed; returns their names."""
    stamps = json.loads(BUILD_STAMPS.read_text()) if BUILD_STAMPS.is_file() else {}
    salt = file_hash(REQUIREMENTS_LOCK)
    hashes = {name: tree_hash([SRC / name, *EXTRA_INPUTS.get(name, [])], salt)
              for name in source_packages()}
    changed = [name for name, digest in hashes.items()
               if stamps.get(name) != digest or not (INSTALL / name).is_dir()]
    if not changed:
        return []
    log(f'building {", ".join(changed)}')
    # --log-level error: colcon would warn that the venv prefix has no local_setup.* files.
    command = [VENV_BIN / 'colcon', '--log-level', 'error', 'build', '--base-paths', 'src',
               '--packages-select', *changed,
               '--event-handlers', 'console_start_end+', 'console_stderr-', 'status-', 'summary-',
               '--cmake-args', f'-DPython3_EXECUTABLE={VENV_PYTHON}', '-DBUILD_TESTING=OFF']
    result = subprocess.run([str(c) for c in command], cwd=ROOT, env=build_environment(),
                            stdout=sys.stderr, stdin=subprocess.DEVNULL)
    if result.returncode != 0:
        # A failed build may have left a package half installed: rebuild it next time.
        write_build_stamps({name: digest for name, digest in stamps.items() if name not in changed})
        logs = '\n'.join(f'--- end of log/latest_build/{name}/stdout_stderr.log\n{text}'
                         for name in changed
                         if (text := tail(LOG / 'latest_build' / name / 'stdout_stderr.log')))
        raise SetupError(f'colcon build failed (exit {result.returncode})\n{logs}')
    write_build_stamps({**stamps, **{name: hashes[name] for name in changed}})
    return changed


def write_build_stamps(stamps: dict) -> None:
    """Record the source hash of each successfully built package (atomically)."""
    BUILD_STAMPS.parent.mkdir(exist_ok=True)
    temporary = BUILD_STAMPS.with_suffix('.tmp')
    temporary.write_text(json.dumps(stamps, indent=1, sort_keys=True) + '\n')
    temporary.replace(BUILD_STAMPS)


def setup() -> bool:
    """Bring .venv and install/ up to date; True when anything was done."""
    check_host()
    with workspace_lock():
        installed = ensure_venv()
        built = build_changed_packages()
    return installed or bool(built)


def run_environment() -> dict:
    """Environment to run nodes, tools and tests against the built workspace.

    The venv and install/<pkg> of each package in src/ are the only ROS
    prefixes. DDS discovery is confined to this host: this is a hard rule for
    this machine, so ROS_AUTOMATIC_DISCOVERY_RANGE is forced to LOCALHOST and
    ROS_STATIC_PEERS removed. ROS_DOMAIN_ID defaults to 1..100 from the pid,
    so concurrent runs by several engineers do not talk to each other.
    """
    env = dict(os.environ)
    prefixes = [INSTALL / name for name in source_packages() if (INSTALL / name).is_dir()]

    def path_list(paths, existing=''):
        return os.pathsep.join([str(p) for p in paths] + ([existing] if existing else []))

    env['PATH'] = path_list([VENV_BIN], env.get('PATH', ''))
    env['VIRTUAL_ENV'] = str(VENV)
    env['AMENT_PREFIX_PATH'] = path_list(prefixes + [VENV])
    env['PYTHONPATH'] = path_list([p / SITE_PACKAGES for p in prefixes
                                   if (p / SITE_PACKAGES).is_dir()], env.get('PYTHONPATH', ''))
    env['LD_LIBRARY_PATH'] = path_list([p / 'lib' for p in prefixes if any(p.glob('lib/*.so'))],
                                       env.get('LD_LIBRARY_PATH', ''))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_STATIC_PEERS', None)
    env.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    return env


def print_exports(env: dict) -> None:
    """Print the difference between the current and `env` as shell commands."""
    for name in sorted(set(os.environ) - set(env)):
        print(f'unset {name}')
    for name, value in sorted(env.items()):
        if os.environ.get(name) != value:
            print(f'export {name}={shlex.quote(value)}')


def lock_requirements() -> None:
    """Resolve tools/requirements.in in a clean resolution and write every
    resolved distribution, pinned, to tools/requirements.txt."""
    if not VENV_PYTHON.exists():
        run_logged([sys.executable, '-m', 'venv', VENV], LOG / 'maglev-venv.log', 'creating the venv')
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp, 'report.json')
        run_logged([VENV_PYTHON, '-m', 'pip', 'install', '--dry-run', '--ignore-installed',
                    '--quiet', '--disable-pip-version-check', '--report', report,
                    '-r', REQUIREMENTS_IN], LOG / 'maglev-lock.log', 'pip resolution')
        resolved = json.loads(report.read_text())['install']
    pins = sorted((item['metadata']['name'], item['metadata']['version']) for item in resolved)
    header = ('# Lock of tools/requirements.in: every distribution of the venv, pinned.\n'
              '# Generated by `./maglev lock`; do not edit by hand.\n')
    REQUIREMENTS_LOCK.write_text(header + ''.join(f'{n}=={v}\n'
                                                  for n, v in sorted(pins, key=lambda p: p[0].lower())))
    log(f'wrote {len(pins)} pins to {REQUIREMENTS_LOCK.relative_to(ROOT)}')


def main(argv: list) -> int:
    command = argv[0] if argv else ''
    start = time.monotonic()
    try:
        if command == 'lock':
            check_host()
            with workspace_lock():
                lock_requirements()
            return 0
        did_work = setup()
    except SetupError as error:
        log(f'error: {error}')
        return 1
    if command in ('setup', 'build') or did_work:
        log(f'workspace ready ({time.monotonic() - start:.1f} s)')
    if command in ('setup', 'build'):
        return 0
    env = run_environment()
    if command == 'env':
        print_exports(env)
        return 0
    python = str(VENV_PYTHON)
    if command == 'test':
        os.chdir(ROOT)
        os.execve(python, [python, '-m', 'pytest', *argv[1:]], env)
    os.execve(python, [python, '-m', 'maglev_bringup.cli', *argv], env)


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
