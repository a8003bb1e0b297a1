"""ROS 2 parameter files (`particle_sim: ros__parameters: ...`) and `--set NAME=VALUE` overrides.

The same files serve `ros2 run ... --ros-args --params-file FILE` and `particle-sim run --params
FILE`, so a scenario is defined once, in `msg_configs/`.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import yaml

from .parameters import SPECS, ParameterError, check_value, flatten

NODE_NAME = 'particle_sim'


def scenario_file(name: str) -> Path:
    """A file of the package's `msg_configs/` (e.g. 'bv_reference.yaml'): from the source tree,
    else from the installed package share (pip prefix, or the ament index of a colcon install)."""
    candidates = [Path(__file__).resolve().parents[2] / 'msg_configs' / name,
                  Path(sys.prefix) / 'share' / NODE_NAME / 'msg_configs' / name]
    found = next((path for path in candidates if path.is_file()), None)
    if found is None:
        try:
            from ament_index_python.packages import get_package_share_directory

            found = Path(get_package_share_directory(NODE_NAME)) / 'msg_configs' / name
        except (ImportError, LookupError, OSError, ValueError):
            pass
    if found is None or not found.is_file():
        raise ParameterError('--params', f'no scenario file {name!r} in {candidates[0].parent}')
    return found


def read_params_file(path: str | Path) -> dict[str, Any]:
    """The flat {dotted name: value} overrides a params file gives the `particle_sim` node.

    Accepts the node's own section (`particle_sim:` or `/particle_sim:`) and the wildcard `/**:`;
    the node's section wins. Every value is validated (ParameterError names the parameter).
    """
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ParameterError('--params', f'cannot read {path}: {exc.strerror}') from exc
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterError('--params', f'{path} is not valid YAML: {exc}') from exc
    if not isinstance(doc, dict):
        raise ParameterError('--params', f'{path}: expected a mapping of node names')
    flat: dict[str, Any] = {}
    found = False
    for section in ('/**', NODE_NAME, f'/{NODE_NAME}'):
        body = doc.get(section)
        if body is None:
            continue
        if not isinstance(body, dict) or not isinstance(body.get('ros__parameters'), dict):
            raise ParameterError('--params', f'{path}: section {section!r} has no ros__parameters')
        found = True
        flat.update(flatten(body['ros__parameters']))
    if not found:
        raise ParameterError('--params', f'{path}: no "{NODE_NAME}:" section')
    return {name: check_file_value(name, value) for name, value in flat.items()}


def parse_set(assignment: str) -> tuple[str, Any]:
    """`NAME=VALUE` (VALUE in YAML syntax: 0.3, true, [0, 0, -9.81], srm) -> validated pair."""
    name, sep, raw = assignment.partition('=')
    name = name.strip()
    if not sep or not name:
        raise ParameterError('--set', f'expected NAME=VALUE, got {assignment!r}')
    try:
        value = yaml.safe_load(raw) if raw.strip() else ''
    except yaml.YAMLError as exc:
        raise ParameterError(name, f'cannot parse value {raw!r}: {exc}') from exc
    return name, check_file_value(name, value)


def check_file_value(name: str, value: Any) -> Any:
    """check_value for a value read from YAML, reading a float literal that PyYAML left a
    string (it reads 1e-6, with no dot, as a string) as the number it is for a floating-point
    parameter."""
    spec = SPECS.get(name)
    if isinstance(value, str) and spec is not None and isinstance(spec.default, float):
        try:
            value = float(value)
        except ValueError:
            pass
    return check_value(name, value)
