"""Pareto set of (J_m, J_osc), both minimised, against brute force."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from flexrobot_sim.study.pareto import dominates, pareto_mask, pareto_order


def brute_force(F):
    n = len(F)
    return np.array([not any(all(F[j] <= F[i]) and any(F[j] < F[i]) for j in range(n) if j != i)
                     for i in range(n)], dtype=bool)


@settings(max_examples=150, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 40), st.integers(1, 3)),
              elements=st.integers(-5, 5).map(float)))
def test_pareto_matches_brute_force(F):
    # small integer values force many ties and duplicates
    assert np.array_equal(pareto_mask(F, chunk=7), brute_force(F))


def test_known_front():
    F = np.array([[0, 5], [1, 3], [2, 3], [3, 1], [4, 4], [0, 5], [5, 0.5]])
    assert pareto_mask(F).tolist() == [True, True, False, True, False, True, True]
    assert pareto_order(F).tolist() == [0, 5, 1, 3, 6]
    assert dominates([1, 3], [2, 3]) and not dominates([0, 5], [0, 5])


def test_front_points_are_mutually_non_dominated_on_random_clouds():
    rng = np.random.default_rng(3)
    F = rng.normal(size=(3000, 2))
    mask = pareto_mask(F)
    front = F[mask]
    order = np.argsort(front[:, 0])
    assert np.all(np.diff(front[order, 1]) < 0)      # 2-D front: J_osc falls as J_m rises
    rest = F[~mask]
    dominated = (front[None, :, 0] <= rest[:, None, 0]) & (front[None, :, 1] <= rest[:, None, 1])
    assert np.all(dominated.any(axis=1))
