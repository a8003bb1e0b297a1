"""Injection-request parser and validator (SPEC §4): happy paths, refusals, hostile input."""

import json
import math
import pickle

import pytest

from particle_sim.engine.request import (
    MAX_BYTES,
    DiameterSpec,
    InjectionRequest,
    Position,
    RequestDefaults,
    RequestError,
    Spread,
    VelocitySpec,
    parse_request,
    request_to_dict,
)

DEFAULTS = RequestDefaults(
    diameter=25.0e-6,
    density_ratio=100.0,
    chamber_radius=0.1,
    chamber_length_ratio=5.0,
    max_count=1000,
)

SPEC_EXAMPLE = """\
count: 50
position: {r: 0.1, theta: 0.0, z: 0.001}
spread: {r: 0.02, theta: 6.283, z: 0.0}
diameter: 25.0e-6
density_ratio: 100
velocity: fluid
label: fig5-4
"""


def parse(text):
    return parse_request(text, DEFAULTS)


def refusal(text) -> RequestError:
    with pytest.raises(RequestError) as info:
        parse(text)
    return info.value


def test_spec_example():
    req = parse(SPEC_EXAMPLE)
    assert req == InjectionRequest(
        count=50,
        position=Position("cylindrical", r_over_a=0.1, theta=0.0, z_over_a=0.001),
        spread=Spread("cylindrical", r_over_a=0.02, theta=6.283, z_over_a=0.0),
        diameter=DiameterSpec("fixed", value=25.0e-6),
        density_ratio=100.0,
        density=None,
        velocity=VelocitySpec("fluid"),
        label="fig5-4",
    )
    assert isinstance(req.density_ratio, float)


def test_empty_mapping_means_all_defaults():
    for text in ("{}", b"{}", "  {}\n"):
        req = parse(text)
        assert req.count == 1
        assert req.position == Position("cylindrical", r_over_a=0.1, theta=0.0, z_over_a=0.001)
        assert req.spread == Spread("cylindrical", r_over_a=0.0, theta=0.0, z_over_a=0.0)
        assert req.diameter == DiameterSpec("fixed", value=25.0e-6)
        assert (req.density_ratio, req.density) == (100.0, None)
        assert req.velocity == VelocitySpec("fluid")
        assert req.label == ""


@pytest.mark.parametrize(
    "text, attribute, expected",
    [
        ("count: 7", "count", 7),
        ("count: 1000", "count", 1000),
        ("position: {r: 0.5}", "position", Position("cylindrical", 0.5, 0.0, 0.001)),
        ("position: {theta: 1.5}", "position", Position("cylindrical", 0.1, 1.5, 0.001)),
        ("position: {z: 2}", "position", Position("cylindrical", 0.1, 0.0, 2.0)),
        ("position: {r: 0, theta: -3, z: 4.99}", "position", Position("cylindrical", 0, -3, 4.99)),
        (
            "position: {x: 0.05, y: -0.02, z: 0.3}",
            "position",
            Position("cartesian", x=0.05, y=-0.02, z=0.3),
        ),
        ("spread: {r: 0.1}", "spread", Spread("cylindrical", 0.1, 0.0, 0.0)),
        ("spread: {theta: 1.0, z: 0.001}", "spread", Spread("cylindrical", 0.0, 1.0, 0.001)),
        ("spread: {theta: 100.0}", "spread", Spread("cylindrical", 0.0, 2 * math.pi, 0.0)),
        ("diameter: 1.0e-6", "diameter", DiameterSpec("fixed", value=1e-6)),
        ("diameter: 0.01", "diameter", DiameterSpec("fixed", value=0.01)),
        (
            "diameter: {min: 1.0e-6, max: 50.0e-6}",
            "diameter",
            DiameterSpec("range", min=1e-6, max=50e-6, distribution="uniform"),
        ),
        (
            "diameter: {min: 1.0e-6, max: 50.0e-6, distribution: log-uniform}",
            "diameter",
            DiameterSpec("range", min=1e-6, max=50e-6, distribution="log-uniform"),
        ),
        ("diameter: [1.0e-6, 2.0e-6]", "diameter", DiameterSpec("list", values=(1e-6, 2e-6))),
        ("density_ratio: 0.5", "density_ratio", 0.5),
        ("density: 2500", "density", 2500.0),
        ("density: 2500", "density_ratio", None),
        ("velocity: fluid", "velocity", VelocitySpec("fluid")),
        ("velocity: [1, -2.5, 3]", "velocity", VelocitySpec("vector", (1.0, -2.5, 3.0))),
        ("velocity: {axial: 10}", "velocity", VelocitySpec("axial", (0.0, 0.0, 10.0))),
        ("velocity: {axial: -1.0}", "velocity", VelocitySpec("axial", (0.0, 0.0, -1.0))),
        ("label: fig5-4", "label", "fig5-4"),
        ("label: 'yes'", "label", "yes"),
        ("label: ''", "label", ""),
        ("label: " + "a" * 128, "label", "a" * 128),
    ],
)
def test_field_accepted(text, attribute, expected):
    assert getattr(parse(text), attribute) == expected


