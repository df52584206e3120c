"""Streaming damage accumulator: any chunk split equals the batch result; exact JSON state round trip."""

import json
import math

import numpy as np
import pytest
import rainflow
from hypothesis import given, settings
from hypothesis import strategies as st

from flexrobot_common.errors import UserError
from flexrobot_fatigue import accumulator
from flexrobot_fatigue.accumulator import DamageAccumulator, analyse_point
from flexrobot_fatigue.material import get_material
from flexrobot_fatigue.miner import miner_damage

S355 = get_material("S355")
ANGLES = np.arange(0.0, 180.0, 6.0)


def _history(seed, n, plateaus=False):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, n))
    sigma = 280e6 * np.sin(np.cumsum(rng.normal(0, 0.3, n))) + 30e6 * rng.standard_normal(n)
    tau = 110e6 * np.sin(np.cumsum(rng.normal(0, 0.4, n)))
    if plateaus:   # repeated samples exercise plateau reversals across chunk boundaries
        sigma = np.round(sigma / 40e6) * 40e6
        tau = np.round(tau / 40e6) * 40e6
    return t, sigma, tau


def _roundtrip(acc):
    return DamageAccumulator.from_state(json.loads(json.dumps(acc.to_state(), allow_nan=False)))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 1500), plateaus=st.booleans(),
       cuts=st.lists(st.floats(0.0, 1.0), max_size=12), haigh=st.sampled_from(["fkm", "goodman"]),
       miner=st.sampled_from(["original", "elementary", "haibach"]), persist=st.booleans())
