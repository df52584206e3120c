"""The one error type a user mistake raises; the CLI turns it into one line and exit code 2.
Warnings (FlexrobotWarning via `warn`) print as one line `flexrobot: warning: ...` each."""

import warnings


class UserError(Exception):
    """Bad input from the user (file, option, parameter); the message names what is wrong."""


def choice_index(value, choices: tuple[str, ...], what: str) -> int:
    """The position of `value` in `choices` (e.g. a method's code for the compiled kernels);
    otherwise UserError "unknown <what> 'value' (choose from a, b, ...)"."""
    try:
        return choices.index(value)
    except ValueError:
        raise UserError(f"unknown {what} {value!r} (choose from {', '.join(choices)})") from None


class FlexrobotWarning(UserWarning):
    """A doubtful but accepted input or result (e.g. motors saturated for much of the task)."""


def warn(message: str) -> None:
    """Report a FlexrobotWarning; on stderr it reads as one line `flexrobot: warning: ...`."""
    warnings.warn(message, FlexrobotWarning, stacklevel=2)


_plain_format = warnings.formatwarning


def _format_warning(message, category, filename, lineno, line=None):
    # ours are messages to the user, not to a developer: no file, line or source echo
    if issubclass(category, FlexrobotWarning):
        return f"flexrobot: warning: {message}\n"
    return _plain_format(message, category, filename, lineno, line)


warnings.formatwarning = _format_warning
