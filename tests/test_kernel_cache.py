"""kernel_cache: one numba cache per version of the kernel sources, wherever a copy of them sits
(a colcon install's copy finds what `make setup` compiled), renewed by a change in any layer a
kernel is made of (numba's own per-file stamp would keep a stepper kernel that inlines a changed
force)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import particle_sim.engine.stepper as stepper

PACKAGE = Path(stepper.__file__).resolve().parents[1]
PROBE = ('import json, particle_sim.engine.stepper as s, particle_sim.flows.series as f; '
         'c = s.advance_kernel._cache; print(json.dumps([c.cache_path, '
         'c._impl.locator.get_source_stamp(), f.horner_d2._cache.cache_path]))')


def _cache_of(copy_root: Path) -> list[str]:
    """[stepper kernel's cache dir, its stamp, a flow kernel's cache dir] in a fresh Python that
    imports the package from `copy_root`."""
    done = subprocess.run([sys.executable, '-c', PROBE], cwd=copy_root, capture_output=True,
                          text=True, timeout=300,
                          env=dict(os.environ, PYTHONPATH=str(copy_root)))
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def _copy(tmp_path: Path, name: str) -> Path:
    root = tmp_path / name
    shutil.copytree(PACKAGE, root / 'particle_sim',
                    ignore=shutil.ignore_patterns('__pycache__'))
    return root


def test_a_copy_elsewhere_shares_the_cache(tmp_path):
    here = [stepper.advance_kernel._cache.cache_path,
            stepper.advance_kernel._cache._impl.locator.get_source_stamp()]
    copy = _cache_of(_copy(tmp_path, 'install'))
    assert copy[:2] == here
    assert not Path(copy[0]).is_relative_to(tmp_path)  # not beside the copy's sources


@pytest.mark.parametrize('changed', ['physics/forces.py', 'kernel_cache.py'])
def test_a_change_to_an_inlined_layer_renews_the_kernels_that_use_it(tmp_path, changed):
    # forces are inlined into the stepper; kernel_cache.tracer_jit holds its compile options
    root = _copy(tmp_path, 'changed')
    source = root / 'particle_sim' / changed
    source.write_text(source.read_text() + '\n# a change\n')
    before = [stepper.advance_kernel._cache.cache_path,
              stepper.advance_kernel._cache._impl.locator.get_source_stamp()]
    path, stamp, flow_path = _cache_of(root)
    assert path != before[0] and stamp != before[1]
    assert Path(flow_path).parent == Path(path).parent  # one version for every layer
