"""Injection requests (SPEC §4): schema, parser and validator.

`parse_request(text, defaults)` turns YAML or JSON text into a frozen `InjectionRequest`, or raises
`RequestError` naming the refused field; `request_to_dict` gives the normalised JSON-serialisable
form back (recordings, re-simulation), and parsing that form again gives an equal request.
No ROS, no I/O.

Decisions where SPEC §4 is silent:

- Hostile input. Text over 64 KiB (UTF-8) is refused before parsing; bytes must be UTF-8 (a
  leading BOM is dropped). YAML is read by PyYAML's safe loader (plain data only; libyaml's when
  available); a scan of its event stream first refuses anchors and aliases (alias-expansion bombs)
  and nesting deeper than `MAX_DEPTH`, and duplicate keys are refused. Text starting with '{' is
  read as JSON with the same checks; text that is not valid JSON is then read as YAML, so the flow
  mapping `{count: 5}` of `ros2 topic pub` works.
  Every parser failure is a RequestError with field '' and, where known, the line and column; no
  other exception leaves `parse_request`.
- Empty text (or only comments) is an error; an empty mapping `{}` means all defaults. The top
  level must be a mapping. Unknown keys and null values are errors (omit a key for its default).
- Numbers. NaN and infinities are refused everywhere (YAML `.nan`/`.inf`; JSON `NaN`, `Infinity`,
  `1e400`). Booleans are not numbers. PyYAML reads YAML 1.1, where `25e-6` and `1.0e5` are strings
  and `010` is octal 8; here plain numbers follow YAML 1.2's core schema instead (decimal ints;
  decimal floats with an optional exponent, so 25e-6 works unquoted; `010` is 10.0; 1.1's `1:30`,
  `0x1F`, `1_000` are strings, refused). A quoted number ('25e-6') is a string, refused with a
  reason saying so.
- count: an int in 1..max_count. With a diameter list and no count, count = len(list); with both,
  the particles cycle through the list.
- position: `{r, theta, z}` (r/a, rad, z/a; missing keys from the defaults) or `{x, y, z}` (m, all
  three required, chamber frame). A mapping with only z is cylindrical.
- spread: full widths of uniform intervals centred on position (so the extremes are position +-
  spread/2), in the position's frame and units; missing keys are 0; spread.theta above 2 pi is
  clipped to 2 pi (the whole circle). Every particle centre must start strictly inside the chamber
  at the extremes of the spread: 0 <= r - spread.r/2 and r + spread.r/2 < 1, and
  0 < z - spread.z/2, z + spread.z/2 < L/a (z = 0 is on the headwall, z = L/a on the exit plane);
  for a cartesian position the farthest corner of the spread box, hypot(|x| + sx/2, |y| + sy/2),
  must be < a.
- diameter (m): 0 < D <= `MAX_DIAMETER`; a range needs min < max, distribution `uniform` (the
  default) or `log-uniform`; a list holds 1..max_count diameters.
- density_ratio (rho_p / rho_f) or density (kg/m^3): > 0, finite, not both; neither given:
  `defaults.density_ratio`. Exactly one of the two is not None in a request.
- velocity: `fluid` (the local gas velocity), `[vx, vy, vz]` (m/s, chamber frame) or
  `{axial: w}`: v = (0, 0, w) m/s, the thesis's axial injection (ch. 5.5: 1, 10 and 100 m/s), not
  added to the gas velocity.
- label: a string of at most `MAX_LABEL` printable characters; default ''.
"""

import json
import math
import re
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any

import yaml

MAX_BYTES = 64 * 1024
MAX_DEPTH = 8
MAX_DIAMETER = 1e-2  # m
MAX_LABEL = 128
DISTRIBUTIONS = ('uniform', 'log-uniform')

_KEYS = (
    'count', 'position', 'spread', 'diameter', 'density_ratio', 'density', 'velocity', 'label'
)
_COORDINATE_KEYS = ('r', 'theta', 'z', 'x', 'y')
# A decimal float literal (YAML 1.2 core schema, without .inf/.nan).
_FLOAT = re.compile(r'\A[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?\Z')


