"""One text progress bar for every long loop of the CLI (builds, sweeps, reports)."""

from __future__ import annotations

import sys


class ProgressBar:
    """A progress callback ``(message, fraction)`` drawing one bar on stderr: redrawn in place on a
    terminal, else a line per 10 % step (CI logs stay short). Call `close` (or use as a context)."""

    def __init__(self, label: str, stream=None, width: int = 30):
        self.label, self.stream, self.width = label, stream if stream is not None else sys.stderr, width
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._step, self._drawn = -1, False

    def __call__(self, message: str, fraction: float) -> None:
        fraction = min(max(float(fraction), 0.0), 1.0)
        filled = int(round(fraction * self.width))
        line = f"{self.label} [{'#' * filled}{'-' * (self.width - filled)}] {100 * fraction:5.1f}% {message}"
        if self.tty:
            self.stream.write("\r" + line[:150].ljust(150))
            self._drawn = True
        elif int(fraction * 10) > self._step:
            self._step = int(fraction * 10)
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self._drawn:
            self.stream.write("\n")
            self.stream.flush()
        self._drawn = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
