"""MCAP replay: real MCAP files written with mcap_ros2 and the full rosbag2-style message definition."""


import numpy as np
import pytest
from helpers import joint_trajectory_definition, write_stress_mcap, write_string_mcap
from mcap_ros2.writer import Writer

from flexrobot_common import topics
from flexrobot_common.errors import UserError
from flexrobot_fatigue.replay import STRESS_TYPE, read_stress_series


def _series(n=1200, p=2, seed=0):
    rng = np.random.default_rng(seed)
    t_ns = np.arange(n, dtype=np.int64) * 1_000_000 + 5_000_000_000      # 1 kHz from t = 5 s
    sigma = np.cumsum(rng.standard_normal((n, p)), axis=0) * 5e6
    tau = np.cumsum(rng.standard_normal((n, p)), axis=0) * 3e6
    return t_ns, sigma, tau


def test_round_trip_of_all_points_and_materials(tmp_path):
    t_ns, sigma, tau = _series()
    path = tmp_path / "run.mcap"
    write_stress_mcap(path, t_ns, sigma, tau, ["link1.root.c1", "link2.root.c3"],
                      materials={"link1.root.c1": "S355", "link2.root.c3": "EN AW-6082 T6"}, extra_topic=True)
    s = read_stress_series(path)
    assert s.point_names == ["link1.root.c1", "link2.root.c3"]
    assert s.point_materials == {"link1.root.c1": "S355", "link2.root.c3": "EN AW-6082 T6"}
    assert s.sigma_pa.shape == (1200, 2) and s.tau_pa.shape == (1200, 2)
    np.testing.assert_array_equal(s.sigma_pa, sigma)   # positions are float64: exact
    np.testing.assert_array_equal(s.tau_pa, tau)
    np.testing.assert_array_equal(s.t_s, t_ns * 1e-9)  # stamp + time_from_start in exact ns
    assert s.messages_read == 24 and not s.truncated


def test_irregular_messages_take_the_generic_decoder(tmp_path):
    t_ns, sigma, tau = _series(n=230, p=1, seed=4)
    path = tmp_path / "irregular.mcap"
    write_stress_mcap(path, t_ns, sigma, tau, ["pt"], batch=40, irregular=True)
    s = read_stress_series(path)
    np.testing.assert_array_equal(s.sigma_pa[:, 0], sigma[:, 0])
    np.testing.assert_array_equal(s.tau_pa[:, 0], tau[:, 0])
    np.testing.assert_array_equal(s.t_s, t_ns * 1e-9)


def test_truncated_file_is_an_error_unless_allowed(tmp_path):
    t_ns, sigma, tau = _series(n=3000, p=1)
    full = tmp_path / "full.mcap"
    write_stress_mcap(full, t_ns, sigma, tau, ["p"], batch=20, chunk_size=2048)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(UserError, match=r"truncated \(or damaged\): \d+ stress messages .*--allow-truncated"):
        read_stress_series(cut)
    s = read_stress_series(cut, allow_truncated=True)
    assert s.truncated
    assert 0 < s.messages_read < 150                      # 3000 samples / 20 per message
    n = s.t_s.size
    assert n == 20 * s.messages_read                       # whole messages only
    np.testing.assert_array_equal(s.sigma_pa[:, 0], sigma[:n, 0])   # the intact part is the start
    assert s.duration_s == pytest.approx((n - 1) * 1e-3)


def test_foreign_mcap_names_the_missing_topic(tmp_path):
    path = tmp_path / "foreign.mcap"
    write_string_mcap(path, data="hello")
    with pytest.raises(UserError, match=r"no /flexrobot/stress topic.*/chatter"):
        read_stress_series(path)


def test_stress_topic_of_another_type_is_rejected(tmp_path):
    path = tmp_path / "wrongtype.mcap"
    write_string_mcap(path, topics.STRESS, "x")
    with pytest.raises(UserError, match="std_msgs/msg/String"):
        read_stress_series(path)


def test_empty_and_non_mcap_files(tmp_path):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(UserError, match="is empty"):
        read_stress_series(empty)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"t,sigma,tau\n0,1,2\n")
    with pytest.raises(UserError, match="not an MCAP file"):
        read_stress_series(junk)
    with pytest.raises(UserError, match="not found"):
        read_stress_series(tmp_path / "missing.mcap")


def test_stress_topic_without_messages(tmp_path):
    path = tmp_path / "nomsg.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.register_msgdef(STRESS_TYPE, joint_trajectory_definition())
        w._writer.register_channel(topic=topics.STRESS, message_encoding="cdr", schema_id=1)
        w.finish()
    with pytest.raises(UserError, match="has no messages"):
        read_stress_series(path)


def test_non_finite_stress_names_channel(tmp_path):
    t_ns, sigma, tau = _series(n=100, p=1)
    tau[40, 0] = np.nan
    path = tmp_path / "nan.mcap"
    write_stress_mcap(path, t_ns, sigma, tau, ["pt"])
    with pytest.raises(UserError, match=r"'pt.tau' is nan"):
        read_stress_series(path)
