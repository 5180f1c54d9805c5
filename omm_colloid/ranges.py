"""Integer ranges on the command line: ``"4-29"``, ``"4,9,12"``, ``"3-5,9"``."""
from __future__ import annotations

__all__ = ["parse_range"]


def parse_range(text, lo=None, hi=None):
    """``"3-14"``, ``"5"``, ``"3,5,10-12"`` -> sorted list of distinct ints (ranges inclusive).

    Parameters
    ----------
    text : str
        Comma-separated integers and inclusive ranges ``A-B``.
    lo, hi : int, optional
        Bounds every value must lie within.

    Raises
    ------
    ValueError
        With a one-line message naming the bad part: not integers, an empty item, a range whose
        first value is above its last, or a value outside ``lo..hi``.
    """
    usage = f"not a range of integers: {text!r} (use e.g. 3-14, 5 or 3,5,10-12)"
    out = set()
    for part in (p.strip() for p in str(text).split(",")):
        ab = part.split("-")
        try:
            if len(ab) > 2:
                raise ValueError
            a, b = int(ab[0]), int(ab[-1])
        except ValueError:
            raise ValueError(usage) from None
        if a > b:
            raise ValueError(f"empty range {part!r} (first value above the last)")
        if (lo is not None and a < lo) or (hi is not None and b > hi):
            raise ValueError(f"{part!r} is outside {lo}..{hi}")
        out.update(range(a, b + 1))
    return sorted(out)
