"""The `particle_sim_node` executable: Ctrl-C ends it at once at any moment of its start.

The node takes seconds to import (rclpy, numpy, numba: 2 s quiet, over 9 s on a loaded 2-core
machine) and, when numba's cache lacks the tracer, a minute to compile it, all in the main
thread and without a call into rclpy. So this module imports nothing heavy: it installs
`StartUp` as the SIGINT and SIGTERM handler, then imports and runs `node.main`. Until the node
spins, a signal ends the process on the spot (`os._exit`: nothing is recorded yet, and
unwinding a compile and tearing the interpreter down took 2 s on a busy machine); from then on
the handler does nothing and the shutdown goes through rclpy (`node.main`).

It also fixes glibc's mmap threshold (`fix_mmap_threshold`), which keeps the node's resident
memory flat over hours.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

M_MMAP_THRESHOLD = -3  # mallopt parameter (glibc malloc.h)
MMAP_THRESHOLD = 128 * 1024  # bytes: glibc's initial value, kept


class StartUp:
    """SIGINT's and SIGTERM's Python handler: exits while the node starts, idle afterwards."""

    def __init__(self) -> None:
        self.starting = True

    def install(self) -> None:
        signal.signal(signal.SIGINT, self)
        signal.signal(signal.SIGTERM, self)

    def started(self) -> None:
        self.starting = False

    def __call__(self, signum, frame) -> None:
        if self.starting:
            for stream in (sys.stdout, sys.stderr):
                stream.flush()
            os._exit(0)


def fix_mmap_threshold() -> bool:
    """Keep glibc's mmap threshold at MMAP_THRESHOLD; False where there is no glibc.

    glibc serves an allocation above the threshold with its own mmap, given back to the system
    when freed, but raises the threshold (up to 32 MiB) whenever such a block is freed. The
    node's per-tick buffers of 0.1-1 MB (the cloud, the event arrays, CDR and MCAP chunk
    buffers, made in one thread and some freed in another) then come from the heap arenas,
    where they fragment: RSS grew by 55 MB over the hour soak's first 40 minutes while the
    Python heap (tracemalloc) stayed flat. A fixed threshold turns the dynamic raising off
    (BENCHMARKS.md, soak)."""
    try:
        return bool(ctypes.CDLL(None).mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD))
    except (OSError, AttributeError):
        return False


def main(args: list[str] | None = None) -> None:
    """`ros2 run particle_sim particle_sim_node` (and `particle-sim node`)."""
    startup = StartUp()
    startup.install()
    fix_mmap_threshold()
    from .node import main as node_main

    node_main(args, startup)
