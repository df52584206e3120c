"""The ROS-free cores of the fatigue node and the lifetime monitor: stress messages are checked
before they touch any damage, and the fatigue node's block-buffered feeding changes no result."""

import numpy as np
import pytest

from flexrobot_common import cdr, topics
from flexrobot_common.errors import UserError
from flexrobot_fatigue.accumulator import DamageAccumulator
from flexrobot_fatigue.material import get_material
from flexrobot_fatigue.nodes.fatigue_node import FatigueAnalysis
from flexrobot_fatigue.nodes.lifetime_monitor import ServiceLife
from flexrobot_fatigue.nodes.stress_input import StressChecker, decode_stress

POINTS = ["link1.root.c1", "link1.root.c2", "link2.root.c1"]
MINER = "elementary"          # damages below the endurance limit too: every sample counts
BATCH = 50


def _history(n, seed=3, t0_ns=10**9):
    rng = np.random.default_rng(seed)
    t_ns = t0_ns + np.arange(n, dtype=np.int64) * 1_000_000
    phase = np.cumsum(rng.normal(0, 0.3, (n, len(POINTS))), axis=0)
    sigma = 2.5e8 * np.sin(phase) + 2e7 * rng.standard_normal((n, len(POINTS)))
    tau = 8e7 * np.cos(1.3 * phase)
    return t_ns, sigma, tau


def _message(t_ns, sigma, tau, names=None, values=None) -> bytes:
    if values is None:
        values = np.stack([sigma, tau], axis=2).reshape(len(t_ns), -1)
    return cdr.encode_trajectory(int(t_ns[0]), names or topics.stress_channels(POINTS), t_ns - t_ns[0],
                                 positions=values)


def _messages(t_ns, sigma, tau):
    return [_message(t_ns[k:k + BATCH], sigma[k:k + BATCH], tau[k:k + BATCH]) for k in range(0, len(t_ns), BATCH)]


def _exact(results) -> dict:
    """Every number of the results, as bytes (bit-for-bit comparison)."""
    return {p: (r.damage_per_plane.tobytes(), r.cycles_per_plane.tobytes(), r.utilisation_per_plane.tobytes(),
                float(r.damage).hex(), float(r.t_task_s).hex(), float(r.lifetime_s).hex(), r.critical_angle_deg)
            for p, r in results.items()}


def _reference(t_ns, sigma, tau) -> dict:
    """The accumulators fed every sample in one chunk."""
    out = {}
    for j, p in enumerate(POINTS):
        acc = DamageAccumulator(get_material("S355"), miner=MINER, name=p)
        acc.feed(t_ns * 1e-9, sigma[:, j], tau[:, j])
        out[p] = acc.result()
    return out


def test_block_feeding_gives_the_results_of_feeding_every_message():
    t_ns, sigma, tau = _history(1500)
    msgs = _messages(t_ns, sigma, tau)
    cores = {block: FatigueAnalysis(material="S355", miner=MINER, feed_block_samples=block) for block in (1, 7, 1000)}
    quiet = FatigueAnalysis(material="S355", miner=MINER)             # no result read before the end
    for k, data in enumerate(msgs):
        for core in [*cores.values(), quiet]:
            assert core.feed_message(data) == BATCH
        if k in (0, 3, 12, 19, 20, 27):                                # mid-run: every accepted sample so far
            n = (k + 1) * BATCH
            want = _exact(_reference(t_ns[:n], sigma[:n], tau[:n]))
            for core in cores.values():
                assert _exact(core.results()) == want
                assert (core.samples, core.messages, core.last_t_ns) == (n, k + 1, int(t_ns[n - 1]))
    final = [_exact(core.results()) for core in [*cores.values(), quiet]]
    assert all(f == final[0] for f in final) and final[0] == _exact(_reference(t_ns, sigma, tau))
    published = {core.fatigue_bytes(core.results()) for core in [*cores.values(), quiet]}
    assert len(published) == 1
    with pytest.raises(UserError, match="feed_block_samples"):
        FatigueAnalysis(material="S355", feed_block_samples=0)


def _bad_messages(t_ns, sigma, tau, last_good_ns):
    """Malformed messages (each after the good ones so far) and what their rejection names."""
    t, s, u = t_ns[:BATCH], sigma[:BATCH], tau[:BATCH]
    values = np.stack([s, u], axis=2).reshape(BATCH, -1)
    nan = values.copy()
    nan[7, 3] = np.nan
    names = topics.stress_channels(POINTS)
    unsorted = t.copy()
    unsorted[[10, 11]] = unsorted[[11, 10]]
    overlap = t - (t[0] - last_good_ns) - 5 * 1_000_000               # starts before the last good sample
    collide = 2 * 10**18 + np.arange(3)                                # distinct ns, equal float seconds
    return [
        (_message(t, None, None, values=nan), "non-finite"),
        (_message(t, None, None, values=values[:, :-1]), "values for 6 channels"),
        (_message(t, s, u, names=names[:-1] + [POINTS[-1] + ".x"]), "unknown stress channel"),
        (_message(t, s, u, names=names[:-2] + names[:2]), "repeats a channel name"),
        (_message(t, s, u, names=topics.stress_channels(POINTS[:-1] + ["link9.tip.c1"])), "do not match"),
        (_message(unsorted, s, u), "not increasing within"),
        (_message(overlap, s, u), "not after the last sample"),
        (_message(t, s, u)[:-9], "undecodable"),
        (cdr.encode_trajectory(int(t[0]), names, [], positions=None), "without samples"),
        (_message(collide, s[:3], u[:3]), "time is not increasing"),
    ]


