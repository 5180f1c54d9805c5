"""Numbers a user gives: lists on the command line, integer ranges (``"4-29"``, ``"4,9,12"``,
``"3-5,9"``) and comma-separated numbers (``"30,90,150"``), the one place where such text is
split (each command wraps the ``ValueError`` in its own error line); :func:`number_in`,
the one check of a number and its range (settings, API arguments, repulsion parameters), and
:func:`flag`, the one check of an API's True/False argument."""
from __future__ import annotations

import re

__all__ = ["parse_range", "parse_list", "parse_int", "parse_float", "number_in", "flag",
           "shown_value", "number_tag", "MAX_RANGE_VALUES"]

#: the most values one range gives (``"0-3000000000"`` would fill the memory first)
MAX_RANGE_VALUES = 1_000_000


def _range_text(lo, lo_in, hi, hi_in):
    if hi is None:
        return f"{'at least' if lo_in else 'above'} {lo:g}"
    return f"{'[' if lo_in else '('}{lo:g}, {hi:g}{']' if hi_in else ')'}"


def number_in(v, name, kind=float, lo=None, lo_in=False, hi=None, hi_in=False):
    """``v`` as a ``kind`` (float, or int: an integral float such as 2000.0 too), or
    ValueError in one line naming ``name`` and the value: not a finite number (a bool, a
    string, NaN), or outside the range from ``lo`` to ``hi`` (None: unbounded; ``*_in``: the
    end included). The one number check of the settings, the API and the start."""
    import math
    try:   # (NumPy's bool too: np.True_ had been 1)
        x = math.nan if isinstance(v, (bool, str, bytes)) or _is_numpy_bool(v) else float(v)
    except (TypeError, ValueError):
        x = math.nan
    shown = shown_value(v if isinstance(v, (int, float, str)) or not math.isfinite(x) else x, 80)
    if not math.isfinite(x) or (kind is int and not x.is_integer()):
        raise ValueError(f"{name}: not {'an integer' if kind is int else 'a finite number'}: "
                         f"{shown}")
    if not ((lo is None or (x >= lo if lo_in else x > lo))
            and (hi is None or (x <= hi if hi_in else x < hi))):
        raise ValueError(f"{name}: must {'be' if hi is None else 'lie in'} "
                         f"{_range_text(lo, lo_in, hi, hi_in)}, got {shown}")
    return int(x) if kind is int else x


def flag(v, name):
    """``v`` as a bool, or ValueError in one line naming ``name`` and the value unless it is
    True or False (NumPy's too): "no", None or 1 are no flag."""
    if not (isinstance(v, bool) or _is_numpy_bool(v)):
        raise ValueError(f"{name}: need True or False, got {shown_value(v)}")
    return bool(v)


def shown_value(v, width=60):
    """``repr(v)`` on one line (an array's repr has several), cut at ``width`` characters:
    how an error line shows a value it refuses."""
    return " ".join(repr(v).split())[:width]


def _is_numpy_bool(v):
    """``v`` is a NumPy bool (``np.True_``; this module does not import NumPy)."""
    return type(v).__module__ == "numpy" and type(v).__name__ in ("bool", "bool_")


def parse_int(text):
    """``text`` (spaces around it ignored) as an int where it is a plain decimal integer:
    ASCII digits after an optional minus; else ValueError (one line). Python's ``int`` also
    reads ``3_0`` as 30, ``+3`` and non-ASCII digits, which no option means."""
    s = str(text).strip()
    if not re.fullmatch(r"-?[0-9]+", s):
        raise ValueError(f"not an integer: {text!r}")
    return int(s)


def parse_float(text):
    """``text`` as a float, as Python's ``float`` reads it, but without its ``_`` between
    digits (``1_0`` read as 10, which no option means); else ValueError (one line). NaN and
    infinities pass: the range checks refuse them with the option's name."""
    if "_" in str(text) or isinstance(text, bool):   # (a config's shake = true had been 1.0)
        raise ValueError(f"not a number: {text!r}")
    return float(text)


def parse_list(text, kind=parse_float, what="a number"):
    """``"30,90,150"`` -> ``[30.0, 90.0, 150.0]``: comma-separated items, in the order given.

    Parameters
    ----------
    text : str
        The list; spaces around the items are ignored.
    kind : callable
        Converts one item (:func:`parse_float`, :func:`parse_int`); it raises ``ValueError``
        on a bad item.
    what : str
        The item's description in the error message (``"a number"``, ``"an integer"``).

    Raises
    ------
    ValueError
        With a one-line message naming the bad part: an empty list, an empty item
        (``"90,,90"``), or an item ``kind`` refuses.
    """
    parts = [x.strip() for x in str(text).split(",")]
    if not any(parts):
        raise ValueError(f"an empty list: {text!r}")
    if not all(parts):
        raise ValueError(f"an empty item in {text!r}")
    out = []
    for x in parts:
        try:
            out.append(kind(x))
        except ValueError:
            raise ValueError(f"{x!r} is not {what} (in {text!r}, a comma-separated list)") from None
    return out


def parse_range(text, lo=None, hi=None):
    """``"3-14"``, ``"5"``, ``"3,5,10-12"`` -> sorted list of distinct ints (ranges inclusive).

    Parameters
    ----------
    text : str
        Comma-separated integers and inclusive ranges ``A-B`` (plain digits: :func:`parse_int`).
    lo, hi : int, optional
        Bounds every value must lie within.

    Raises
    ------
    ValueError
        With a one-line message naming the bad part: not integers, an empty item, a range whose
        first value is above its last, a value outside ``lo..hi``, or more than
        :data:`MAX_RANGE_VALUES` values.
    """
    usage = f"not a range of integers: {text!r} (use e.g. 3-14, 5 or 3,5,10-12)"
    out = set()
    for part in (p.strip() for p in str(text).split(",")):
        ab = part.split("-")
        try:
            if len(ab) > 2:
                raise ValueError
            a, b = parse_int(ab[0]), parse_int(ab[-1])
        except ValueError:
            raise ValueError(usage) from None
        if a > b:
            raise ValueError(f"empty range {part!r} (first value above the last)")
        if (lo is not None and a < lo) or (hi is not None and b > hi):
            raise ValueError(f"{part!r} is outside {lo}..{hi}")
        if b - a + 1 + len(out) > MAX_RANGE_VALUES:
            raise ValueError(f"{part!r}: more than {MAX_RANGE_VALUES} values in {text!r}")
        out.update(range(a, b + 1))
    return sorted(out)


def number_tag(x):
    """``x`` in a file or folder name: ``%g`` where that is exact (90, 37.5: the names of
    earlier runs), else the shortest exact form (``repr``), so that two different numbers
    never share a name (``%g`` gives 90 for 90.000001)."""
    s = f"{float(x):g}"
    return s if float(s) == float(x) else repr(float(x))
