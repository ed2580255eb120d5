"""Strict parsing of options and input files: one validated type per kind (no science here).

* argparse types (:func:`positive_float`, :func:`nonnegative_float`, :func:`fraction`,
  :func:`whole_number`, :func:`count`, :func:`seed`, :func:`frame_size`, :func:`frame_span`): a value that is
  not of its kind is refused by argparse as ``argument --name: ...`` (exit code 2), so
  the message names the option the user typed. NaN and infinities are refused everywhere.
* JSON files (:func:`load_json`): duplicate keys, NaN/Infinity literals and invalid
  text are refused naming the file; field readers (:func:`json_number`,
  :func:`json_whole_number`, :func:`json_points`, ...) refuse ``true``/``"3"``/``null``
  where a number is due and name the field. Errors are ``ValueError`` (exit code 2).
* CSV files (:func:`read_csv`): an empty or unparsable table names the file.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import pandas as pd

#: Largest seed numpy's generators and the synthetic scenes accept: 2**32 - 1 keeps a seed
#: portable to every generator that takes a 32-bit seed (OpenCV, MT19937).
MAX_SEED = 2**32 - 1


# ------------------------------------------------------------------ argparse types

def _float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def finite_float(text: str) -> float:
    """Any finite number (no NaN or infinity)."""
    return _float(text)


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = _float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def nonnegative_float(text: str) -> float:
    """A finite number >= 0."""
    value = _float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return value


def fraction(text: str) -> float:
    """A fraction strictly between 0 and 1."""
    value = _float(text)
    if not 0 < value < 1:
        raise argparse.ArgumentTypeError(f"expected a fraction strictly between 0 and 1, got {text!r}")
    return value


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def whole_number(text: str) -> int:
    """A whole number >= 1 (a count of frames, tracers, cells, ...)."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return value


def count_or_all(text: str) -> int | str:
    """A whole number >= 1, or ``all`` (``flow --pairs``)."""
    if text.strip().lower() == "all":
        return "all"
    return whole_number(text)


def count(text: str) -> int:
    """A whole number >= 0 (0 meaning none)."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}")
    return value


def seed(text: str) -> int:
    """A random seed: a whole number from 0 to :data:`MAX_SEED`."""
    value = _int(text)
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"expected a seed from 0 to {MAX_SEED}, got {text!r}")
    return value


def frame_size(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` in whole pixels >= 1, e.g. ``720x480``."""
    parts = text.lower().split("x")
    try:
        w, h = (int(v) for v in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected WIDTHxHEIGHT in whole pixels, e.g. 720x480, got {text!r}") from None
    if w < 1 or h < 1:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT of at least 1x1 pixels, got {text!r}")
    return w, h


def frame_span(text: str) -> tuple[int | None, int | None, int]:
    """``START:STOP[:STEP]`` frame numbers (stop exclusive; START or STOP may be left empty):
    START and STOP whole numbers >= 0, STEP >= 1, STOP > START; returns (start, stop, step)."""
    parts = text.split(":")
    if len(parts) not in (2, 3):
        raise argparse.ArgumentTypeError(f"expected START:STOP[:STEP] (whole numbers), got {text!r}")
    try:
        start, stop = (count(p) if p.strip() else None for p in parts[:2])
        step = whole_number(parts[2]) if len(parts) == 3 and parts[2].strip() else 1
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"expected START:STOP[:STEP] (whole numbers >= 0, STEP >= 1), got {text!r}") from None
    if start is not None and stop is not None and stop <= start:
        raise argparse.ArgumentTypeError(f"expected STOP > START in START:STOP[:STEP], got {text!r}")
    return start, stop, step


def whole_numbers(n: int) -> Callable[[str], tuple[int, ...]]:
    """A type for ``n`` comma-separated whole numbers >= 1 (``--grid-cells 12,8``)."""

    def parse(text: str) -> tuple[int, ...]:
        try:
            values = tuple(int(v) for v in text.split(","))
        except ValueError:
            values = ()
        if len(values) != n or min(values) < 1:
            raise argparse.ArgumentTypeError(f"expected {n} comma-separated whole numbers >= 1, got {text!r}")
        return values

    parse.__name__ = f"{n} whole numbers"
    return parse


# ------------------------------------------------------------------ JSON files

def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    seen: dict[str, Any] = {}
    for key, value in pairs:
        if key in seen:
            raise ValueError(f"duplicate key {key!r}")
        seen[key] = value
    return seen


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not a JSON number")