@pytest.mark.parametrize("block", [1, 1000])
def test_rejected_messages_never_touch_the_damage(block):
    """Rejections happen on arrival, also while accepted samples wait for their block."""
    t_ns, sigma, tau = _history(600)
    good = _messages(t_ns, sigma, tau)
    clean = FatigueAnalysis(material="S355", miner=MINER, feed_block_samples=block)
    core = FatigueAnalysis(material="S355", miner=MINER, feed_block_samples=block)
    for k, data in enumerate(good):
        clean.feed_message(data)
        core.feed_message(data)
        if k in (2, 7):
            later, _, _ = _history(BATCH, t0_ns=int(t_ns[(k + 1) * BATCH]))
            for bad, reason in _bad_messages(later, sigma, tau, int(t_ns[(k + 1) * BATCH - 1])):
                with pytest.raises((ValueError, UserError), match=reason):
                    core.feed_message(bad)
                assert core.samples == (k + 1) * BATCH and core.last_t_ns == clean.last_t_ns
    assert core.runs == 1
    assert _exact(core.results()) == _exact(clean.results()) == _exact(_reference(t_ns, sigma, tau))


def test_a_new_run_starts_with_its_run_info_not_with_a_stamp_going_back():
    t_ns, sigma, tau = _history(1200)
    again, s2, u2 = _history(500, seed=9)                              # the sim restarted at t = 1 s
    core = FatigueAnalysis(material="S355", miner=MINER)
    alone = FatigueAnalysis(material="S355", miner=MINER)
    for data in _messages(t_ns, sigma, tau):
        core.feed_message(data)
    restarted = _messages(again, s2, u2)
    with pytest.raises(ValueError, match="not after the last sample"):   # no run info: rejected
        core.feed_message(restarted[0])
    assert core.runs == 1 and core.samples == 1200
    core.start_run("", POINTS)                                         # the run info of the restart
    for data in restarted:
        core.feed_message(data)
        alone.feed_message(data)
    assert core.runs == 2 and core.samples == 1700
    assert _exact(core.results()) == _exact(alone.results()) == _exact(_reference(again, s2, u2))


def test_checker_orders_columns_by_the_known_points_whatever_the_message_order():
    t_ns, sigma, tau = _history(BATCH)
    order = [2, 0, 1]
    shuffled = _message(t_ns, sigma[:, order], tau[:, order], names=topics.stress_channels([POINTS[i] for i in order]))
    plain = _message(t_ns, sigma, tau)
    checker = StressChecker()
    for data in (plain, shuffled, plain, shuffled):                   # the second time from the cached columns
        batch = checker.check(decode_stress(data))
        assert batch.points == POINTS
        np.testing.assert_array_equal(batch.sigma_pa, sigma)
        np.testing.assert_array_equal(batch.tau_pa, tau)
    checker.set_points(POINTS[::-1])                                  # new point order: no stale columns
    batch = checker.check(decode_stress(shuffled))
    np.testing.assert_array_equal(batch.sigma_pa, sigma[:, ::-1])
    with pytest.raises(ValueError, match="undecodable stress message"):
        decode_stress(plain[:40])


def test_service_life_decodes_once_and_rejects_like_before():
    t_ns, sigma, tau = _history(600)
    life = ServiceLife(material="S355", miner=MINER)
    with pytest.raises(ValueError, match="before any run info"):     # its points come from the run info
        life.feed_message(_messages(t_ns, sigma, tau)[0])
    life.start_run("", POINTS)
    for k, data in enumerate(_messages(t_ns, sigma, tau)):
        life.feed_message(data)
        if k == 4:
            later, _, _ = _history(BATCH, t0_ns=int(t_ns[250]))
            for bad, reason in _bad_messages(later, sigma, tau, int(t_ns[249])):
                with pytest.raises((ValueError, UserError), match=reason):
                    life.feed_message(bad)
    assert life.samples == 600 and life.runs == 1
    ref = _reference(t_ns, sigma, tau)
    for p in POINTS:
        assert _exact({p: life.accs[p].result()}) == _exact({p: ref[p]})
