"""`flexrobot study` bad input: one clear line on stderr, exit code 2, nothing left behind."""

import pytest
import yaml

from flexrobot_sim.cli import main

T = [0.001, 0.002]


def write_study(tmp_path, parameters, **extra):
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump({"study": {"name": "bad", "parameters": parameters, **extra}}))
    return path


def run_cli(argv, capsys):
    code = main(["study", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, err, *fragments):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flexrobot: error: "), err
    for f in fragments:
        assert f in lines[0]


@pytest.mark.parametrize("key, fragment", [
    ("links.1.section.q", "links.1.section.q"),       # not a key of the profile
    ("links.3.section.t", "links.3"),                 # the robot has two links
    ("payload.colour", "payload.colour"),
])
def test_unknown_study_parameter(tmp_path, capsys, key, fragment):
    study = write_study(tmp_path, [{"key": key, "values": T}])
    code, _, err = run_cli([study, "-o", tmp_path / "out"], capsys)
    assert_one_line_error(code, err, "study parameter", fragment)
    assert not (tmp_path / "out" / "study.sqlite").exists()


def test_empty_grid(tmp_path, capsys):
    study = write_study(tmp_path, [{"key": "links.1.section.t", "values": []}])
    code, _, err = run_cli([study, "-o", tmp_path / "out"], capsys)
    assert_one_line_error(code, err, "empty grid", "links.1.section.t")


def test_unwritable_directory(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    code, _, err = run_cli(["-o", blocker / "study"], capsys)
    assert_one_line_error(code, err, "not writable", str(blocker / "study"))


def test_unreachable_scheduler_leaves_no_study(tmp_path, capsys):
    code, _, err = run_cli(["-o", tmp_path / "out", "--scheduler", "tcp://127.0.0.1:9"], capsys)
    assert_one_line_error(code, err, "cannot reach the Dask scheduler", "tcp://127.0.0.1:9")
    assert not (tmp_path / "out" / "study.sqlite").exists()


def test_bad_workers_and_missing_file(tmp_path, capsys):
    code, _, err = run_cli(["-o", tmp_path / "out", "--workers", "0"], capsys)
    assert_one_line_error(code, err, "--workers")
    code, _, err = run_cli([tmp_path / "nope.yaml", "-o", tmp_path / "out"], capsys)
    assert_one_line_error(code, err, "nope.yaml", "not found")
