"""Where numba keeps the tracer's compiled kernels: by what the sources are, not where they are.

numba caches a `cache=True` function beside its source file (`__pycache__`), keyed by that
file's content. A colcon install copies the sources to `install/.../site-packages`, so a node
started by `ros2 run` found an empty cache and compiled the tracer again before its first log
line (27.6 s on the quiet 2-core machine, ~75 s loaded). Here every copy of the package run by
the same Python shares one cache per version of the kernel sources:

    <root>/<version>/<subpackage>/<module>.<function>-<line>.pyXY.{nbi,nbc}

- root: `$NUMBA_CACHE_DIR/particle_sim` when that is set, else
  `<sys.prefix>/var/cache/particle_sim/numba` (the venv: `make setup` fills it, and the
  colcon-installed node runs on the venv's Python), else `~/.cache/particle_sim/numba`.
- version: SHA-256 of the `.py` files of the layers the kernels are made of (`KERNEL_LAYERS`:
  the package's root modules, this one's `tracer_jit` among them, and flows, physics, engine;
  plus a kernel's own subpackage): a kernel there can call nothing above them (SPEC §2). A change
  to `physics/forces.py` thus also renews the stepper kernels that inline it, and a change of
  `tracer_jit`'s options every kernel compiled with them, which numba's own per-file stamp
  misses. Identical sources at another path (a colcon install) hit the cache.

Importing this module installs the locator: `flows`, `physics` and `engine` import it first
thing, so it is in place before any of their kernels is decorated (the package's root stays
light, so that `particle_sim_node` can catch Ctrl-C before its heavy imports). numba still checks,
per function, its own version, the bytecode, the signature and the CPU.
`compile_notice` says when a compilation (a cache miss) starts and records how long it took, so
that the next one can be announced with an estimate.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
KERNEL_LAYERS = ('', 'flows', 'physics', 'engine')  # '': the modules at the package's root
# A first compilation's wall time on the 2-core machine, when none was measured here yet:
# 59-77 s into an empty cache (2026-12-18, the machine quiet but for these runs).
DEFAULT_COMPILE_S = 60.0
_TIMING_FILE = 'last_compile.json'


def tracer_jit(*args, **options):
    """numba's `njit`, cached, for the functions the advance kernel calls (stepper, walls,
    profile table, forces), compiled without numba's reference counting (`_nrt=False`, a
    private option of numba's jit; numba is pinned): such a function takes and indexes arrays
    but cannot allocate one (numba refuses to compile one that would). Counted, every array a
    function binds was an atomic increment and decrement of the array's count, ~50 sites each
    for the geometry, profile table, flow parameters and force constants in the advance
    kernel; uncounted, the same steps and states bit for bit, 1.15-1.25x a tick (BENCHMARKS.md,
    Live at the default slow motion)."""
    from numba import njit

    return njit(*args, cache=True, _nrt=False, **options)


def cache_roots() -> list[Path]:
    """The directories tried for the cache, in order (the first writable one is used)."""
    from numba import config

    if config.CACHE_DIR:
        return [Path(config.CACHE_DIR) / 'particle_sim']
    home = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache')
    return [Path(sys.prefix) / 'var' / 'cache' / 'particle_sim' / 'numba',
            home / 'particle_sim' / 'numba']


@functools.cache
def sources_version(subpackages: tuple[str, ...] = KERNEL_LAYERS) -> str:
    """16 hex digits of a SHA-256 over the package's `.py` files in `subpackages`."""
    digest = hashlib.sha256()
    for sub in sorted(set(subpackages)):
        for path in sorted((PACKAGE / sub).rglob('*.py') if sub else PACKAGE.glob('*.py')):
            digest.update(str(path.relative_to(PACKAGE)).encode() + b'\0')
            digest.update(path.read_bytes() + b'\0')
    return digest.hexdigest()[:16]


def _version_of(relative: Path) -> str:
    own = relative.parts[0] if len(relative.parts) > 1 else ''
    return sources_version(tuple(sorted({*KERNEL_LAYERS, own})))


def cache_dir() -> Path | None:
    """The cache directory of the current kernel sources (None: no writable root)."""
    for root in cache_roots():
        path = root / sources_version()
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(path, os.W_OK):
            return path
    return None


def _base_locator():
    from numba.core.caching import _CacheLocator

    return _CacheLocator


class PackageCacheLocator(_base_locator()):
    """numba cache locator for functions defined in this copy of the package (see module)."""

    def __init__(self, py_func, cache_path: Path, version: str) -> None:
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = str(cache_path)
        self._version = version

    def get_cache_path(self) -> str:
        return self._cache_path

    def get_source_stamp(self) -> str:
        return self._version

    def get_disambiguator(self) -> str:
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func, py_file):
        try:
            relative = Path(py_file).resolve().relative_to(PACKAGE)
        except (OSError, ValueError):
            return None  # not ours: numba's own locators decide
        version = _version_of(relative)
        for root in cache_roots():
            locator = cls(py_func, root / version / relative.parent, version)
            try:
                locator.ensure_cache_path()
            except OSError:
                continue
            return locator
        return None


def install() -> None:
    """Put `PackageCacheLocator` first among numba's locators (idempotent; done on import). A
    locator list given in NUMBA_CACHE_LOCATOR_CLASSES still overrides it."""
    from numba.core.caching import CacheImpl

    if PackageCacheLocator not in CacheImpl._locator_classes:
        CacheImpl._locator_classes.insert(0, PackageCacheLocator)


def compile_estimate() -> float:
    """Seconds the last full compilation here took, else DEFAULT_COMPILE_S."""
    for root in cache_roots():
        try:
            return float(json.loads((root / _TIMING_FILE).read_text())['seconds'])
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return DEFAULT_COMPILE_S


def _save_compile_time(seconds: float) -> None:
    for root in cache_roots():
        try:
            (root / _TIMING_FILE).write_text(json.dumps({'seconds': round(seconds, 1)}))
            return
        except OSError:
            continue


@contextmanager
def compile_notice(notify: Callable[[float], None]) -> Iterator[dict[str, float]]:
    """Within the block, call `notify(estimate_s)` once, just before the first numba compilation
    (a cache miss) starts, and record how long the compiling took (from then to the end of the
    block, if it ends normally). Yields a dict that holds `seconds` once something compiled."""
    from numba.core import event

    result: dict[str, float] = {}

    class _FirstCompile(event.Listener):
        def on_start(self, ev) -> None:
            if 'start' not in result:
                result['start'] = time.monotonic()
                notify(compile_estimate())

        def on_end(self, ev) -> None:
            pass

    with event.install_listener('numba:compile', _FirstCompile()):
        yield result
    if 'start' in result:
        result['seconds'] = time.monotonic() - result['start']
        _save_compile_time(result['seconds'])


install()
