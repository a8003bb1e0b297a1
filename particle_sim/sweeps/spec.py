"""A sweep file (SPEC §6), read and validated before anything runs.

```yaml
params: msg_configs/bv_reference.yaml   # the base scenario (relative to the working directory,
                                        # else to the sweep file)
set: {forces.faxen: false}              # fixed overrides, dotted parameter names
grid:                                   # every combination is one grid point, in key order
  bv.kappa: [0.01, 0.05, 0.1]
  request.position.r: [0.1, 0.9]        # request.<field>: a field of the request
request: {count: 1000, position: {r: 0.1, theta: 0.0, z: 0.001}, diameter: 25.0e-6}
until_done: true                        # or duration: S (simulated seconds)
max_duration: 1.0                       # s, with until_done (default 1000 flow times)
seed: 0
batch: 10000                            # particles per task (extension: part of the rows' seed)
threshold: {min: 1.0e-6, max: 100.0e-6, precision: 0.1e-6}   # m, for `threshold`
```

The file is read with the request parser's YAML rules (YAML 1.2 numbers, so 25e-6 is a float;
no aliases, no duplicate keys). Every grid value is checked by the parameter's spec
(`physics.parameters.check_value`) or, for request fields, by `engine.request.parse_request`
on every point's request in that point's chamber; each point's scenario is resolved too. A
failure is a `SweepError` naming the field (`grid.bv.kappa[2]`, `request.position.r`, ...).
`seed` is the sweep's alone: the parameter `seed` may not be set or swept (each task's seed is
derived from it and the task's identity, `tasks.task_seed`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..engine.request import (
    MAX_DIAMETER,
    RequestError,
    load_document,
    parse_request,
    request_to_dict,
)
from ..engine.simulation import request_defaults
from ..physics.parameters import SPECS, ParameterError, flatten, scenario
from ..physics.params_file import check_file_value, read_params_file

KEYS = ('params', 'set', 'grid', 'request', 'until_done', 'duration', 'max_duration', 'seed',
        'batch', 'threshold')
REQUEST_PREFIX = 'request.'
MAX_POINTS = 1000  # grid points a sweep may have without --yes
DEFAULT_BATCH = 10_000  # particles per task
DEFAULT_FLOW_TIMES = 1000.0  # until_done without max_duration: as `particle-sim run`


class SweepError(ValueError):
    """A refused sweep file or option: `field` (e.g. 'grid.bv.kappa[2]'), `reason`."""

    def __init__(self, field: str, reason: str):
        super().__init__(field, reason)
        self.field = field
        self.reason = reason

    def __str__(self) -> str:
        return f'{self.field}: {self.reason}'


@dataclass(frozen=True)
class Point:
    """One grid point: `index` in the grid's order, `values` {grid key: value}, the resolved
    `params` (dotted names), the normalised `request` (engine.request.request_to_dict) and
    `end`, the simulated time (s) it runs to at most."""

    index: int
    values: dict[str, Any]
    params: dict[str, Any]
    request: dict[str, Any]
    end: float

    def describe(self) -> str:
        """'point 3 (bv.kappa=0.05, request.position.r=0.9)', for messages."""
        return f'point {self.index} ({_describe(self.values)})'


def _describe(values: dict[str, Any]) -> str:
    return ', '.join(f'{k}={v!r}' for k, v in values.items())


@dataclass(frozen=True)
class ThresholdSpec:
    """The bisection bracket and its target width, m."""

    min: float
    max: float
    precision: float


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: `grid` {key: values}, `points`, the stop rule, `seed`, `batch`."""

    path: Path
    grid: dict[str, list]
    points: tuple[Point, ...]
    until_done: bool
    seed: int
    batch: int
    threshold: ThresholdSpec | None

    def digest(self) -> str:
        """A hash of everything that decides the sweep's rows (for --resume)."""
        doc = {'points': [(p.values, p.params, p.request, p.end) for p in self.points],
               'until_done': self.until_done, 'seed': self.seed, 'batch': self.batch}
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()

    def require_threshold(self) -> ThresholdSpec:
        if self.threshold is None:
            raise SweepError('threshold', 'missing: give {min: M, max: M, precision: M}')
        return self.threshold


def load_sweep(path: str | Path, yes: bool = False) -> Sweep:
    """Read and validate the sweep file at `path`; with `yes`, any number of grid points."""
    path = Path(path)
    try:
        text = path.read_bytes()
    except OSError as exc:
        raise SweepError(str(path), f'cannot read: {exc.strerror}') from None
    try:
        doc = load_document(text)
    except RequestError as exc:
        raise SweepError(str(path), exc.reason) from None
    if not isinstance(doc, dict):
        raise SweepError(str(path), 'expected a mapping (params, grid, request, ...)')
    unknown = [k for k in doc if k not in KEYS]
    if unknown:
        raise SweepError(str(unknown[0]), f'unknown key; expected one of {", ".join(KEYS)}')
    base = _base_params(doc, path)
    grid = _grid(doc.get('grid'))
    combos = list(itertools.product(*grid.values()))
    if len(combos) > MAX_POINTS and not yes:
        raise SweepError('grid', f'{len(combos)} points, more than {MAX_POINTS}: give --yes '
                         'to run them')
    request = doc.get('request', {})
    if not isinstance(request, dict):
        raise SweepError('request', f'expected a mapping, got {request!r}')
    until_done, duration, max_duration = _stop_rule(doc)
    points = tuple(_point(k, dict(zip(grid, combo, strict=True)), base, request, until_done,
                          duration, max_duration) for k, combo in enumerate(combos))
    return Sweep(path=path, grid=grid, points=points, until_done=until_done,
                 seed=_integer(doc.get('seed', 0), 'seed', 0, 2**32 - 1),
                 batch=_integer(doc.get('batch', DEFAULT_BATCH), 'batch', 1, 10_000_000),
                 threshold=_threshold(doc.get('threshold')))


