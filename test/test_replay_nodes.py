"""Replay that works (issue 17) and the one CRC-checked MCAP reader (issue 18), through the real
commands and nodes on real DDS: the README's replay example gives the damage of `flexrobot
fatigue`, `fatigue_node -p replay_file:=` ends by itself, the player waits for its consumers and
says when nobody listened, and a bit-flipped or truncated file is an error in the player, the
replay reader and the review (or, where allowed, read with a warning and its recorded materials).
"""

import json
import subprocess
import sys

import pytest
from conftest import VENV_BIN
from ros_helpers import NodeProcess, nodes_stopped

from flexrobot_common import topics
from flexrobot_common.errors import UserError

MINER = "elementary"          # the shipped robot's stresses stay below the endurance limit of the original rule


@pytest.fixture(scope="module")
def run_mcap(tmp_path_factory):
    """One task cycle of the shipped robot, written by `flexrobot simulate -o`."""
    out = tmp_path_factory.mktemp("replay") / "run.mcap"
    res = subprocess.run([str(VENV_BIN / "flexrobot"), "simulate", "--cycles", "1", "-o", str(out)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    return out


def messages_in(path) -> int:
    """The number of messages a (complete) MCAP file holds, by the project's reader."""
    from flexrobot_common.mcap_reader import read_mcap

    return len(read_mcap(path).messages)


def cli_fatigue(path, *extra) -> dict:
    """`flexrobot fatigue --json` per point: for a run that marks its task cycles the periodic
    steady state of the last cycle, which the fatigue node publishes too."""
    res = subprocess.run([str(VENV_BIN / "flexrobot"), "fatigue", "--json", "--miner", MINER,
                          *extra, str(path)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    return {p["name"]: p for p in json.loads(res.stdout)["points"]}


def chunk_offsets(path) -> list[tuple[int, int]]:
    """(start, length) of every chunk record, from the file's chunk indexes."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return [(c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes]


def bit_flipped(src, dst):
    """A copy of src with one bit flipped in the middle of its largest chunk's payload."""
    data = bytearray(src.read_bytes())
    start, length = max(chunk_offsets(src), key=lambda c: c[1])
    data[start + length // 2] ^= 0x10
    dst.write_bytes(bytes(data))
    return dst


def cut_in_half(src, dst):
    data = src.read_bytes()
    dst.write_bytes(data[: len(data) // 2])
    return dst


def fatigue_results(msgs: list) -> dict:
    from ros_helpers import fatigue_values

    return fatigue_values(msgs[-1])


def test_readme_replay_example_gives_the_damage_of_flexrobot_fatigue(ros_env, tmp_path, run_mcap):
    """README: `fatigue_node &` then `player_node --ros-args -p bag:=run.mcap -p rate:=0.0`, the
    player's command exactly as written: the player waits for the fatigue node by itself, and
    the node's damage per point equals `flexrobot fatigue` of the same file."""
    from ros_helpers import collect, ros_node, spin_until
    from trajectory_msgs.msg import JointTrajectory

    from flexrobot_common.ros_node import output_qos

    expected = cli_fatigue(run_mcap)
    with ros_node(ros_env) as (node, ex):
        got: list = []
        sub = collect(node, topics.FATIGUE, JointTrajectory, got, output_qos())
        fat = NodeProcess("fatigue_node", {"miner": MINER}, ros_env, tmp_path)
        with nodes_stopped(fat):
            # (the outputs are volatile: this probe must hear the node before the replay starts)
            spin_until(ex, lambda: sub.get_publisher_count() >= 1, 120, "the fatigue node's output")
            player = subprocess.run([str(VENV_BIN / "player_node"), "--ros-args", "-p", f"bag:={run_mcap}",
                                     "-p", "rate:=0.0"], env=ros_env, cwd=tmp_path, capture_output=True,
                                    text=True, timeout=300)
            assert player.returncode == 0, player.stderr
            assert "playing" in player.stderr and f"played {messages_in(run_mcap)} messages" in player.stderr
            assert "nobody received" not in player.stderr
            t_task = max(p["t_task_s"] for p in expected.values())

            def complete():
                return got and abs(max(v["t_task_s"] for v in fatigue_results(got).values()) - t_task) < 1e-9

            spin_until(ex, complete, 120, "the fatigue of the whole replay")
            assert fat.stop() == 0, fat.log
    results = fatigue_results(got)
    assert set(results) == set(expected)
    for name, p in expected.items():
        assert p["damage"] > 0
        assert results[name]["damage"] == pytest.approx(p["damage"], rel=1e-12)
        assert results[name]["cycles"] == p["cycles"]
    assert "listening on /flexrobot/stress" in fat.log
    assert "received 32 stress messages (0 rejected) and 2 run descriptions" in fat.log


def test_fatigue_node_replay_file_prints_the_result_and_exits_0(ros_env, tmp_path, run_mcap):
    expected = cli_fatigue(run_mcap)
    fat = NodeProcess("fatigue_node", {"miner": MINER, "replay_file": str(run_mcap)}, ros_env, tmp_path)
    with nodes_stopped(fat):
        assert fat.wait(120) == 0, fat.log                   # by itself: no signal sent
    final = [line for line in fat.log.splitlines() if "final (replayed 32 stress messages" in line]
    assert len(final) == 1, fat.log
    for name, p in expected.items():
        assert f"{name}: D = {p['damage']:.4g}," in final[0]


def test_player_waits_and_warns_when_nobody_listens(ros_env, tmp_path, run_mcap):
    player = NodeProcess("player_node", {"bag": str(run_mcap), "rate": 0.0, "wait_timeout_s": 1.0},
                         ros_env, tmp_path)
    with nodes_stopped(player):
        assert player.wait(120) == 0, player.log
    assert "no consumer of /flexrobot/stress, /flexrobot/run_info after 1 s" in player.log
    assert f"published all {messages_in(run_mcap)} messages to no subscriber: nobody received them" in player.log


@pytest.mark.parametrize("damage", ["bit_flip", "truncated"])
def test_player_refuses_a_damaged_or_truncated_file(ros_env, tmp_path, run_mcap, damage):
    bad = (bit_flipped if damage == "bit_flip" else cut_in_half)(run_mcap, tmp_path / "bad.mcap")
    player = NodeProcess("player_node", {"bag": str(bad), "rate": 0.0, "wait_timeout_s": 0.0}, ros_env, tmp_path)
    with nodes_stopped(player):
        assert player.wait(120) == 2, player.log
    errors = [line for line in player.log.splitlines() if line.startswith("[ERROR]")]
    assert len(errors) == 1 and str(bad) in errors[0], player.log
    assert ("is damaged" if damage == "bit_flip" else "not a complete MCAP file") in errors[0]
    assert "Traceback" not in player.log and "playing" not in player.log


def test_player_plays_the_intact_part_of_a_truncated_file_when_allowed(ros_env, tmp_path, run_mcap):
    from flexrobot_common.mcap_reader import read_mcap

    cut = cut_in_half(run_mcap, tmp_path / "cut.mcap")
    intact = len(read_mcap(cut, allow_truncated=True).messages)
    assert 0 < intact < messages_in(run_mcap)
    player = NodeProcess("player_node", {"bag": str(cut), "rate": 0.0, "wait_timeout_s": 0.0,
                                         "allow_truncated": True}, ros_env, tmp_path)
    with nodes_stopped(player):
        assert player.wait(120) == 0, player.log
    assert f"is truncated: playing its {intact} intact messages" in player.log
    assert f"played {intact} messages" in player.log


def test_bit_flipped_file_is_an_error_for_every_reader(tmp_path, run_mcap):
    from flexrobot_fatigue.replay import read_stress_series
    from flexrobot_sim.review.reader import read_run

    bad = bit_flipped(run_mcap, tmp_path / "flipped.mcap")
    for read in (read_stress_series, read_run, lambda p: read_stress_series(p, allow_truncated=True)):
        with pytest.raises(UserError, match=r"flipped\.mcap is damaged"):
            read(bad)
    res = subprocess.run([str(VENV_BIN / "flexrobot"), "review", str(bad), "-o", str(tmp_path / "r.rrd")],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 2 and res.stderr.startswith("flexrobot: error:") and "is damaged" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and not (tmp_path / "r.rrd").exists()


def test_review_of_a_truncated_file_keeps_the_recorded_materials_and_says_so(tmp_path, run_mcap, capsys):
    """A file cut short has no metadata records (written at the close): the materials come from
    the run description at its start, and the review says how much it read."""
    from flexrobot_fatigue.replay import read_stress_series
    from flexrobot_sim.review.reader import read_run

    cut = cut_in_half(run_mcap, tmp_path / "cut.mcap")
    full = read_run(run_mcap)
    assert set(full.meta_points.values()) == {"EN AW-6082 T6"}
    capsys.readouterr()
    run = read_run(cut)
    err = capsys.readouterr().err
    assert run.truncated and run.meta_points == full.meta_points
    n = run.stream(topics.STRESS).t_s.size
    assert 0 < n < full.stream(topics.STRESS).t_s.size
    assert f"is truncated; shown up to its last complete record: {n} stress samples" in err
    assert "point materials from its run description" in err
    series = read_stress_series(cut, allow_truncated=True)
    assert series.point_materials == full.meta_points
    with pytest.raises(UserError, match="not a complete MCAP file"):
        read_run(cut, allow_truncated=False)


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))


def test_fatigue_node_refuses_a_truncated_replay_file_naming_what_to_do(ros_env, tmp_path, run_mcap):
    cut = cut_in_half(run_mcap, tmp_path / "cut.mcap")
    fat = NodeProcess("fatigue_node", {"miner": MINER, "replay_file": str(cut)}, ros_env, tmp_path)
    with nodes_stopped(fat):
        assert fat.wait(120) == 2, fat.log
    errors = [line for line in fat.log.splitlines() if line.startswith("[ERROR]")]
    assert len(errors) == 1 and str(cut) in errors[0], fat.log
    # the node has no --allow-truncated option: it points to the command that has one
    assert "`flexrobot fatigue --allow-truncated FILE`" in errors[0] and "pass --allow-truncated" not in errors[0]
    assert "Traceback" not in fat.log
