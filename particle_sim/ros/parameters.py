"""ROS parameters of the node, declared once from `physics.parameters.PARAMETERS`.

Every leaf of the SPEC §4 tree is a ROS parameter with the same dotted name (`gas.density`),
typed by its default, with a descriptor giving the description, unit and range; those that
cannot change while the node runs (geometry, gas, frames, recording) are `read_only`, so
`ros2 param describe` says so and rclpy refuses a change ("Trying to set a read-only
parameter"). Values are checked by `physics.parameters.check_value` (each parameter's one
check) and, at start, as a whole (`Scenario`); later changes go through `check_changes`, which
also refuses non-runtime parameters should one arrive ("cannot change at run time: restart the
node"). rclpy itself refuses out-of-range numbers and wrong types (an int for a double) before
our callback runs: give doubles as `1.0e-6`, not `1e-6` (YAML 1.1, which the ros2 CLI parses
with, reads `1e-6` as a string).
"""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..physics.parameters import (
    PARAMETERS,
    SPECS,
    ParameterError,
    ParameterSpec,
    Scenario,
    check_value,
)

RESTART_REASON = 'cannot change at run time: restart the node'


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """Description (with unit, choices and whether it may change at run time) and range."""
    text = spec.description
    if spec.unit:
        text += f' [{spec.unit}]'
    if spec.choices:
        text += f' (one of: {", ".join(spec.choices)})'
    text += '; may change at run time' if spec.runtime else '; read only: fixed at start'
    d = ParameterDescriptor(name=spec.name, description=text, read_only=not spec.runtime)
    default = spec.default
    if spec.low is not None and spec.high is not None and not isinstance(default, bool):
        if isinstance(default, int):
            d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high))]
        elif isinstance(default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                         to_value=float(spec.high))]
        else:  # a list of doubles: the range applies to each element (checked by check_value)
            d.additional_constraints = f'each element in [{spec.low}, {spec.high}]'
    return d


def usage() -> str:
    """`particle_sim_node --help`: how to start the node, and every parameter."""
    lines = ['usage: particle_sim_node [-h] [--ros-args [--params-file FILE] [-p NAME:=VALUE]...]',
             '', 'The particle_sim node (SPEC §4): an analytic rocket-chamber flow and a particle',
             'tracer; injection requests on ~/inject, ~/inject_cloud and /clicked_point; the',
             'particles on ~/particles and ~/markers, the outline on ~/chamber, events on',
             '~/events; services ~/reset, ~/clear, ~/pause.', '',
             'example: particle_sim_node --ros-args --params-file msg_configs/bv_reference.yaml'
             ' -p real_time_factor:=0.05', '', 'parameters (default; * = may change at run '
             'time):']
    for spec in PARAMETERS:
        unit = f' [{spec.unit}]' if spec.unit else ''
        lines.append(f'  {spec.name} = {spec.default!r}{" *" if spec.runtime else ""}: '
                     f'{spec.description}{unit}')
    return '\n'.join(lines)


def plain(value: Any) -> Any:
    """A ROS parameter value as a plain Python value (arrays become lists)."""
    if isinstance(value, (str, bool, int, float)):
        return value
    return [float(v) for v in value]


def declare_parameters(node: Node) -> dict[str, Any]:
    """Declare every parameter of the table; return the flat {dotted name: value} dict.

    Raises ParameterError if the values given at start do not make a valid scenario.
    """
    declared = node.declare_parameters('', [(s.name, s.default, descriptor(s))
                                            for s in PARAMETERS])
    params = {p.name: check_value(p.name, plain(p.value)) for p in declared}
    _ = Scenario(params).gas_density  # raises ParameterError when it cannot be derived
    return params


def check_changes(parameters: list[Parameter], current: dict[str, Any]) -> dict[str, Any]:
    """Validated changes {name: value} of the table's parameters (others, e.g. use_sim_time,
    are not ours and are ignored). Raises ParameterError naming the first refused one."""
    changes: dict[str, Any] = {}
    for p in parameters:
        spec = SPECS.get(p.name)
        if spec is None:
            continue
        value = check_value(p.name, plain(p.value))
        if value == current[p.name]:
            continue
        if not spec.runtime:
            raise ParameterError(p.name, RESTART_REASON)
        changes[p.name] = value
    _ = Scenario({**current, **changes}).gas_density
    return changes