def parse_json(text: str) -> Any:
    """Strict JSON: duplicate keys and NaN/Infinity are errors (``ValueError``)."""
    return json.loads(text, object_pairs_hook=_no_duplicates, parse_constant=_no_constant)


def load_json(path: str | os.PathLike, *, what: str) -> Any:
    """Read a JSON file strictly (see :func:`parse_json`); errors name ``what`` and the file."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{what} {p} does not exist")
    try:
        return parse_json(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise ValueError(f"{what} {p} is not a UTF-8 text file") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{what} {p} is not valid JSON: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"{what} {p}: {exc}") from None


def _kind(value: Any) -> str:
    return "null" if value is None else json.dumps(value) if isinstance(value, (bool, str)) else type(value).__name__


def is_number(value: Any) -> bool:
    """A JSON number: int or float, not bool, finite."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def json_number(value: Any, field: str, *, minimum: float | None = None, maximum: float | None = None,
                strict_minimum: bool = False) -> float:
    """``value`` as a float; ValueError naming ``field`` unless it is a finite JSON number in range."""
    if not is_number(value):
        raise ValueError(f"{field} must be a number, got {_kind(value)}")
    v = float(value)
    if minimum is not None and (v <= minimum if strict_minimum else v < minimum):
        raise ValueError(f"{field} must be {'>' if strict_minimum else '>='} {minimum:g}, got {v:g}")
    if maximum is not None and v > maximum:
        raise ValueError(f"{field} must be <= {maximum:g}, got {v:g}")
    return v


def json_whole_number(value: Any, field: str, *, minimum: int | None = None) -> int:
    """``value`` as an int; refuses bools, strings and fractional numbers (``12.5``) naming ``field``."""
    if not is_number(value) or float(value) != int(value):
        raise ValueError(f"{field} must be a whole number, got {_kind(value) if not is_number(value) else value}")
    v = int(value)
    if minimum is not None and v < minimum:
        raise ValueError(f"{field} must be >= {minimum}, got {v}")
    return v


def json_list(value: Any, field: str, *, length: int | None = None) -> list[Any]:
    """``value`` as a list (optionally of a given length), else ValueError naming ``field``."""
    if not isinstance(value, list):
        raise ValueError(f"{field} must be a list, got {_kind(value)}")
    if length is not None and len(value) != length:
        raise ValueError(f"{field} must hold {length} items, got {len(value)}")
    return value


def json_numbers(value: Any, field: str, *, length: int | None = None) -> tuple[float, ...]:
    """A list of finite numbers."""
    items = json_list(value, field, length=length)
    return tuple(json_number(v, f"{field}[{i}]") for i, v in enumerate(items))


def json_points(value: Any, field: str, *, length: int | None = None) -> tuple[tuple[float, float], ...]:
    """A list of (x, y) pairs of finite numbers."""
    items = json_list(value, field, length=length)
    points = []
    for i, p in enumerate(items):
        x, y = json_numbers(p, f"{field}[{i}]", length=2)
        points.append((x, y))
    return tuple(points)


def json_frame_size(value: Any, field: str = "frame_size") -> tuple[int, int]:
    """``[width, height]`` in whole pixels >= 1 (a fractional size is refused, not truncated)."""
    items = json_list(value, field, length=2)
    return (json_whole_number(items[0], f"{field}[0]", minimum=1),
            json_whole_number(items[1], f"{field}[1]", minimum=1))


def json_object(value: Any, field: str) -> Mapping[str, Any]:
    """A JSON object (dict), else ValueError naming ``field``."""
    if not isinstance(value, dict):
        raise ValueError(f"{field} must be a JSON object, got {_kind(value)}")
    return value


def json_string(value: Any, field: str, *, choices: Sequence[str] | None = None) -> str:
    if not isinstance(value, str):
        raise ValueError(f"{field} must be a string, got {_kind(value)}")
    if choices is not None and value not in choices:
        raise ValueError(f"{field} must be one of {', '.join(choices)}, got {value!r}")
    return value


# ------------------------------------------------------------------ CSV files

def read_csv(path: str | os.PathLike, *, what: str) -> pd.DataFrame:
    """``pandas.read_csv`` whose errors (empty file, bad quoting, not text) name ``what`` and the file."""
    import pandas as pd  # here, not at the top: the CLI starts without pandas

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{what} {p} does not exist")
    try:
        return pd.read_csv(p)
    except pd.errors.EmptyDataError:
        raise ValueError(f"{what} {p} is empty (no header row)") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise ValueError(f"{what} {p} is not a readable CSV table: {' '.join(str(exc).split())}") from None
