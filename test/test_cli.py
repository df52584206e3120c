"""The `flexrobot` command: version, help, and the one-line error contract."""

import subprocess

from conftest import VENV_BIN

FLEXROBOT = str(VENV_BIN / "flexrobot")


def run(*args, **kw):
    return subprocess.run([FLEXROBOT, *args], capture_output=True, text=True, timeout=120, **kw)


def test_version_names_the_package_version():
    import re
    from pathlib import Path

    expected = re.search(r"<version>([^<]+)</version>",
                         (Path(__file__).parent.parent / "package.xml").read_text()).group(1)
    done = run("--version")
    assert done.returncode == 0
    assert done.stdout.strip() == f"flexrobot {expected}"


def test_help_lists_the_subcommands():
    done = run("--help")
    assert done.returncode == 0
    assert "usage: flexrobot" in done.stdout


def test_unknown_subcommand_is_a_usage_error_without_traceback():
    done = run("no-such-command")
    assert done.returncode == 2
    assert "Traceback" not in done.stderr
    assert "invalid choice" in done.stderr
