"""The `flexrobot` command: one entry point, a subcommand per task.

Each subcommand module offers `register(subparsers)`, which adds its parser and sets
`func=run`.  A command line naming a subcommand imports only that subcommand's module, so
`flexrobot fatigue` does not pay for numba, optuna or Dask; `flexrobot --help` imports them all.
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

# Subcommand -> the module holding it, in the order `--help` lists them.
SUBCOMMANDS = {
    "simulate": "flexrobot_sim.cli_sim",
    "modes": "flexrobot_sim.cli_sim",
    "trajectory": "flexrobot_sim.cli_trajectory",
    "urdf": "flexrobot_sim.cli_urdf",
    "fatigue": "flexrobot_fatigue.cli",
    "study": "flexrobot_sim.study.cli",
    "optimize": "flexrobot_sim.optimize.cli",
    "review": "flexrobot_sim.review.cli",
    "launch": "flexrobot_sim.launch",
    "bridge": "flexrobot_sim.cli_bridge",
}
SUBCOMMAND_MODULES = tuple(dict.fromkeys(SUBCOMMANDS.values()))


def package_version() -> str:
    try:
        return version("flexrobot")
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "0+unknown"


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand, or only of `command`'s module when it names one."""
    modules = (SUBCOMMANDS[command],) if command in SUBCOMMANDS else SUBCOMMAND_MODULES
    parser = argparse.ArgumentParser(
        prog="flexrobot",
        description="Design lightweight elastic-link robots from representative load cases "
        "and estimate, then track, their fatigue lifetime.",
    )
    parser.add_argument("--version", action="version", version=f"flexrobot {package_version()}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_name in modules:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if not module_name.startswith(exc.name or "?"):  # a missing dependency, not an absent subcommand
                raise
            continue
        module.register(subparsers)
    return parser


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv[0] if argv else None)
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