def test_cartesian_position_gets_a_cartesian_spread():
    req = parse("position: {x: 0.01, y: 0.0, z: 0.05}\nspread: {x: 0.002, z: 0.001}")
    assert req.spread == Spread("cartesian", x=0.002, y=0.0, z=0.001)
    zero = Spread("cartesian", x=0.0, y=0.0, z=0.0)
    assert parse("position: {x: 0.01, y: 0.0, z: 0.05}").spread == zero


def test_diameter_list_sets_count_unless_given():
    assert parse("diameter: [1.0e-6, 2.0e-6, 3.0e-6]").count == 3
    req = parse("count: 10\ndiameter: [1.0e-6, 2.0e-6, 3.0e-6]")
    assert (req.count, req.diameter.values) == (10, (1e-6, 2e-6, 3e-6))


def test_defaults_are_used():
    defaults = RequestDefaults(
        diameter=1e-4,
        density_ratio=1000.0,
        chamber_radius=0.5,
        chamber_length_ratio=2.0,
        count=3,
        position=(0.7, 1.0, 1.5),
    )
    req = parse_request("{}", defaults)
    assert (req.count, req.diameter.value, req.density_ratio) == (3, 1e-4, 1000.0)
    assert req.position == Position("cylindrical", 0.7, 1.0, 1.5)
    assert parse_request("position: {r: 0.2}", defaults).position == Position(
        "cylindrical", 0.2, 1.0, 1.5
    )


def test_defaults_are_checked():
    with pytest.raises(ValueError):
        RequestDefaults(diameter=1e-5, density_ratio=1.0, chamber_radius=0, chamber_length_ratio=1)
    with pytest.raises(ValueError):
        RequestDefaults(
            diameter=1e-5, density_ratio=1.0, chamber_radius=1, chamber_length_ratio=1, count=0
        )


