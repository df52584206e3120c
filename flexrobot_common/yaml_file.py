"""Reading a user's YAML file (robot, study, materials, node parameters) with one-line errors."""

from pathlib import Path

import yaml

from flexrobot_common.errors import UserError
from flexrobot_common.user_file import read_user_text


def read_yaml(path, what: str):
    """The parsed content of the YAML file at `path`; a missing, unreadable or malformed file is
    one UserError naming it as '<what> file' (e.g. what='robot')."""
    p = Path(path)
    text = read_user_text(p, what)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise UserError(f"{what} file {str(p)!r} is not valid YAML{at}") from None
