"""Rainflow counting against ASTM E1049-85 and the `rainflow` package (3.2.0)."""

from collections import defaultdict

import numpy as np
import pytest
import rainflow
from hypothesis import given, settings
from hypothesis import strategies as st

from flexrobot_fatigue.rainflow import count_reversals, extract_cycles, rainflow_matrix, reversals

ASTM_HISTORY = [-2, 1, -3, 5, -1, 3, -4, 4, -2]
# ASTM E1049-85, rainflow counting example history and its published cycle counts per range (units)
ASTM_TABLE = {10: 0.0, 9: 0.5, 8: 1.0, 7: 0.0, 6: 0.5, 5: 0.0, 4: 1.5, 3: 0.5, 2: 0.0, 1: 0.0}


def test_astm_e1049_example_cycle_table():
    c = extract_cycles(ASTM_HISTORY)
    counts = defaultdict(float)
    for r, n in zip(c.range, c.count, strict=True):
        counts[float(r)] += float(n)
    for rng, expected in ASTM_TABLE.items():
        assert counts.get(float(rng), 0.0) == expected, rng
    assert set(counts) <= {float(r) for r in ASTM_TABLE}
    assert c.total == sum(ASTM_TABLE.values())


def test_astm_example_means_and_residue():
    c = extract_cycles(ASTM_HISTORY)
    # the one full cycle is E-F (-1 -> 3); the residue D-G-H-I (5, -4, 4, -2) ends as half cycles
    full = [(float(m), float(r)) for m, r, n in zip(c.mean, c.range, c.count, strict=True) if n == 1.0]
    assert full == [(1.0, 4.0)]
    assert list(c.start[-3:]) == [5, -4, 4] and list(c.end[-3:]) == [-4, 4, -2]


def test_reversals_of_astm_history_and_plateaus():
    idx, vals = reversals(ASTM_HISTORY)
    assert list(vals) == ASTM_HISTORY and list(idx) == list(range(9))
    idx, vals = reversals([0.0, 1.0, 1.0, 1.0, 0.5, 0.7, 0.7, 2.0])
    assert list(vals) == [0.0, 1.0, 0.5, 2.0]
    assert list(idx) == [0, 3, 4, 7]      # a plateau's reversal is its last sample


@pytest.mark.parametrize("series", [[], [3.0], [2.0, 2.0], [1.0, 1.0, 1.0, 1.0]])
def test_fewer_than_two_distinct_values_give_no_cycles(series):
    c = extract_cycles(series)
    assert len(c) == 0 and c.total == 0.0


@pytest.mark.parametrize("series", [[1.0, 4.0], [0.0, 1.0, 2.0, 2.0, 5.0], [9.0, 7.0, 7.0, -3.0]])
def test_monotonic_series_is_one_half_cycle(series):
    c = extract_cycles(series)
    assert list(c.count) == [0.5]
    assert c.range[0] == abs(series[-1] - series[0])
    assert c.mean[0] == 0.5 * (series[0] + series[-1])


def _reference(x):
    return [(r, m, n) for r, m, n, _, _ in rainflow.extract_cycles(x)]


@settings(max_examples=150, deadline=None)
@given(st.lists(st.integers(-6, 6), min_size=3, max_size=80))
def test_identical_to_rainflow_package_with_plateaus_and_ties(values):
    x = np.array(values, dtype=float)
    if np.all(x == x[0]):
        return  # the package counts a zero-range half cycle for a constant series; we count none
    c = extract_cycles(x)
    assert list(zip(c.range, c.mean, c.count, strict=True)) == _reference(x)


def test_identical_to_rainflow_package_on_random_walks():
    rng = np.random.default_rng(42)
    for n in (3, 10, 1000, 20000):
        x = np.cumsum(rng.standard_normal(n)) * 1e6
        c = extract_cycles(x)
        ref = np.array(_reference(x))
        np.testing.assert_array_equal(c.range, ref[:, 0])   # bit-identical values, same order
        np.testing.assert_array_equal(c.mean, ref[:, 1])
        np.testing.assert_array_equal(c.count, ref[:, 2])


def test_count_reversals_equals_extract_on_reversals():
    rng = np.random.default_rng(1)
    x = rng.standard_normal(500)
    _, vals = reversals(x)
    a, b = extract_cycles(x), count_reversals(vals)
    np.testing.assert_array_equal(a.range, b.range)
    np.testing.assert_array_equal(a.count, b.count)


def test_rainflow_matrix_keeps_all_counts():
    rng = np.random.default_rng(2)
    c = extract_cycles(np.cumsum(rng.standard_normal(3000)))
    mat = rainflow_matrix(c, n_mean=8, n_amplitude=6)
    assert mat.counts.shape == (8, 6)
    assert mat.counts.sum() == pytest.approx(c.total)
    assert mat.amplitude_edges[0] == 0.0 and mat.amplitude_edges[-1] == pytest.approx(c.amplitude.max())
    assert rainflow_matrix(extract_cycles([1.0, 1.0])).counts.sum() == 0.0


def test_non_finite_series_is_rejected():
    with pytest.raises(ValueError, match="NaN or inf"):
        extract_cycles([0.0, np.nan, 1.0])
