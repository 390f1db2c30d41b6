"""Exceptions. ``InputError`` is bad input from the user (a configuration key, a file):
the CLI prints its message and exits with status 2, never a traceback."""


class InputError(ValueError):
    """Bad input; the message names the key or file and what is allowed."""