def _base_params(doc: dict, path: Path) -> dict[str, Any]:
    """The params file's overrides updated by `set`, each value checked."""
    name = doc.get('params')
    if not isinstance(name, str) or not name:
        raise SweepError('params', 'give the base scenario file (e.g. '
                         'msg_configs/bv_reference.yaml)')
    found = next((p for p in (Path(name), path.parent / name) if p.is_file()), None)
    if found is None:
        raise SweepError('params', f'no file {name!r} (looked in . and {path.parent})')
    try:
        base = read_params_file(found)
    except ParameterError as exc:
        raise SweepError('params', str(exc)) from None
    fixed = doc.get('set', {})
    if not isinstance(fixed, dict):
        raise SweepError('set', f'expected a mapping of dotted names, got {fixed!r}')
    for key, value in flatten(fixed).items():
        base[key] = _parameter(key, value, f'set.{key}')
    return base


def _parameter(name: str, value: Any, field: str) -> Any:
    if name == 'seed':
        raise SweepError(field, 'the sweep\'s own `seed` seeds every task; do not set the '
                         'parameter')
    try:
        return check_file_value(name, value)
    except ParameterError as exc:
        raise SweepError(field, exc.reason) from None


def _grid(grid: Any) -> dict[str, list]:
    if not isinstance(grid, dict) or not grid:
        raise SweepError('grid', 'expected a mapping of at least one key to a list of values')
    out = {}
    for key, values in grid.items():
        field = f'grid.{key}'
        if not isinstance(key, str):
            raise SweepError(field, 'a grid key is a dotted parameter name or request.<field>')
        if not isinstance(values, list) or not values:
            raise SweepError(field, f'expected a non-empty list of values, got {values!r}')
        if key.startswith(REQUEST_PREFIX):
            if len(key) == len(REQUEST_PREFIX):
                raise SweepError(field, 'name the request field, e.g. request.position.r')
            out[key] = list(values)
        elif key not in SPECS:
            raise SweepError(field, 'unknown parameter (not in SPEC §4; a request field is '
                             'request.<field>)')
        else:
            out[key] = [_parameter(key, v, f'{field}[{i}]') for i, v in enumerate(values)]
    return out


def _stop_rule(doc: dict) -> tuple[bool, float | None, float | None]:
    if 'duration' in doc and doc.get('until_done'):
        raise SweepError('duration', 'give until_done or duration, not both')
    duration = _positive(doc['duration'], 'duration') if 'duration' in doc else None
    until_done = doc.get('until_done', duration is None)
    if not isinstance(until_done, bool):
        raise SweepError('until_done', f'expected true or false, got {until_done!r}')
    if not until_done and duration is None:
        raise SweepError('duration', 'give duration: S when until_done is false')
    max_duration = None
    if 'max_duration' in doc:
        if not until_done:
            raise SweepError('max_duration', 'only with until_done (use duration)')
        max_duration = _positive(doc['max_duration'], 'max_duration')
    return until_done, duration, max_duration


def _point(index: int, values: dict[str, Any], base: dict[str, Any], request: dict,
           until_done: bool, duration: float | None, max_duration: float | None) -> Point:
    where = _describe(values)
    params = dict(base)
    req = json.loads(json.dumps(request))  # a deep copy of plain data
    for key, value in values.items():
        if key.startswith(REQUEST_PREFIX):
            _set_field(req, key[len(REQUEST_PREFIX):].split('.'), value, key)
        else:
            params[key] = value
    try:
        sc = scenario(params)
    except ParameterError as exc:
        raise SweepError(exc.name, f'{exc.reason} (grid point {index}: {where})') from None
    try:
        parsed = parse_request(json.dumps(req), request_defaults(sc))
    except RequestError as exc:
        raise SweepError(f'request.{exc.field}' if exc.field else 'request',
                         f'{exc.reason} (grid point {index}: {where})') from None
    end = duration if duration is not None else (
        max_duration if max_duration is not None else DEFAULT_FLOW_TIMES * sc.flow_time())
    if not math.isfinite(end):
        raise SweepError('max_duration', f'give it: the gas is still (grid point {index})')
    return Point(index, values, sc.params, request_to_dict(parsed), float(end))


def _set_field(req: dict, path: list[str], value: Any, key: str) -> None:
    node = req
    for name in path[:-1]:
        child = node.setdefault(name, {})
        if not isinstance(child, dict):
            raise SweepError(f'grid.{key}', f'request field {name!r} is not a mapping here')
        node = child
    node[path[-1]] = value


def _positive(value: Any, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value <= 0:
        raise SweepError(field, f'expected a number > 0, got {value!r}')
    return float(value)


def _integer(value: Any, field: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise SweepError(field, f'expected an integer in {low}..{high}, got {value!r}')
    return value


def _threshold(spec: Any) -> ThresholdSpec | None:
    if spec is None:
        return None
    if not isinstance(spec, dict) or set(spec) != {'min', 'max', 'precision'}:
        raise SweepError('threshold', f'expected {{min, max, precision}} (m), got {spec!r}')
    low, high, precision = (_positive(spec[k], f'threshold.{k}')
                            for k in ('min', 'max', 'precision'))
    if high > MAX_DIAMETER:
        raise SweepError('threshold.max', f'{high!r} m is above the largest diameter '
                         f'{MAX_DIAMETER!r} m')
    if not low < high:
        raise SweepError('threshold.min', f'must be below threshold.max ({low!r} >= {high!r})')
    if precision >= high - low:
        raise SweepError('threshold.precision', f'{precision!r} m is not below max - min')
    return ThresholdSpec(low, high, precision)