class RequestError(ValueError):
    """A refused injection request: `field` (dotted name, '' for the text as a whole), `reason`."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(field, reason)
        self.field = field
        self.reason = reason

    def __str__(self) -> str:
        return f'{self.field}: {self.reason}'


@dataclass(frozen=True)
class _Coordinates:
    frame: str  # 'cylindrical' | 'cartesian'
    r_over_a: float | None = None
    theta: float | None = None
    z_over_a: float | None = None
    x: float | None = None
    y: float | None = None
    z: float | None = None


class Position(_Coordinates):
    """Injection point: 'cylindrical' (r_over_a, theta rad, z_over_a) or 'cartesian' (x, y, z m).

    The other frame's fields are None.
    """


class Spread(_Coordinates):
    """Full widths of the uniform jitter centred on the position, in the position's frame.

    'cylindrical': r_over_a, theta (rad, <= 2 pi), z_over_a; 'cartesian': x, y, z (m).
    """


@dataclass(frozen=True)
class DiameterSpec:
    """Particle diameters (m): 'fixed' (value), 'range' (min, max, distribution) or 'list' (values,
    cycled through by the request's particles)."""

    kind: str
    value: float | None = None
    min: float | None = None
    max: float | None = None
    distribution: str | None = None  # 'uniform' | 'log-uniform'
    values: tuple[float, ...] | None = None


@dataclass(frozen=True)
class VelocitySpec:
    """Initial particle velocity: 'fluid' (the local gas velocity, vector None), 'vector' or
    'axial' (vector = (0, 0, w)); vector in m/s in the chamber frame."""

    kind: str
    vector: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class InjectionRequest:
    """A validated injection request (SPEC §4); see the module docstring for the rules."""

    count: int
    position: Position
    spread: Spread
    diameter: DiameterSpec
    density_ratio: float | None  # rho_p / rho_f
    density: float | None  # kg/m^3
    velocity: VelocitySpec
    label: str


@dataclass(frozen=True, kw_only=True)
class RequestDefaults:
    """Values for absent fields and the limits requests are checked against.

    diameter m; density_ratio rho_p / rho_f; position (r/a, theta rad, z/a); chamber_radius a (m);
    chamber_length_ratio L/a; max_count the most particles one request may ask for.
    """

    diameter: float
    density_ratio: float
    chamber_radius: float
    chamber_length_ratio: float
    count: int = 1
    position: tuple[float, float, float] = (0.1, 0.0, 0.001)
    max_count: int = 200_000

    def __post_init__(self) -> None:
        if not (self.chamber_radius > 0 and self.chamber_length_ratio > 0):
            raise ValueError('chamber_radius and chamber_length_ratio must be > 0')
        if not 1 <= self.count <= self.max_count:
            raise ValueError(f'count must be in 1..max_count ({self.max_count}), got {self.count}')


def parse_request(text: str | bytes, defaults: RequestDefaults) -> InjectionRequest:
    """Parse and validate an injection request (YAML or JSON); raise RequestError if refused."""
    data = _load(text)
    if data is None:
        raise RequestError('', 'empty request')
    fields = _mapping(data, '', _KEYS)
    diameter = (
        _diameter(fields['diameter'], defaults.max_count)
        if 'diameter' in fields
        else DiameterSpec('fixed', value=_size(defaults.diameter, 'diameter'))
    )
    if 'count' in fields:
        count = _count(fields['count'], defaults.max_count)
    elif diameter.kind == 'list':
        count = len(diameter.values)
    else:
        count = defaults.count
    if 'density_ratio' in fields and 'density' in fields:
        raise RequestError('density', 'density and density_ratio are mutually exclusive')
    density = _positive(fields['density'], 'density') if 'density' in fields else None
    density_ratio = (
        None
        if density is not None
        else _positive(fields.get('density_ratio', defaults.density_ratio), 'density_ratio')
    )
    position = _position(fields.get('position', {}), defaults.position)
    spread = _spread(fields.get('spread', {}), position.frame)
    _check_inside(position, spread, defaults)
    return InjectionRequest(
        count=count,
        position=position,
        spread=spread,
        diameter=diameter,
        density_ratio=density_ratio,
        density=density,
        velocity=_velocity(fields.get('velocity', 'fluid')),
        label=_label(fields.get('label', '')),
    )


def load_document(text: str | bytes) -> Any:
    """Plain data from YAML or JSON text under the request rules (YAML 1.2 numbers, no aliases
    or duplicate keys, the size and depth limits), for files that embed a request; raises
    RequestError('', reason) if refused."""
    return _load(text)


def request_to_dict(req: InjectionRequest) -> dict[str, Any]:
    """The normalised, JSON-serialisable form of a request; `parse_request` reads it back equal."""
    out: dict[str, Any] = {
        'count': req.count,
        'position': _coordinates_dict(req.position),
        'spread': _coordinates_dict(req.spread),
    }
    d = req.diameter
    if d.kind == 'fixed':
        out['diameter'] = d.value
    elif d.kind == 'range':
        out['diameter'] = {'min': d.min, 'max': d.max, 'distribution': d.distribution}
    else:
        out['diameter'] = list(d.values)
    if req.density is None:
        out['density_ratio'] = req.density_ratio
    else:
        out['density'] = req.density
    v = req.velocity
    if v.kind == 'fluid':
        out['velocity'] = 'fluid'
    elif v.kind == 'axial':
        out['velocity'] = {'axial': v.vector[2]}
    else:
        out['velocity'] = list(v.vector)
    out['label'] = req.label
    return out


def _coordinates_dict(c: _Coordinates) -> dict[str, float]:
    if c.frame == 'cylindrical':
        return {'r': c.r_over_a, 'theta': c.theta, 'z': c.z_over_a}
    return {'x': c.x, 'y': c.y, 'z': c.z}


# --- text -> plain data -------------------------------------------------------------------------


class _RequestLoader(getattr(yaml, 'CSafeLoader', yaml.SafeLoader)):  # libyaml: ~5x faster
    """Safe loader (plain data only) that refuses duplicate keys; see `_check_events`."""

    def construct_mapping(self, node, deep=False):
        # Replaces SafeConstructor's: no merge keys ('<<' then has no constructor: an error).
        if not isinstance(node, yaml.MappingNode):
            raise RequestError('', f'expected a mapping{_at(node)}')
        mapping = {}
        for key_node, value_node in node.value:
            key = self.construct_object(key_node, deep=deep)
            if not isinstance(key, Hashable):
                raise RequestError('', f'a key must be a scalar{_at(key_node)}')
            if key in mapping:
                raise RequestError('', f'duplicate key {_show(key)}{_at(key_node)}')
            mapping[key] = self.construct_object(value_node, deep=deep)
        return mapping


# Plain numbers as in YAML 1.2's core schema, not 1.1's: 25e-6, 1.0e5 and -.5 are floats (1.1:
# strings); 010 (1.1: octal 8), 1:30 (1.1: 90), 0x1F, 0b1 and 1_000 are not numbers at all.
_INT_TAG, _FLOAT_TAG = 'tag:yaml.org,2002:int', 'tag:yaml.org,2002:float'
_RequestLoader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag not in (_INT_TAG, _FLOAT_TAG)]
    for first, resolvers in _RequestLoader.yaml_implicit_resolvers.items()
}
_RequestLoader.add_implicit_resolver(
    _INT_TAG, re.compile(r'\A[-+]?(?:0|[1-9][0-9]*)\Z'), list('-+0123456789')
)
_RequestLoader.add_implicit_resolver(
    _FLOAT_TAG,
    re.compile(rf'{_FLOAT.pattern}|\A[-+]?\.(?:inf|Inf|INF)\Z|\A\.(?:nan|NaN|NAN)\Z'),
    list('-+.0123456789'),
)


