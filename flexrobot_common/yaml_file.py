"""Reading a user's YAML file (robot, study, materials, node parameters) with one-line errors."""

from pathlib import Path

import yaml

from flexrobot_common.errors import UserError
from flexrobot_common.user_file import read_user_text

# libyaml's C loader and dumper when PyYAML has them (10-20x faster; the same documents): every
# run writes its robot description and QoS profiles as YAML, and a study writes thousands of runs.
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


def parse_yaml(text: str):
    """yaml.safe_load of `text` (raises yaml.YAMLError), with the C loader when available."""
    return yaml.load(text, Loader=_LOADER)  # noqa: S506 - a safe loader


def dump_yaml(data, **options) -> str:
    """yaml.safe_dump of `data` (options as safe_dump's), with the C dumper when available."""
    return yaml.dump(data, Dumper=_DUMPER, **options)


def read_yaml(path, what: str):
    """The parsed content of the YAML file at `path`; a missing, unreadable or malformed file is
    one UserError naming it as '<what> file' (e.g. what='robot')."""
    p = Path(path)
    text = read_user_text(p, what)
    try:
        return parse_yaml(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise UserError(f"{what} file {str(p)!r} is not valid YAML{at}") from None
