"""Errors a user can cause (bad files, fields, options). The CLI prints them as one line, exit 2."""


class InputError(ValueError):
    """Bad user input: the message names the file, field or value and what was expected.

    Always one line: a newline in a quoted value or a file name is shown as ``\\n``."""

    def __init__(self, message: object = "", *args: object):
        text = str(message)
        if "\n" in text or "\r" in text:
            text = text.replace("\r", "\\r").replace("\n", "\\n")
        super().__init__(text, *args)


class FrameNotKept(InputError):
    """A frame of a growing source (a live cell) asked for after the source dropped it: it keeps
    only its newest frames, so the caller may ask again for a newer one."""