def _check_events(text: str) -> None:
    """Refuse anchors, aliases and nodes deeper than MAX_DEPTH, from the event stream, before any
    node is built (an alias bomb stops at its first anchor)."""
    depth = 0
    for event in yaml.parse(text, Loader=_RequestLoader):
        if isinstance(event, yaml.AliasEvent) or getattr(event, 'anchor', None) is not None:
            raise RequestError('', f'YAML anchors and aliases are not allowed{_at(event)}')
        if isinstance(event, yaml.NodeEvent) and depth >= MAX_DEPTH:
            raise RequestError('', f'nested deeper than {MAX_DEPTH} levels{_at(event)}')
        if isinstance(event, yaml.CollectionStartEvent):
            depth += 1
        elif isinstance(event, yaml.CollectionEndEvent):
            depth -= 1


def _at(item: Any) -> str:
    mark = item.start_mark
    return f' (line {mark.line + 1}, column {mark.column + 1})'


def _load(text: str | bytes) -> Any:
    if isinstance(text, bytes | bytearray):
        if len(text) > MAX_BYTES:
            raise RequestError('', f'larger than {MAX_BYTES} bytes')
        try:
            text = bytes(text).decode('utf-8')
        except UnicodeDecodeError as exc:
            raise RequestError('', f'not valid UTF-8 (byte {exc.start})') from None
    elif not isinstance(text, str):
        raise RequestError('', f'must be text (str or UTF-8 bytes), got {type(text).__name__}')
    elif len(text) > MAX_BYTES or len(text.encode('utf-8', 'surrogatepass')) > MAX_BYTES:
        raise RequestError('', f'larger than {MAX_BYTES} bytes')
    text = text.removeprefix('\ufeff')
    if not text.strip():
        raise RequestError('', 'empty request')
    if text.lstrip().startswith('{'):
        try:
            return _check_depth(json.loads(text, object_pairs_hook=_json_object))
        except RequestError:
            raise
        except json.JSONDecodeError:
            pass  # not JSON: read it as a YAML flow mapping
        except RecursionError:
            raise RequestError('', f'nested deeper than {MAX_DEPTH} levels') from None
        except ValueError as exc:  # e.g. an integer with too many digits
            raise RequestError('', f'JSON: {_one_line(exc)}') from None
    try:
        _check_events(text)
        loader = _RequestLoader(text)
        try:
            return loader.get_single_data()
        finally:
            loader.dispose()
    except RequestError:
        raise
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f' (line {mark.line + 1}, column {mark.column + 1})' if mark else ''
        raise RequestError('', f'YAML: {exc.problem or exc.context}{where}') from None
    except (yaml.YAMLError, ValueError, OverflowError) as exc:
        raise RequestError('', f'YAML: {_one_line(exc)}') from None


