"""The one reader of users' files refuses devices, pipes, directories and oversized files at once."""

import os
import subprocess
import sys
import threading

import pytest

from flexrobot_common.errors import UserError
from flexrobot_common.paths import user_data_dir
from flexrobot_common.user_file import read_user_text
from flexrobot_common.yaml_file import read_yaml


def test_endless_device_is_refused_without_reading():
    with pytest.raises(UserError, match="not a regular file"):
        read_yaml("/dev/zero", "robot")


def test_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "robot.yaml"
    os.mkfifo(fifo)
    done = []
    # opening a FIFO for reading with no writer would block forever: the check must come first
    worker = threading.Thread(target=lambda: done.append(pytest.raises(UserError, read_yaml, fifo, "robot")))
    worker.start()
    worker.join(5.0)
    assert done, "reading a FIFO blocked"


def test_size_cap_and_encoding(tmp_path):
    big = tmp_path / "big.yaml"
    big.write_bytes(b"a: 1\n" * 1000)
    with pytest.raises(UserError, match="more than"):
        read_user_text(big, "study", max_bytes=100)
    assert read_user_text(big, "study", max_bytes=5000).startswith("a: 1")
    latin = tmp_path / "latin.yaml"
    latin.write_bytes("name: M\xfcller\n".encode("latin-1"))
    with pytest.raises(UserError, match="not UTF-8"):
        read_yaml(latin, "robot")
    with pytest.raises(UserError, match="is a directory"):
        read_yaml(tmp_path, "robot")
    with pytest.raises(UserError, match="not found"):
        read_yaml(tmp_path / "missing.yaml", "robot")


def test_user_data_dir_follows_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("FLEXROBOT_DATA_DIR", str(tmp_path / "data"))
    assert user_data_dir() == tmp_path / "data" and (tmp_path / "data").is_dir()
    monkeypatch.delenv("FLEXROBOT_DATA_DIR")
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert user_data_dir() == tmp_path / "xdg" / "flexrobot"


def test_cli_robot_from_dev_zero_is_one_line():
    proc = subprocess.run([sys.executable, "-m", "flexrobot_sim.cli", "simulate", "--robot", "/dev/zero"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "flexrobot: error: robot file '/dev/zero' is not a regular file (a device, pipe or socket)"]
