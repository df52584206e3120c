"""Property: whatever robot override or stress CSV a user gives, `flexrobot` ends in exit 0 with
finite results, or in exit 2 with one `flexrobot: error:` line and no traceback, in bounded time.

Each example is one real `flexrobot` process (its own interpreter, killed at TIME_BOUND_S), so a
traceback, a hang or a crash shows as itself. The simulations are short (a 0.02 rad move), so the
numbers are bounded: a few seconds of process start-up per example.
"""

import json
import math
import subprocess

from conftest import VENV_BIN
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

FLEXROBOT = str(VENV_BIN / "flexrobot")
TIME_BOUND_S = 120          # a hang, not a slow run: a clean refusal takes seconds
SHORT = ["--set", "trajectory.waypoints=[[0, 0.3, -0.6], [0.02, 0.3, -0.6]]", "--set", "trajectory.dwell=0.01"]
SETTINGS = settings(max_examples=20, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def run(*args):
    return subprocess.run([FLEXROBOT, *map(str, args)], capture_output=True, text=True, timeout=TIME_BOUND_S)


def assert_clean_end(done) -> dict | None:
    """Exit 0 and a JSON document on stdout (returned), or exit 2 and one error line."""
    assert "Traceback" not in done.stderr, done.stderr
    if done.returncode == 0:
        return json.loads(done.stdout)
    errors = [line for line in done.stderr.strip().splitlines() if not line.startswith("flexrobot: warning: ")]
    assert done.returncode == 2, (done.returncode, done.stderr)
    assert len(errors) == 1 and errors[0].startswith("flexrobot: error: "), done.stderr
    return None


def finite_numbers(doc):
    """Every number in a JSON document (bools excluded)."""
    if isinstance(doc, dict):
        for v in doc.values():
            yield from finite_numbers(v)
    elif isinstance(doc, list):
        for v in doc:
            yield from finite_numbers(v)
    elif isinstance(doc, (int, float)) and not isinstance(doc, bool):
        yield doc


# --- random robot overrides ----------------------------------------------------------------------

KEYS = ["links.1.section.t", "links.2.section.a", "links.1.length", "links.2.length", "links.3.length",
        "link.1.length", "payload.mass", "payload.cog", "joints.2.control.kp", "joints.3.control.kd",
        "joints.1.gearbox.stiffness", "joints.2.gearbox.damping", "joints.2.gearbox.torque_max",
        "joints.3.limits.v_max", "trajectory.dwell", "trajectory.v_max", "simulation.structural_damping",
        "simulation.shape_functions.v", "links.1.material", "links.1.section.profile", "gravity",
        "end_effector.offset"]
WORDS = ["nan", "inf", "-inf", "0", "-0.001", "abc", "[]", "[1, 2]", "[0.1, 0.2, 0.3]", "null", "true",
         "{x: 1}", "", "S355", "hollow_circle", "1e-9"]
VALUES = st.one_of(st.floats(min_value=-10.0, max_value=10.0, allow_nan=False).map(repr),
                   st.integers(min_value=-3, max_value=12).map(str), st.sampled_from(WORDS))
OVERRIDES = st.lists(st.tuples(st.sampled_from(KEYS), VALUES), min_size=1, max_size=3)


@SETTINGS
@given(overrides=OVERRIDES)
def test_random_robot_overrides(overrides):
    args = [a for key, value in overrides for a in ("--set", f"{key}={value}")]
    doc = assert_clean_end(run("simulate", *SHORT, *args, "--json"))
    if doc is not None:
        assert all(math.isfinite(x) for x in finite_numbers(doc)), doc
        assert doc["mass_kg"] > 0 and doc["J_osc_m"] >= 0 and doc["samples"] > 0


# --- random stress CSVs --------------------------------------------------------------------------

CELLS = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                  st.floats(min_value=-1e9, max_value=1e9).map(lambda v: f"{v:.6g}"),
                  st.sampled_from(["", " ", "x", "1,2", "1e400", "-0", "0x10", "nan", "\"3\""]))
HEADERS = st.sampled_from(["t,sigma,tau", "\ufefft,sigma,tau", "tau,t,sigma", "t,sigma", "t,sigma,tau,x",
                           "time,sigma,tau", ""])


@st.composite
def stress_csv(draw):
    header = draw(HEADERS)
    n = draw(st.integers(min_value=0, max_value=30))
    if draw(st.booleans()):      # mostly well-formed: increasing times, bounded stresses
        t = 0.0
        rows = []
        for _ in range(n):
            t += draw(st.floats(min_value=-0.01, max_value=0.5, allow_nan=False))
            rows.append(f"{t!r},{draw(st.floats(-5e8, 5e8)):.6g},{draw(st.floats(-3e8, 3e8)):.6g}")
    else:
        rows = [",".join(draw(st.lists(CELLS, min_size=1, max_size=4))) for _ in range(n)]
    newline = draw(st.sampled_from(["\n", "\r\n"]))
    return newline.join([header, *rows]) + newline


@SETTINGS
@given(text=stress_csv())
def test_random_stress_csv(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("csv") / "s.csv"
    path.write_text(text, encoding="utf-8", newline="")
    doc = assert_clean_end(run("fatigue", path, "--json"))
    if doc is not None:
        for p in doc["points"]:
            assert math.isfinite(p["damage"]) and p["damage"] >= 0, p
            assert p["lifetime_h"] is None or (math.isfinite(p["lifetime_h"]) and p["lifetime_h"] > 0), p
            assert math.isfinite(p["cycles"]) and p["cycles"] >= 0, p
