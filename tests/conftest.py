"""Shared fixtures: the tracer compiled first, the ROS environment of graph tests, and a colcon
build of the package.

Every process joining a ROS graph runs with localhost-only discovery and a domain id chosen per
test module from the pid, so parallel runs and other machines stay apart: in 1..100, or in the
range a module names in `DOMAIN_RANGE` (low, high), or in the range the environment variable
`PARTICLE_SIM_TEST_DOMAINS` (`low-high`) gives for every module.
"""

from __future__ import annotations

import os
import subprocess
import sys
import zlib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent


@pytest.fixture(scope='session', autouse=True)
def compiled_tracer() -> None:
    """The tracer's kernels in numba's cache before any test runs (`make test` has done it in
    `make setup`; a bare `pytest` does it here, ~30-75 s once): a node a test starts, from the
    tree or a colcon install, then loads them in a second instead of compiling for a minute
    inside a test's wait."""
    from particle_sim.engine.warm_up import warm_up

    warm_up()


def _domain_range() -> tuple[int, int]:
    text = os.environ.get('PARTICLE_SIM_TEST_DOMAINS', '1-100')
    low, high = (int(v) for v in text.split('-'))
    return low, high


def domain_id_for(name: str, offset: int = 0, domains: tuple[int, int] | None = None) -> int:
    """A ROS_DOMAIN_ID in `domains` (low, high; default 1..100 or PARTICLE_SIM_TEST_DOMAINS)
    from the pid and a name (a test module)."""
    if os.environ.get('PARTICLE_SIM_TEST_DOMAINS'):
        domains = _domain_range()
    low, high = domains or _domain_range()
    return low + (os.getpid() + zlib.crc32(name.encode()) + offset) % (high - low + 1)


@pytest.fixture(scope='module')
def ros_env(request) -> dict[str, str]:
    """Sets ROS_DOMAIN_ID (per module) and localhost discovery in os.environ for this module's
    rclpy, and returns the environment for the processes it starts."""
    saved = {k: os.environ.get(k) for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')}
    os.environ['ROS_DOMAIN_ID'] = str(domain_id_for(
        request.module.__name__, domains=getattr(request.module, 'DOMAIN_RANGE', None)))
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('AMENT_PREFIX_PATH', str(VENV_BIN.parent))
    yield dict(os.environ)
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


@pytest.fixture(scope='session')
def colcon_install(tmp_path_factory) -> Path:
    """`colcon build` of the repository into a temporary directory; returns the install base.

    colcon is the venv's (so installed scripts get the venv's Python in their shebang).
    """
    base = tmp_path_factory.mktemp('colcon')
    cmd = [str(VENV_BIN / 'colcon'), '--log-base', str(base / 'log'), 'build',
           '--base-paths', str(REPO), '--build-base', str(base / 'build'),
           '--install-base', str(base / 'install')]
    env = dict(os.environ, AMENT_PREFIX_PATH=str(VENV_BIN.parent),
               PATH=f'{VENV_BIN}{os.pathsep}{os.environ.get("PATH", "")}')
    done = subprocess.run(cmd, cwd=base, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f'colcon build failed:\n{done.stdout}\n{done.stderr}'
    return base / 'install'


def install_env(install: Path, env: dict[str, str]) -> dict[str, str]:
    """The environment `source install/setup.sh` gives: the install's package first on
    AMENT_PREFIX_PATH and PYTHONPATH."""
    prefix = install / 'particle_sim'
    site = prefix / 'lib' / f'python{sys.version_info[0]}.{sys.version_info[1]}' / 'site-packages'
    return dict(env,
                AMENT_PREFIX_PATH=os.pathsep.join([str(prefix), env['AMENT_PREFIX_PATH']]),
                PYTHONPATH=os.pathsep.join([str(site)] + ([env['PYTHONPATH']]
                                                          if env.get('PYTHONPATH') else [])),
                PYTHONUNBUFFERED='1')