@pytest.mark.parametrize(
    "text, field",
    [
        # count
        ("count: 0", "count"),
        ("count: -3", "count"),
        ("count: 1001", "count"),
        ("count: 2.0", "count"),
        ("count: true", "count"),
        ("count: '5'", "count"),
        ("count: [5]", "count"),
        ("count: " + "9" * 30, "count"),
        ("count: 010", "count"),  # YAML 1.1: octal 8; YAML 1.2: 10
        ("count: 1:30", "count"),  # YAML 1.1: sexagesimal 90
        ("count: 1_000", "count"),
        ("count: 0x10", "count"),
        # position
        ("position: 0.1", "position"),
        ("position: {r: 1.0}", "position.r"),
        ("position: {r: 1.5}", "position.r"),
        ("position: {r: -0.1}", "position.r"),
        ("position: {r: .nan}", "position.r"),
        ("position: {theta: .inf}", "position.theta"),
        ("position: {z: 0}", "position.z"),
        ("position: {z: -0.1}", "position.z"),
        ("position: {z: 5.0}", "position.z"),
        ("position: {z: 6}", "position.z"),
        ("position: {r: 0.1, x: 0.1}", "position"),
        ("position: {q: 1}", "position.q"),
        ("position: {x: 0.01, z: 0.05}", "position.y"),
        ("position: {x: 0.01, y: 0.0}", "position.z"),
        ("position: {x: 0.1, y: 0.0, z: 0.05}", "position"),
        ("position: {x: 0.08, y: 0.08, z: 0.05}", "position"),
        ("position: {x: 0.01, y: 0.0, z: 0.0}", "position.z"),
        ("position: {x: 0.01, y: 0.0, z: 0.5}", "position.z"),
        ("position: {r: '0.1'}", "position.r"),
        ("position: {r: null}", "position.r"),
        # spread
        ("spread: {r: -0.01}", "spread.r"),
        ("spread: {r: 0.3}", "spread.r"),
        ("position: {r: 0.95}\nspread: {r: 0.1}", "spread.r"),
        ("position: {z: 0.001}\nspread: {z: 0.002}", "spread.z"),
        ("position: {z: 4.9}\nspread: {z: 0.2}", "spread.z"),
        ("spread: {z: .inf}", "spread.z"),
        ("spread: {x: 0.01}", "spread"),
        ("position: {x: 0.0, y: 0.0, z: 0.05}\nspread: {r: 0.01}", "spread"),
        ("position: {x: 0.09, y: 0.0, z: 0.05}\nspread: {x: 0.03}", "spread"),
        ("position: {x: 0.0, y: 0.0, z: 0.05}\nspread: {z: 0.1}", "spread.z"),
        ("spread: {w: 1}", "spread.w"),
        ("spread: [0.1]", "spread"),
        # diameter
        ("diameter: 0", "diameter"),
        ("diameter: -25.0e-6", "diameter"),
        ("diameter: 0.02", "diameter"),
        ("diameter: .nan", "diameter"),
        ("diameter: -.inf", "diameter"),
        ("diameter: '25e-6'", "diameter"),
        ('diameter: "25.0e-6"', "diameter"),
        ("diameter: large", "diameter"),
        ("diameter: {min: 1.0e-6}", "diameter.max"),
        ("diameter: {max: 1.0e-6}", "diameter.min"),
        ("diameter: {min: 0, max: 1.0e-6}", "diameter.min"),
        ("diameter: {min: 1.0e-6, max: 1.0}", "diameter.max"),
        ("diameter: {min: 2.0e-6, max: 1.0e-6}", "diameter.max"),
        ("diameter: {min: 2.0e-6, max: 2.0e-6}", "diameter.max"),
        ("diameter: {min: 1.0e-6, max: 2.0e-6, distribution: normal}", "diameter.distribution"),
        ("diameter: {min: 1.0e-6, max: 2.0e-6, distribution: [uniform]}", "diameter.distribution"),
        ("diameter: {min: 1.0e-6, max: 2.0e-6, mean: 1.5e-6}", "diameter.mean"),
        ("diameter: []", "diameter"),
        ("diameter: [1.0e-6, -1.0e-6]", "diameter[1]"),
        ("diameter: [1.0e-6, .nan]", "diameter[1]"),
        ("diameter: [" + ", ".join(["1.0e-6"] * 1001) + "]", "diameter"),
        # density
        ("density_ratio: 0", "density_ratio"),
        ("density_ratio: -100", "density_ratio"),
        ("density_ratio: .nan", "density_ratio"),
        ("density_ratio: true", "density_ratio"),
        ("density: -1", "density"),
        ("density: .inf", "density"),
        ("density: 1000\ndensity_ratio: 100", "density"),
        # velocity
        ("velocity: gas", "velocity"),
        ("velocity: 10", "velocity"),
        ("velocity: [1, 2]", "velocity"),
        ("velocity: [1, 2, 3, 4]", "velocity"),
        ("velocity: [1, .nan, 3]", "velocity[1]"),
        ("velocity: [1, 2, '3']", "velocity[2]"),
        ("velocity: {axial: .inf}", "velocity.axial"),
        ("velocity: {radial: 1}", "velocity.radial"),
        ("velocity: {}", "velocity.axial"),
        # label
        ("label: 5", "label"),
        ("label: yes", "label"),
        ("label: " + "a" * 129, "label"),
        ('label: "a\\tb"', "label"),
        ("label: [a]", "label"),
        # the request as a whole
        ("colour: red", "colour"),
        ("Count: 5", "Count"),
        ("- count: 5", ""),
        ("count", ""),
        ("42", ""),
    ],
)
def test_refused_naming_the_field(text, field):
    err = refusal(text)
    assert err.field == field, str(err)
    assert err.reason
    assert str(err) == f"{field}: {err.reason}"