def _one_line(exc: Exception) -> str:
    return ' '.join(str(exc).split())[:200]


def _json_object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    obj = {}
    for key, value in pairs:
        if key in obj:
            raise RequestError('', f'duplicate key {_show(key)}')
        obj[key] = value
    return obj


def _check_depth(data: Any) -> Any:
    stack = [(data, 1)]
    while stack:
        item, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise RequestError('', f'nested deeper than {MAX_DEPTH} levels')
        if isinstance(item, dict | list):
            children = item.values() if isinstance(item, dict) else item
            stack.extend((child, depth + 1) for child in children)
    return data


# --- plain data -> request ----------------------------------------------------------------------


def _show(value: Any) -> str:
    if isinstance(value, int) and abs(value) > 10**18:
        return 'a very large integer'  # repr() of a huge int may itself raise
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + '...'


def _kind(value: Any) -> str:
    """What a refused value is, for a reason."""
    if isinstance(value, bool):
        return f'the boolean {value} (YAML reads yes/no/on/off/true/false as booleans)'
    if isinstance(value, str):
        if _FLOAT.match(value.strip()):
            return f'the string {_show(value)} (a number in quotes: write it without them)'
        return f'the string {_show(value)}'
    if isinstance(value, int | float):
        return _show(value)
    if isinstance(value, list):
        return 'a list'
    if isinstance(value, dict):
        return 'a mapping'
    return 'null' if value is None else f'a value of type {type(value).__name__}'


