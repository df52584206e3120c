"""Reading a user's YAML file (robot, study, materials, node parameters) with one-line errors."""

from pathlib import Path

import yaml

from flexrobot_fatigue.errors import UserError


def read_yaml(path, what: str):
    """The parsed content of the YAML file at `path`; a missing, unreadable or malformed file is
    one UserError naming it as '<what> file' (e.g. what='robot')."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UserError(f"{what} file {str(p)!r} not found") from None
    except IsADirectoryError:
        raise UserError(f"{what} file {str(p)!r} is a directory") from None
    except OSError as exc:
        raise UserError(f"cannot read {what} file {str(p)!r}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise UserError(f"{what} file {str(p)!r} is not UTF-8 text") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise UserError(f"{what} file {str(p)!r} is not valid YAML{at}") from None
