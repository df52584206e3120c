"""The one error type a user mistake raises; the CLI turns it into one line and exit code 2."""


class UserError(Exception):
    """Bad input from the user (file, option, parameter); the message names what is wrong."""
