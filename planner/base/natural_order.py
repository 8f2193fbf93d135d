"""One sort order for names a person reads: digit runs compared as numbers ("scene2" before
"scene10", "frame_9" before "frame_10")."""

from __future__ import annotations

import re


def natural_key(name: str) -> list[tuple[int, int, str]]:
    """Sort key of ``name``: its digit runs as numbers, the rest as text (never compares an int
    with a str, so any two names order)."""
    return [(0, int(part), "") if part.isdigit() else (1, 0, part) for part in re.split(r"(\d+)", name)]