def test_refusal_reasons_say_why():
    assert "quotes" in refusal("diameter: '25e-6'").reason
    assert "finite" in refusal("diameter: .nan").reason
    assert "boolean" in refusal("label: no").reason
    assert "expected one of" in refusal("colour: red").reason
    assert "mutually exclusive" in refusal("density: 1.0\ndensity_ratio: 1.0").reason


def test_request_error_is_a_value_error_and_pickles():
    err = RequestError("position.r", "r/a must be < 1")
    assert isinstance(err, ValueError)
    assert str(err) == "position.r: r/a must be < 1"
    again = pickle.loads(pickle.dumps(err))
    assert (again.field, again.reason) == (err.field, err.reason)


@pytest.mark.parametrize("text", ["diameter: 25e-6", "diameter: 2.5E-5", "diameter: 0.25e-4"])
def test_pyyaml_float_quirk_exponents_without_dot_or_sign(text):
    # PyYAML (YAML 1.1) resolves these as strings; users write them, so they are floats here.
    assert parse(text).diameter.value == pytest.approx(25e-6, rel=1e-15)


def test_yaml_1_1_number_forms_are_not_misread():
    assert parse("diameter: [010e-6]").diameter.values == (1e-5,)
    assert refusal("diameter: 2.5_0e-5").field == "diameter"
    assert refusal("density: 1:30").field == "density"


def test_more_float_literals():
    assert parse("density_ratio: 1e3").density_ratio == 1000.0
    assert parse("density_ratio: 1.0e3").density_ratio == 1000.0
    assert parse("velocity: [-.5, +.5, 1.]").velocity.vector == (-0.5, 0.5, 1.0)


@pytest.mark.parametrize(
    "text, expected",
    [
        ('{"count": 5, "diameter": 25e-6}', (5, 25e-6)),
        ('  {"count": 5}', (5, 25e-6)),
        ("{count: 5, diameter: 25e-6}", (5, 25e-6)),  # YAML flow mapping, as ros2 topic pub
        (b'{"count": 5}', (5, 25e-6)),
        ('\ufeff{"count": 5}', (5, 25e-6)),
        ("\ufeffcount: 5".encode(), (5, 25e-6)),
    ],
)
def test_json_and_flow_yaml(text, expected):
    req = parse(text)
    assert (req.count, req.diameter.value) == expected


@pytest.mark.parametrize(
    "text, field",
    [
        ('{"diameter": NaN}', "diameter"),
        ('{"diameter": Infinity}', "diameter"),
        ('{"density": -Infinity}', "density"),
        ('{"density": 1e400}', "density"),
        ('{"count": 5, "count": 6}', ""),
        ('{"count": true}', "count"),
        ('{"label": null}', "label"),
        ('{"diameter": "25e-6"}', "diameter"),
        ('{"position": {"r": 0.1, "r": 0.2}}', ""),
        ('{"count": 5', ""),
        ('{"count": 5} trailing', ""),
        ('{"count": ' + "9" * 5000 + "}", ""),
        ('{"count": ' + "9" * 400 + "}", "count"),
        ('{"density": ' + "9" * 400 + "}", "density"),
    ],
)
def test_json_refused(text, field):
    assert refusal(text).field == field


@pytest.mark.parametrize(
    "text",
    [
        "",
        "   \n\t",
        "# only a comment",
        "---",
        b"",
        "count: [1, 2",
        "count: 5\n  bad indent: 1",
        "count: 5\ncount: 6",
        "? [a, b]\n: 1",
        "count: 5\n---\ncount: 6",
        "<<: {count: 3}",
        'count: !!python/object/apply:os.system ["true"]',
        "count: !!python/name:os.system",
        "x: !!timestamp 2001-13-45",
        "count: " + "9" * 5000,
        "count: 5\x00",
        "\x1b[31mcount: 5",
        b"count: \xff",
        b"\xc3\x28",
        "label: \ud800",
    ],
)
def test_syntax_and_structure_refused_with_empty_field(text):
    err = refusal(text)
    assert err.field == ""
    assert err.reason


