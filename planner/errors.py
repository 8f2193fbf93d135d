"""Errors a user can cause (bad files, fields, options). The CLI prints them as one line, exit 2."""


class InputError(ValueError):
    """Bad user input: the message names the file, field or value and what was expected."""
