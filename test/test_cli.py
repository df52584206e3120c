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


def test_help_lists_every_subcommand_of_the_table():
    from flexrobot_sim.cli import SUBCOMMANDS

    listed = run("--help").stdout
    assert all(f"    {name}" in listed for name in SUBCOMMANDS), listed


def test_a_subcommand_imports_only_its_own_module():
    # `flexrobot launch` / `fatigue` must not pay for the simulator, optuna or Dask at start-up
    import sys

    heavy = ("optuna", "dask", "flexrobot_sim.simulate", "flexrobot_sim.study.cli")
    code = (f"import sys; from flexrobot_sim import cli; p = cli.build_parser('{{cmd}}'); "
            f"print(sorted(m for m in {heavy!r} if m in sys.modules)); p.parse_args(['{{cmd}}', '--help'])")
    for cmd in ("launch", "fatigue"):
        done = subprocess.run([sys.executable, "-c", code.format(cmd=cmd)], capture_output=True, text=True,
                              timeout=120)
        assert done.returncode == 0, done.stderr
        assert done.stdout.splitlines()[0] == "[]", (cmd, done.stdout)
        assert f"usage: flexrobot {cmd}" in done.stdout
