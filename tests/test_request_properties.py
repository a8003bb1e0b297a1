"""Property tests of the injection-request parser: any input gives a request or a RequestError."""

import json
import math

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_request import DEFAULTS  # the same chamber and limits as the table tests

from particle_sim.engine.request import (
    DISTRIBUTIONS,
    MAX_DIAMETER,
    MAX_LABEL,
    InjectionRequest,
    RequestError,
    parse_request,
    request_to_dict,
)

BOUNDED = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

KEYS = ["count", "position", "spread", "diameter", "density_ratio", "density", "velocity", "label"]
SUBKEYS = ["r", "theta", "z", "x", "y", "min", "max", "distribution", "axial"]
WORDS = ["fluid", "uniform", "log-uniform", "25e-6", ".nan", "NaN", "yes", "null", ""]
TOKENS = KEYS + SUBKEYS + WORDS + list("{}[]:,-&*!?|>'\"#%@`~\n\t ") + ["0.1", "1e9", "-.inf"]


def outcome(text) -> InjectionRequest | None:
    """Parse; return the request, or None for a RequestError (any other exception fails)."""
    try:
        req = parse_request(text, DEFAULTS)
    except RequestError as err:
        assert isinstance(err.field, str) and isinstance(err.reason, str) and err.reason
        return None
    assert_valid(req)
    return req


def finite(*values) -> bool:
    return all(isinstance(v, float) and math.isfinite(v) for v in values)


def assert_valid(req: InjectionRequest) -> None:
    """Every numeric field finite and within the range the parser promises."""
    assert type(req.count) is int and 1 <= req.count <= DEFAULTS.max_count
    p, s = req.position, req.spread
    assert p.frame == s.frame
    if p.frame == "cylindrical":
        assert finite(p.r_over_a, p.theta, p.z_over_a, s.r_over_a, s.theta, s.z_over_a)
        assert 0 <= p.r_over_a - s.r_over_a / 2 and p.r_over_a + s.r_over_a / 2 < 1
        assert 0 <= s.theta <= 2 * math.pi
        low, high = p.z_over_a - s.z_over_a / 2, p.z_over_a + s.z_over_a / 2
    else:
        assert finite(p.x, p.y, p.z, s.x, s.y, s.z) and min(s.x, s.y, s.z) >= 0
        reach = math.hypot(abs(p.x) + s.x / 2, abs(p.y) + s.y / 2)
        assert reach < DEFAULTS.chamber_radius
        low, high = ((p.z + sign * s.z / 2) / DEFAULTS.chamber_radius for sign in (-1, 1))
    assert 0 < low and high < DEFAULTS.chamber_length_ratio
    d = req.diameter
    sizes = {"fixed": (d.value,), "range": (d.min, d.max), "list": d.values}[d.kind]
    assert sizes and all(finite(v) and 0 < v <= MAX_DIAMETER for v in sizes)
    if d.kind == "range":
        assert d.min < d.max and d.distribution in DISTRIBUTIONS
    assert (req.density is None) != (req.density_ratio is None)
    density = req.density if req.density is not None else req.density_ratio
    assert finite(density) and density > 0
    assert req.velocity.kind in ("fluid", "vector", "axial")
    assert req.velocity.kind == "fluid" or finite(*req.velocity.vector)
    assert isinstance(req.label, str) and len(req.label) <= MAX_LABEL and req.label.isprintable()


# (1) arbitrary text and bytes


@BOUNDED
@given(st.one_of(st.text(), st.binary(), st.lists(st.sampled_from(TOKENS)).map("".join)))
def test_arbitrary_input_gives_a_request_or_a_request_error(text):
    outcome(text)


@BOUNDED
@given(st.lists(st.sampled_from(TOKENS)).map("".join))
def test_arbitrary_input_after_a_brace(text):
    outcome("{" + text)
    outcome(("count: 1\n" + text).encode())


# (2) arbitrary nested JSON-like structures using the schema's key names

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.integers(min_value=-(10**400), max_value=10**400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-2.0, max_value=6.0),
    st.sampled_from(WORDS),
    st.text(max_size=20),
)
keys = st.one_of(st.sampled_from(KEYS + SUBKEYS), st.text(max_size=10))
structures = st.recursive(
    scalars,
    lambda children: st.one_of(
        st.lists(children, max_size=5), st.dictionaries(keys, children, max_size=5)
    ),
    max_leaves=25,
)
requests = st.dictionaries(st.sampled_from(KEYS), structures, max_size=8)


