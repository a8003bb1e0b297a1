"""The first start of a freshly colcon-installed node (issue 17): its copy of the sources finds
the tracer compiled (kernel_cache: one numba cache per version of the sources, wherever they
sit), a node that must compile says so before it does, and SIGINT 5 s after the start ends the
process within 2 s, whatever it is doing (importing, compiling, spinning)."""

from __future__ import annotations

import signal
import time

import pytest
from ros_client import start_node

pytestmark = pytest.mark.ros

SIGINT_AFTER_S = 5.0
GONE_WITHIN_S = 2.0
COMPILING = 'compiling the tracer, first start only'


def _interrupt(proc, started: float) -> float:
    """SIGINT SIGINT_AFTER_S after `started`; returns the seconds until the process ended."""
    time.sleep(max(0.0, started + SIGINT_AFTER_S - time.monotonic()))
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    return time.monotonic() - sent


def test_a_fresh_install_starts_without_compiling_and_stops_on_sigint(colcon_install, ros_env):
    started = time.monotonic()
    proc = start_node(colcon_install, ros_env)
    gone = _interrupt(proc, started)
    out, _ = proc.communicate(timeout=10)
    assert gone < GONE_WITHIN_S, (gone, out)
    assert proc.returncode == 0, out
    assert COMPILING not in out and 'Traceback' not in out, out


def test_sigint_during_the_compile_stops_the_node(colcon_install, ros_env, tmp_path):
    """With an empty cache (NUMBA_CACHE_DIR) the node compiles for half a minute or more (27 s
    on the quiet machine): the notice comes first, and SIGINT 5 s into the compile ends it
    within 2 s."""
    proc = start_node(colcon_install, dict(ros_env, NUMBA_CACHE_DIR=str(tmp_path / 'cache')))
    deadline = time.monotonic() + 120.0
    while COMPILING not in proc.output() and time.monotonic() < deadline:
        assert proc.poll() is None, proc.output()
        time.sleep(0.05)
    assert COMPILING in proc.output()
    gone = _interrupt(proc, time.monotonic())
    out, _ = proc.communicate(timeout=10)
    assert gone < GONE_WITHIN_S, (gone, out)
    assert proc.returncode == 0, out
    assert 'Traceback' not in out and 'chamber a =' not in out, out
