"""The command line's argument types: each says what is wrong with a bad value
(argparse prints it and exits 2)."""

from __future__ import annotations

import argparse


def int_list(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of integers, got {text!r}") from None
    if not values or any(v < 1 for v in values):
        raise argparse.ArgumentTypeError(f"expected positive integers, got {text!r}")
    return values


def _parsed(text: str, kind: type, expected: str):
    try:
        return kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None


def nonneg_int(text: str) -> int:
    v = _parsed(text, int, "an integer")
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected 0 or more, got {v}")
    return v


def positive_number(text: str) -> float:
    v = _parsed(text, float, "a number")
    if not 0 < v < 3600:  # (NaN fails this too)
        raise argparse.ArgumentTypeError(f"expected a number above 0 and below 3600, got {text!r}")
    return v


def seed_range(text: str) -> list[int]:
    """0-19, or 1,4,7, or a mix: 0-3,9."""
    out: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                a, b = part.split("-", 1)
                lo, hi = int(a), int(b)
                if hi < lo:
                    raise ValueError
                out += list(range(lo, hi + 1))
            elif part:
                out.append(int(part))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seeds like 0-19 or 1,4,7, got {text!r}") from None
    if not out or any(v < 0 for v in out):
        raise argparse.ArgumentTypeError(f"expected non-negative seeds, got {text!r}")
    return out