@BOUNDED
@given(requests)
def test_nested_structures_as_json(data):
    outcome(json.dumps(data))


@BOUNDED
@given(requests)
def test_nested_structures_as_yaml(data):
    outcome(yaml.safe_dump(data))
    outcome(yaml.safe_dump(data, default_flow_style=True))


@BOUNDED
@given(structures)
def test_any_top_level_structure(data):
    outcome(json.dumps(data))
    outcome(yaml.safe_dump(data))


# (3) valid requests round-trip

size = st.floats(min_value=1e-7, max_value=MAX_DIAMETER)
number = st.floats(min_value=-1e3, max_value=1e3)


@st.composite
def valid_requests(draw) -> dict:
    out = {}
    if draw(st.booleans()):
        out["count"] = draw(st.integers(1, DEFAULTS.max_count))
    length = DEFAULTS.chamber_length_ratio
    z = draw(st.floats(min_value=1e-3, max_value=length - 1e-3))
    z_width = draw(st.floats(0, 0.999)) * 2 * min(z, length - z)
    if draw(st.booleans()):
        r = draw(st.floats(0, 0.99))
        out["position"] = {"r": r, "theta": draw(number), "z": z}
        out["spread"] = {
            "r": draw(st.floats(0, 0.999)) * 2 * min(r, 1 - r),
            "theta": draw(st.floats(0, 10)),
            "z": z_width,
        }
    else:
        a = DEFAULTS.chamber_radius
        x, y = draw(st.floats(-0.6 * a, 0.6 * a)), draw(st.floats(-0.6 * a, 0.6 * a))
        out["position"] = {"x": x, "y": y, "z": z * a}
        out["spread"] = {"x": draw(st.floats(0, 0.1 * a)), "y": draw(st.floats(0, 0.1 * a))}
        out["spread"]["z"] = z_width * a
    out["diameter"] = draw(
        st.one_of(
            size,
            st.lists(size, min_size=1, max_size=10),
            st.tuples(size, size, st.sampled_from(DISTRIBUTIONS))
            .filter(lambda t: t[0] != t[1])
            .map(lambda t: {"min": min(t[:2]), "max": max(t[:2]), "distribution": t[2]}),
        )
    )
    key = draw(st.sampled_from(["density", "density_ratio", None]))
    if key:
        out[key] = draw(st.floats(min_value=1e-3, max_value=1e5))
    out["velocity"] = draw(
        st.one_of(
            st.just("fluid"),
            st.lists(number, min_size=3, max_size=3),
            number.map(lambda w: {"axial": w}),
        )
    )
    out["label"] = draw(st.text(st.characters(codec="utf-8").filter(str.isprintable), max_size=20))
    return out


@BOUNDED
@given(valid_requests(), st.sampled_from(KEYS), structures, st.sampled_from(SUBKEYS))
def test_valid_requests_with_one_field_replaced(data, key, value, subkey):
    # Near-valid requests reach the range checks far more often than random structures do.
    outcome(json.dumps({**data, key: value}))
    outcome(yaml.safe_dump({**data, key: value}))
    if isinstance(data.get(key), dict):
        outcome(json.dumps({**data, key: {**data[key], subkey: value}}))


@BOUNDED
@given(valid_requests())
def test_valid_requests_parse_and_round_trip(data):
    req = parse_request(json.dumps(data), DEFAULTS)
    assert_valid(req)
    normal = request_to_dict(req)
    assert parse_request(json.dumps(normal), DEFAULTS) == req
    assert parse_request(json.dumps(normal).encode(), DEFAULTS) == req
    assert request_to_dict(parse_request(json.dumps(normal), DEFAULTS)) == normal


@BOUNDED
@given(valid_requests())
def test_valid_requests_read_the_same_from_yaml(data):
    # safe_dump leaves a label such as '25e-6' unquoted, and this loader reads that as a float
    # (by design); labels are covered by the JSON test.
    data["label"] = "fig5-9"
    req = parse_request(json.dumps(data), DEFAULTS)
    assert parse_request(yaml.safe_dump(data), DEFAULTS) == req
    assert parse_request(yaml.safe_dump(data, default_flow_style=True), DEFAULTS) == req