def _join(name: str, key: Any) -> str:
    shown = key if isinstance(key, str) and key.isprintable() and len(key) <= 40 else _show(key)
    return f'{name}.{shown}' if name else shown


def _mapping(value: Any, name: str, allowed: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(value, dict):
        what = 'the request' if not name else name
        raise RequestError(
            name, f'{what} must be a mapping with keys {", ".join(allowed)}; got {_kind(value)}'
        )
    for key, item in value.items():
        if key not in allowed:
            expected = ', '.join(allowed)
            raise RequestError(_join(name, key), f'unknown key; expected one of {expected}')
        if item is None:
            raise RequestError(_join(name, key), 'has no value (omit the key for its default)')
    return value


def _number(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise RequestError(name, f'must be a number, got {_kind(value)}')
    try:
        number = float(value)
    except OverflowError:
        raise RequestError(name, f'is out of range, got {_show(value)}') from None
    if not math.isfinite(number):
        raise RequestError(name, f'must be finite, got {number}')
    return number


def _positive(value: Any, name: str) -> float:
    number = _number(value, name)
    if number <= 0:
        raise RequestError(name, f'must be > 0, got {number:g}')
    return number


def _count(value: Any, max_count: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise RequestError('count', f'must be an integer, got {_kind(value)}')
    if not 1 <= value <= max_count:
        raise RequestError('count', f'must be in 1..{max_count}, got {_show(value)}')
    return value


def _size(value: Any, name: str) -> float:
    number = _number(value, name)
    if not 0 < number <= MAX_DIAMETER:
        raise RequestError(name, f'must be > 0 and <= {MAX_DIAMETER:g} m, got {number:g} m')
    return number


def _diameter(value: Any, max_count: int) -> DiameterSpec:
    if isinstance(value, dict):
        fields = _mapping(value, 'diameter', ('min', 'max', 'distribution'))
        for key in ('min', 'max'):
            if key not in fields:
                raise RequestError(f'diameter.{key}', 'is required for a diameter range')
        low = _size(fields['min'], 'diameter.min')
        high = _size(fields['max'], 'diameter.max')
        if low >= high:
            raise RequestError('diameter.max', f'must exceed min = {low:g} m, got {high:g} m')
        distribution = fields.get('distribution', 'uniform')
        if not isinstance(distribution, str) or distribution not in DISTRIBUTIONS:
            raise RequestError(
                'diameter.distribution',
                f'must be one of {", ".join(DISTRIBUTIONS)}, got {_kind(distribution)}',
            )
        return DiameterSpec('range', min=low, max=high, distribution=distribution)
    if isinstance(value, list):
        if not 1 <= len(value) <= max_count:
            raise RequestError('diameter', f'a list needs 1..{max_count} values, got {len(value)}')
        sizes = tuple(_size(item, f'diameter[{i}]') for i, item in enumerate(value))
        return DiameterSpec('list', values=sizes)
    return DiameterSpec('fixed', value=_size(value, 'diameter'))


def _frame(fields: dict[str, Any], name: str) -> str | None:
    """The frame the keys name: 'cylindrical' (r, theta), 'cartesian' (x, y), None (only z)."""
    cylindrical = 'r' in fields or 'theta' in fields
    cartesian = 'x' in fields or 'y' in fields
    if cylindrical and cartesian:
        raise RequestError(name, 'mixes cylindrical keys (r, theta) with cartesian keys (x, y)')
    return 'cylindrical' if cylindrical else 'cartesian' if cartesian else None


def _position(value: Any, default: tuple[float, float, float]) -> Position:
    fields = _mapping(value, 'position', _COORDINATE_KEYS)
    if _frame(fields, 'position') == 'cartesian':
        for key in ('x', 'y', 'z'):
            if key not in fields:
                raise RequestError(f'position.{key}', 'is required in a cartesian position (m)')
        x, y, z = (_number(fields[key], f'position.{key}') for key in ('x', 'y', 'z'))
        return Position('cartesian', x=x, y=y, z=z)
    r, theta, z = (
        _number(fields.get(key, fallback), f'position.{key}')
        for key, fallback in zip(('r', 'theta', 'z'), default, strict=True)
    )
    return Position('cylindrical', r_over_a=r, theta=theta, z_over_a=z)


def _spread(value: Any, frame: str) -> Spread:
    fields = _mapping(value, 'spread', _COORDINATE_KEYS)
    given = _frame(fields, 'spread')
    if given not in (None, frame):
        raise RequestError('spread', f'is {given} but the position is {frame}')
    keys = ('r', 'theta', 'z') if frame == 'cylindrical' else ('x', 'y', 'z')
    widths = []
    for key in keys:
        width = _number(fields.get(key, 0.0), f'spread.{key}')
        if width < 0:
            raise RequestError(f'spread.{key}', f'must be >= 0 (a full width), got {width:g}')
        widths.append(width)
    a, b, c = widths
    if frame == 'cylindrical':
        return Spread(frame, r_over_a=a, theta=min(b, 2 * math.pi), z_over_a=c)
    return Spread(frame, x=a, y=b, z=c)


def _check_inside(position: Position, spread: Spread, defaults: RequestDefaults) -> None:
    """Refuse particles that would not start strictly inside the chamber."""
    if position.frame == 'cylindrical':
        r, half = position.r_over_a, spread.r_over_a / 2
        if not 0 <= r < 1:
            raise RequestError('position.r', f'r/a must be in [0, 1) (inside the wall), got {r:g}')
        if r - half < 0 or r + half >= 1:
            raise RequestError(
                'spread.r',
                f'r/a -+ spread/2 spans [{r - half:g}, {r + half:g}], not inside [0, 1)',
            )
        _check_axial(position.z_over_a, spread.z_over_a, defaults.chamber_length_ratio)
        return
    a = defaults.chamber_radius
    radius = math.hypot(position.x, position.y) / a
    if radius >= 1:
        raise RequestError(
            'position', f'hypot(x, y)/a = {radius:g} must be < 1 (inside the wall, a = {a:g} m)'
        )
    reach = math.hypot(abs(position.x) + spread.x / 2, abs(position.y) + spread.y / 2) / a
    if reach >= 1:
        raise RequestError('spread', f'the spread box reaches r/a = {reach:g}; it must stay < 1')
    _check_axial(position.z / a, spread.z / a, defaults.chamber_length_ratio)


def _check_axial(z: float, width: float, length_ratio: float) -> None:
    if not 0 < z < length_ratio:
        raise RequestError(
            'position.z',
            f'z/a = {z:g} must be > 0 (headwall) and < L/a = {length_ratio:g} (exit plane)',
        )
    low, high = z - width / 2, z + width / 2
    if not (low > 0 and high < length_ratio):
        raise RequestError(
            'spread.z',
            f'z/a -+ spread/2 spans [{low:g}, {high:g}], not inside (0, {length_ratio:g})',
        )


def _velocity(value: Any) -> VelocitySpec:
    if isinstance(value, list):
        if len(value) != 3:
            raise RequestError('velocity', f'a vector needs 3 components (m/s), got {len(value)}')
        vector = tuple(_number(item, f'velocity[{i}]') for i, item in enumerate(value))
        return VelocitySpec('vector', vector)
    if isinstance(value, dict):
        fields = _mapping(value, 'velocity', ('axial',))
        if 'axial' not in fields:
            raise RequestError('velocity.axial', 'is required in {axial: w} (m/s)')
        return VelocitySpec('axial', (0.0, 0.0, _number(fields['axial'], 'velocity.axial')))
    if not isinstance(value, str) or value != 'fluid':
        raise RequestError(
            'velocity', f"must be 'fluid', [vx, vy, vz] or {{axial: w}} (m/s), got {_kind(value)}"
        )
    return VelocitySpec('fluid')


def _label(value: Any) -> str:
    if not isinstance(value, str):
        raise RequestError('label', f'must be a string (quote it), got {_kind(value)}')
    if len(value) > MAX_LABEL or not value.isprintable():
        raise RequestError(
            'label', f'must be at most {MAX_LABEL} printable characters, got {_show(value)}'
        )
    return value
