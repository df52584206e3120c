"""Study file, grid, configuration numbering and constraints (paper sec. 5.1, Fig. 3)."""

import itertools
import math

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from flexrobot_common.errors import UserError
from flexrobot_sim.study.expr import parse_expression
from flexrobot_sim.study.spec import (
    configuration_indices,
    configuration_number,
    grid,
    load_study,
    parse_study,
)

T = [0.001, 0.002, 0.003, 0.004, 0.005, 0.006]


def study_dict(**extra):
    s = {"name": "t", "parameters": [{"key": "links.1.section.t", "label": "t1", "values": T, "unit": "mm"},
                                     {"key": "links.2.section.t", "label": "t2", "values": T, "unit": "mm"}],
         "reference": {"links.1.section.t": 0.004, "links.2.section.t": 0.004}}
    s.update(extra)
    return {"study": s}


# --- numbering -------------------------------------------------------------------------------
def test_paper_numbering_6x6():
    """c = k1 + 6 k2 + 1, k1 indexing t1: 1-7-13-19-25-31 share t1 (paper Fig. 3)."""
    spec = parse_study(study_dict())
    configs = grid(spec)
    assert [c.c for c in configs] == list(range(1, 37))
    for cfg in configs:
        k1, k2 = cfg.k
        assert cfg.c == k1 + 6 * k2 + 1
        assert cfg.params == {"links.1.section.t": T[k1], "links.2.section.t": T[k2]}
    same_t1 = [c.c for c in configs if c.params["links.1.section.t"] == 0.001]
    assert same_t1 == [1, 7, 13, 19, 25, 31]
    assert [c.c for c in configs if c.params["links.2.section.t"] == 0.001] == [1, 2, 3, 4, 5, 6]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(1, 5), min_size=1, max_size=4))
def test_numbering_any_grid_is_a_bijection_first_axis_fastest(sizes):
    sizes = tuple(sizes)
    total = math.prod(sizes)
    seen = set()
    for k in itertools.product(*(range(n) for n in sizes)):
        c = configuration_number(k, sizes)
        assert configuration_indices(c, sizes) == k
        seen.add(c)
    assert seen == set(range(1, total + 1))
    if total > 1 and sizes[0] > 1:   # first axis fastest: its step changes c by one
        assert configuration_number((1, *[0] * (len(sizes) - 1)), sizes) == 2


def test_three_axis_grid_numbering_and_values():
    d = study_dict()
    d["study"]["parameters"].append({"key": "links.1.section.a", "values": [0.03, 0.035]})
    spec = parse_study(d)
    configs = grid(spec)
    assert len(configs) == 72 == spec.size
    c = configs[36]                       # k3 = 1 starts after the 36 of k3 = 0
    assert c.c == 37 and c.k == (0, 0, 1) and c.params["links.1.section.a"] == 0.035


# --- constraints -------------------------------------------------------------------------------
def test_constraint_eliminates_thicker_second_link():
    spec = parse_study(study_dict(constraints=["links.2.section.t <= links.1.section.t"]))
    configs = grid(spec)
    skipped = [c for c in configs if c.skipped_by]
    assert len(skipped) == 15                          # strictly above the diagonal of a 6 x 6 grid
    assert all(c.params["links.2.section.t"] > c.params["links.1.section.t"] for c in skipped)
    assert {c.c for c in configs if not c.skipped_by} >= {1, 2, 3, 4, 5, 6, 8}
    assert 7 in {c.c for c in skipped}                 # t1 = 1 mm, t2 = 2 mm


@pytest.mark.parametrize("text, env, expected", [
    ("a.1.b <= c", {"a.1.b": 1.0, "c": 2.0}, True),
    ("a.1.b <= c", {"a.1.b": 3.0, "c": 2.0}, False),
    ("1 < x < 3", {"x": 2.0}, True),
    ("1 < x < 3", {"x": 3.0}, False),
    ("2 * x + 1 == 7 and not x > 5", {"x": 3.0}, True),
    ("x ** 2 >= 9 or y == 'S355'", {"x": 1.0, "y": "S355"}, True),
    ("-x + 4 / 2 == 1", {"x": 1.0}, True),
    ("max(x, y) - min(x, y) <= 1e-3", {"x": 0.004, "y": 0.0035}, True),
    ("abs(x - y) > 0.5 * sqrt(4)", {"x": 0.0, "y": 1.5}, True),
    ("(x + 1) * 2 == x * 2 + 2", {"x": 5.0}, True),
])
def test_expression_semantics(text, env, expected):
    assert parse_expression(text)(env) is expected


@pytest.mark.parametrize("text", [
    "__import__('os').system('true')", "open('f')", "x; y", "x <", "lambda: 1", "x[0]",
    "x = 1", "", "1 2",
])
def test_expression_rejects_code(text):
    with pytest.raises(UserError):
        e = parse_expression(text)
        e({"x": 1.0})


