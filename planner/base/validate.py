"""Argument checks shared by the CLI and the public planner API.

Every check raises `planner.base.errors.InputError` with one line naming the argument (``m0``,
``--m0``, ``start``, a spec field ...), what was expected and what was given, so a bad argument
reads the same from `dnbv` and from Python. Integers are Python or numpy integers (never bool,
never a float such as 19.0) within int64; numbers are finite reals within the given range.
"""

from __future__ import annotations

import json
import math
import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np

from planner.base.errors import InputError

INT64_MAX = 2**63 - 1
INT64_MIN = -(2**63)


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def is_integer(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def integer(value: Any, name: str, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an int in [low, high] (and int64); InputError otherwise."""
    hi = INT64_MAX if high is None else high
    lo = INT64_MIN if low is None else low
    if not is_integer(value) or not lo <= int(value) <= hi:
        if high is None and low is not None and (not is_integer(value) or int(value) < lo):
            expected = f"an integer ≥ {low}"
        else:
            expected = f"an integer in {lo}..{hi}"
        raise InputError(f"{name}: expected {expected}, got {_shown(value)}")
    return int(value)


def number(
    value: Any,
    name: str,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    unit: str = "",
) -> float:
    """``value`` as a finite float in [low, high] ((low, high] with ``low_open``); InputError otherwise."""
    ok = isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
    number_ = float(value) if ok else math.nan
    if not ok or not math.isfinite(number_):
        raise InputError(f"{name}: expected a finite number, got {_shown(value)}")
    if (low is not None and (number_ < low or (low_open and number_ == low))) or (high is not None and number_ > high):
        lo = "" if low is None else f"{'>' if low_open else '≥'} {low:g}{unit}"
        hi = "" if high is None else f"≤ {high:g}{unit}"
        raise InputError(f"{name}: expected a number {' and '.join(p for p in (lo, hi) if p)}, got {_shown(value)}")
    return number_


def index(value: Any, name: str, n: int) -> int:
    """A 0-based index into ``n`` views; the message shows it 1-based, as the CLI does."""
    if not is_integer(value):
        raise InputError(f"{name}: expected an integer view index (0-based) in 0..{n - 1}, got {_shown(value)}")
    if not 0 <= int(value) < n:
        raise InputError(f"{name} view {int(value) + 1}: expected an index in 1..{n}")
    return int(value)


def indices(values: Any, name: str, n: int) -> tuple[int, ...]:
    """A sequence of 0-based view indices (each as `index`)."""
    if isinstance(values, (str, bytes)) or not isinstance(values, (Sequence, np.ndarray)):
        raise InputError(f"{name}: expected a sequence of integer view indices, got {_shown(values)}")
    return tuple(index(v, name, n) for v in values)


def choice(value: Any, name: str, options: Sequence[str]) -> str:
    if not isinstance(value, str) or value not in options:
        raise InputError(f"{name} {_shown(value)}: expected one of {', '.join(options)}")
    return value


def instance(value: Any, name: str, kind: type | tuple[type, ...], what: str) -> Any:
    if not isinstance(value, kind):
        raise InputError(f"{name}: expected {what}, got {type(value).__name__}")
    return value


def array(value: Any, name: str, shape: tuple[int | None, ...], dtype: Any = np.float64) -> np.ndarray:
    """``value`` as an array of ``shape`` (None: any length) and ``dtype``."""
    try:
        out = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{name}: expected an array of shape {shape} of numbers") from None
    if out.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, out.shape, strict=True)):
        raise InputError(f"{name}: expected an array of shape {shape}, got {out.shape}")
    return out


def parse_json(text: str | bytes, where: str, what: str = "valid JSON") -> Any:
    """``json.loads`` with every failure (bad syntax, nesting too deep for the parser) as one
    InputError: "<where>: not <what> (<why>)"."""
    return _parse(json.loads, (json.JSONDecodeError, ValueError, UnicodeDecodeError), text, where, what)


def parse_toml(text: str, where: str, what: str = "valid TOML") -> Any:
    import tomllib

    return _parse(tomllib.loads, (tomllib.TOMLDecodeError,), text, where, what)


def _parse(loads, errors: tuple[type[Exception], ...], text, where: str, what: str) -> Any:
    try:
        return loads(text)
    except RecursionError:
        raise InputError(f"{where}: not {what} (nested too deeply)") from None
    except errors as error:
        raise InputError(f"{where}: not {what} ({error})") from None


def cli_integer(text: str) -> int:
    """argparse ``type=``: an integer within int64 (argparse reports the option on failure)."""
    import argparse

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if not INT64_MIN <= value <= INT64_MAX:
        raise argparse.ArgumentTypeError(f"expected an integer within ±2^63, got {text}")
    return value
