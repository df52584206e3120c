"""The `flexrobot` command: one entry point, a subcommand per task.

Each subcommand module offers `register(subparsers)`, which adds its parser and sets
`func=run`; heavy imports happen inside `run`, so `flexrobot --help` stays quick.
A user mistake (UserError, or a file that cannot be opened) ends in one line on stderr
and exit code 2, a failing output write in one line and exit code 1, never a traceback
(flexrobot_common.command).
"""

import argparse
import importlib
import sys
from importlib.metadata import PackageNotFoundError, version

import numpy as np

from flexrobot_common.command import EXIT_USAGE, run_command

# Modules holding the subcommands, in the order `--help` lists them.
SUBCOMMAND_MODULES = (
    "flexrobot_sim.cli_sim",          # simulate, modes
    "flexrobot_sim.cli_trajectory",   # trajectory
    "flexrobot_sim.cli_urdf",         # urdf export, urdf import
    "flexrobot_fatigue.cli",          # fatigue
    "flexrobot_sim.study.cli",        # study
    "flexrobot_sim.optimize.cli",     # optimize
    "flexrobot_sim.review.cli",       # review
    "flexrobot_sim.launch",           # launch
    "flexrobot_sim.cli_bridge",       # bridge
)


def package_version() -> str:
    try:
        return version("flexrobot")
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "0+unknown"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flexrobot",
        description="Design lightweight elastic-link robots from representative load cases "
        "and estimate, then track, their fatigue lifetime.",
    )
    parser.add_argument("--version", action="version", version=f"flexrobot {package_version()}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if not module_name.startswith(exc.name or "?"):  # a missing dependency, not an absent subcommand
                raise
            continue
        module.register(subparsers)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return EXIT_USAGE if args.command is None else 0
    _plain_numpy_scalars()
    return run_command(args.func, args)


def _plain_numpy_scalars() -> None:
    """Messages show numpy scalars as 0.45, not np.float64(0.45) (NumPy 2 repr, NEP 51)."""
    np.set_printoptions(legacy="1.25")


if __name__ == "__main__":
    sys.exit(main())