def test_any_split_equals_batch(seed, n, plateaus, cuts, haigh, miner, persist):
    t, sigma, tau = _history(seed, n, plateaus)
    batch = analyse_point(t, sigma, tau, S355, angles_deg=ANGLES, haigh=haigh, miner=miner)
    acc = DamageAccumulator(S355, angles_deg=ANGLES, haigh=haigh, miner=miner)
    bounds = sorted({0, n, *(int(c * n) for c in cuts)})
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        acc.feed(t[a:b], sigma[a:b], tau[a:b])
        if persist:
            acc = _roundtrip(acc)      # the lifetime monitor restarts from a persisted state
    r = acc.result()
    np.testing.assert_allclose(r.damage_per_plane, batch.damage_per_plane, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(r.cycles_per_plane, batch.cycles_per_plane)
    assert r.damage == pytest.approx(batch.damage, rel=1e-12, abs=0)
    assert r.critical_angle_deg == batch.critical_angle_deg
    assert r.t_task_s == t[-1] - t[0]


def test_result_leaves_state_unchanged_and_counts_residue_as_half_cycles():
    t, sigma, tau = _history(3, 600)
    acc = DamageAccumulator(S355, angles_deg=[30.0])
    acc.feed(t[:300], sigma[:300], tau[:300])
    before = acc.to_state()
    first = acc.result()
    assert acc.to_state() == before
    assert acc.result().damage_per_plane[0] == first.damage_per_plane[0]
    acc.feed(t[300:], sigma[300:], tau[300:])
    x = -sigma * math.sin(math.radians(60.0)) / 2 + tau * math.cos(math.radians(60.0))
    c = np.array([(rg, m, n) for rg, m, n, _, _ in rainflow.extract_cycles(x)])
    r = acc.result()
    assert r.cycles == c[:, 2].sum()
    assert r.damage == pytest.approx(miner_damage(2 * c[:, 1], c[:, 0], c[:, 2], S355), rel=1e-12)


def test_state_is_exact_standard_json():
    t, sigma, tau = _history(5, 900)
    sigma = sigma + 600e6            # Goodman: mean beyond R_m gives infinite damage on some planes
    acc = DamageAccumulator(S355, angles_deg=ANGLES, haigh="goodman", name="link1.root.c1")
    acc.feed(t, sigma, tau)
    text = json.dumps(acc.to_state(), allow_nan=False)      # standard JSON even with inf inside
    back = DamageAccumulator.from_state(json.loads(text))
    assert back.to_state() == acc.to_state()
    a, b = acc.result(), back.result()
    assert math.isinf(a.damage)
    np.testing.assert_array_equal(a.damage_per_plane, b.damage_per_plane)
    assert back.name == "link1.root.c1" and back.material == S355 and back.t_task_s == acc.t_task_s


def test_memory_is_bounded_by_the_residue_not_the_samples():
    acc = DamageAccumulator(S355, angles_deg=ANGLES)
    rng = np.random.default_rng(11)
    t0, sizes = 0.0, []
    for _ in range(60):
        n = 5000
        t = t0 + np.arange(1, n + 1) * 1e-3
        t0 = t[-1]
        acc.feed(t, 200e6 * rng.uniform(-1, 1, n), 80e6 * rng.uniform(-1, 1, n))
        sizes.append(acc.memory_bytes)
    assert acc.n_samples == 300_000
    assert sizes[-1] == sizes[0]                         # bounded signal: the residue stays short
    assert acc.residue_length < 100


def test_long_residue_grows_the_stacks():
    # a converging spiral never closes a cycle: every reversal stays in the residue
    n = 5001
    k = np.arange(n)
    x = (-1.0) ** k * (1e9 - k * 1e5)
    t = k * 1e-3
    acc = DamageAccumulator(S355, angles_deg=[45.0], miner="elementary")
    for a in range(0, n, 700):
        acc.feed(t[a:a + 700], -2 * x[a:a + 700], np.zeros(len(x[a:a + 700])))
    assert acc.residue_length == n
    c = np.array([(rg, m, c) for rg, m, c, _, _ in rainflow.extract_cycles(x)])
    r = acc.result()
    assert r.cycles == pytest.approx(c[:, 2].sum()) and r.cycles == (n - 1) / 2
    assert r.damage == pytest.approx(miner_damage(2 * c[:, 1], c[:, 0], c[:, 2], S355, miner="elementary"),
                                     rel=1e-12)


def test_feed_errors():
    acc = DamageAccumulator(S355)
    acc.feed([0.0, 1.0], [0.0, 1e8], [0.0, 0.0])
    with pytest.raises(UserError, match="not after the previous sample"):
        acc.feed([1.0, 2.0], [0.0, 1e8], [0.0, 0.0])
    with pytest.raises(UserError, match="non-finite"):
        acc.feed([2.0], [np.nan], [0.0])
    with pytest.raises(UserError, match="unknown Haigh method"):
        DamageAccumulator(S355, haigh="smith")
    with pytest.raises(UserError, match="lacks key 'damage'"):
        state = acc.to_state()
        del state["damage"]
        DamageAccumulator.from_state(state)
    with pytest.raises(UserError, match="version"):
        DamageAccumulator.from_state({"version": 99})


def test_threaded_feed_is_the_single_thread_feed(monkeypatch):
    """A chunk of many plane-samples runs its planes in threads (accumulator._feed_threads, here 3
    uneven plane ranges); the result is that of the same history fed in small chunks in this
    thread, bit for bit, also when the stacks grow inside the chunk (a converging spiral keeps every
    reversal in the residue)."""
    monkeypatch.setattr(accumulator.numba_config, "NUMBA_NUM_THREADS", 3)
    ran = []
    monkeypatch.setattr(accumulator, "_feed_threads",
                        lambda *a, _run=accumulator._feed_threads: (ran.append(a[2]), _run(*a)))
    k = np.arange(6001)
    spiral = (-1.0) ** k * (1e9 - k * 1e5)
    rng = np.random.default_rng(5)
    for sigma in (200e6 * rng.uniform(-1, 1, k.size), spiral):
        tau = 0.3 * sigma[::-1].copy()
        t = k * 1e-3
        angles = np.arange(0.0, 180.0, 2.5)                    # 72 planes: 6001 x 72 >= _PARALLEL_MIN
        assert k.size * angles.size >= accumulator._PARALLEL_MIN > 500 * angles.size
        whole = DamageAccumulator(S355, angles_deg=angles, miner="elementary")
        whole.feed(t, sigma, tau)
        assert ran and ran[-1] == angles.size                  # the threads ran
        ran.clear()
        parts = DamageAccumulator(S355, angles_deg=angles, miner="elementary")
        for a in range(0, k.size, 500):
            parts.feed(t[a:a + 500], sigma[a:a + 500], tau[a:a + 500])
        assert not ran                                         # small chunks: this thread
        assert whole.to_state() == parts.to_state()
        np.testing.assert_array_equal(whole.result().damage_per_plane, parts.result().damage_per_plane)


def test_one_thread_when_numba_num_threads_is_1(monkeypatch):
    """The study's pool workers run with NUMBA_NUM_THREADS=1 (the pool is the parallelism): then a
    large chunk stays in the calling thread."""
    monkeypatch.setattr(accumulator.numba_config, "NUMBA_NUM_THREADS", 1)
    ran = []
    monkeypatch.setattr(accumulator, "_feed_threads", lambda *a: ran.append(a))
    n = 10_000
    acc = DamageAccumulator(S355, angles_deg=ANGLES)
    assert n * ANGLES.size >= accumulator._PARALLEL_MIN
    acc.feed(np.arange(n) * 1e-3, 1e8 * np.sin(np.arange(n) * 0.1), np.zeros(n))
    assert ran == [] and acc.n_samples == n and acc.result().cycles > 0