def test_dotted_names_are_keys_not_attributes():
    e = parse_expression("x.__class__ == 1")
    assert e.names == {"x.__class__"}
    assert e({"x.__class__": 1.0}) is True
    with pytest.raises(UserError, match="no value"):
        e({"x": 1.0})


def test_expression_unknown_name():
    with pytest.raises(UserError, match="links.3.section.t"):
        parse_study(study_dict(constraints=["links.3.section.t <= links.1.section.t"]))


def test_constraint_must_be_boolean():
    spec = parse_study(study_dict(constraints=["links.1.section.t + 1"]))
    with pytest.raises(UserError, match="not a comparison"):
        grid(spec)


# --- file validation -------------------------------------------------------------------------------
@pytest.mark.parametrize("mutate, match", [
    (lambda s: s["parameters"].clear(), "empty grid"),
    (lambda s: s["parameters"][0].update(values=[]), "empty grid"),
    (lambda s: s["parameters"][0].pop("values"), "exactly one of"),
    (lambda s: s["parameters"][1].update(key="links.1.section.t"), "repeated"),
    (lambda s: s.update(bogus=1), "unknown key 'bogus'"),
    (lambda s: s["parameters"][0].update(unit="furlong"), "unknown display unit"),
    (lambda s: s.update(fatigue={"required_life_h": -1}), "required_life_h"),
    (lambda s: s.update(simulate={"cycles": 1.5}), "cycles"),
    (lambda s: s.update(simulate={"warmup_cycles": -1}), "warmup_cycles must be 0 or more"),
    (lambda s: s.update(simulate={"warmup_cycles": 0.5}), "warmup_cycles must be an integer"),
    (lambda s: s["parameters"][0].update(values=[0.001, None]), "number, a string"),
    (lambda s: s.update(robot="no/such/robot.yaml"), "no such file"),
])
def test_bad_study_files(mutate, match):
    d = study_dict()
    mutate(d["study"])
    with pytest.raises(UserError, match=match):
        parse_study(d)


def test_linspace_and_hash(tmp_path):
    d = study_dict()
    d["study"]["parameters"][0] = {"key": "links.1.section.t", "linspace": [0.001, 0.006, 6]}
    spec = parse_study(d)
    assert spec.axes[0].values == pytest.approx(T, rel=1e-12)
    same = parse_study(study_dict())
    assert parse_study(study_dict()).spec_hash() == same.spec_hash()
    other = study_dict()
    other["study"]["parameters"][0]["values"] = T[:5]
    assert parse_study(other).spec_hash() != same.spec_hash()
    described = study_dict(description="words only")
    assert parse_study(described).spec_hash() == same.spec_hash()


def test_load_study_file_errors(tmp_path):
    with pytest.raises(UserError, match="study file .* not found"):
        load_study(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("study: [unclosed\n")
    with pytest.raises(UserError, match="not valid YAML"):
        load_study(bad)
    good = tmp_path / "good.yaml"
    good.write_text(yaml.safe_dump(study_dict()))
    assert load_study(good).source == good.resolve()


def test_default_study_is_the_papers():
    spec = load_study()
    assert [a.values for a in spec.axes] == [tuple(T), tuple(T)]
    assert spec.reference == {spec.keys[0]: 0.004, spec.keys[1]: 0.004}
    assert spec.constraints == ()                       # the paper's Fig. 4 shows all 36
    assert all(c.skipped_by is None for c in grid(spec)) and spec.size == 36
    assert spec.required_life_h > 0


def test_vector_and_string_axes():
    """A joint COG (3-vector) and the material as axes: the robot gets plain lists and strings."""
    d = study_dict()
    d["study"]["parameters"] = [{"key": "joints.2.housing.cog", "values": [[0, 0, 0], [0.05, 0, 0]]},
                                {"key": "links.1.material", "values": ["S355", "EN AW-6082 T6"]}]
    d["study"]["reference"] = {}
    spec = parse_study(d)
    configs = grid(spec)
    assert [c.c for c in configs] == [1, 2, 3, 4]
    over = spec.overrides(configs[1].params)
    assert over == {"joints.2.housing.cog": [0.05, 0, 0], "links.1.material": "S355"}
    assert isinstance(over["joints.2.housing.cog"], list)


def test_warmup_cycles_default_and_setting():
    """The study simulates warm-up cycles before those it analyses (periodic steady state)."""
    from flexrobot_sim.study.spec import DEFAULT_WARMUP_CYCLES

    assert parse_study(study_dict()).warmup_cycles == DEFAULT_WARMUP_CYCLES == 2
    d = study_dict()
    d["study"]["simulate"] = {"warmup_cycles": 0}
    assert parse_study(d).warmup_cycles == 0