def test_syntax_error_reports_line_and_column():
    assert "line 3" in refusal("count: 5\nlabel: a b\n  c: 1\n").reason


def test_non_text_input_refused():
    assert refusal(None).field == ""
    assert refusal(42).field == ""


def test_yaml_tags_for_foreign_types_refused():
    assert refusal("count: !!binary aGVsbG8=").field == "count"
    assert refusal("label: 2001-12-14").field == "label"
    assert refusal("label: !!set {a}").field == "label"


def test_anchor_and_alias_refused():
    for text in ("a: &x 1\nb: *x", "count: &n 5", "position: &p {r: 0.1}\nspread: *p"):
        err = refusal(text)
        assert (err.field, "alias" in err.reason) == ("", True)


def test_billion_laughs_refused_before_expansion():
    """Refused at its first anchor, by the event scan, so nothing is ever expanded."""
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, 10):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    bomb = "\n".join(lines)
    for text in (bomb, "a: &a [*a, *a, *a]"):
        err = refusal(text)
        assert err.field == "" and ("alias" in err.reason or "anchor" in err.reason), str(err)


@pytest.mark.parametrize("opening, closing", [("[", "]"), ("{a: ", "}"), ('{"a": ', "}")])
def test_deep_nesting_refused(opening, closing):
    for depth in (9, 50, 8000):
        text = "count: 1\nx: " if opening == "[" else ""
        err = refusal(text + opening * depth + "1" + closing * depth)
        assert err.field == "" and "nest" in err.reason, str(err)


def test_nesting_within_the_limit_is_not_a_syntax_error():
    # Depth 8 passes the parser; the unknown key is what is refused.
    assert refusal("x: [[[[[[1]]]]]]").field == "x"
    assert refusal('{"x": [[[[[[1]]]]]]}').field == "x"


def test_huge_input_refused_before_parsing():
    huge = "label: " + "a" * MAX_BYTES
    for text in (huge, huge.encode(), "é" * (MAX_BYTES // 2 + 1), "[" * (10 * MAX_BYTES)):
        err = refusal(text)
        assert err.field == "" and "larger" in err.reason


def test_input_just_under_the_limit_parses():
    text = "count: 5\n" + "#" * (MAX_BYTES - 20) + "\n"
    assert parse(text).count == 5


ROUND_TRIP = [
    SPEC_EXAMPLE,
    "{}",
    "position: {x: 0.01, y: -0.02, z: 0.05}\nspread: {x: 0.001, y: 0.002, z: 0.003}",
    "diameter: {min: 1.0e-6, max: 5.0e-5, distribution: log-uniform}\ndensity: 2500",
    "count: 7\ndiameter: [1.0e-6, 1.0e-5, 1.0e-4]\nvelocity: [1, 2, 3]",
    "velocity: {axial: 100}\nlabel: fig5-9\nspread: {theta: 7}",
]


@pytest.mark.parametrize("text", ROUND_TRIP)
def test_round_trip(text):
    req = parse(text)
    normal = request_to_dict(req)
    assert parse(json.dumps(normal)) == req
    assert request_to_dict(parse(json.dumps(normal))) == normal


def test_request_to_dict_form():
    assert request_to_dict(parse(SPEC_EXAMPLE)) == {
        "count": 50,
        "position": {"r": 0.1, "theta": 0.0, "z": 0.001},
        "spread": {"r": 0.02, "theta": 6.283, "z": 0.0},
        "diameter": 25e-6,
        "density_ratio": 100.0,
        "velocity": "fluid",
        "label": "fig5-4",
    }
    assert request_to_dict(parse("velocity: {axial: 10}\ndensity: 1.5"))["velocity"] == {
        "axial": 10.0
    }
