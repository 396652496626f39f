"""argparse types shared by the command line (`kinorrt.cli`) and the benchmarks' own options
(`kinorrt.bench`): a bad flag value exits 2 with a message that names the flag and the expected
form (argparse adds the flag's name), never a traceback. At the top level so that both may
import it without `kinorrt.bench` reaching up into `kinorrt.cli`."""
from __future__ import annotations

import argparse
import math


def _number(text: str, cast, expected: str, ok):
    try:
        v = cast(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
    if not ok(v):
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
    return v


def positive_int(text: str) -> int:
    return _number(text, int, "a positive integer", lambda v: v >= 1)


def nonnegative_int(text: str) -> int:
    return _number(text, int, "an integer >= 0", lambda v: v >= 0)


def positive_float(text: str) -> float:
    return _number(text, float, "a positive number", lambda v: v > 0 and math.isfinite(v))


def nonnegative_float(text: str) -> float:
    return _number(text, float, "a number >= 0", lambda v: v >= 0 and math.isfinite(v))


def int_list(text: str) -> list[int]:
    """Comma-separated positive integers, e.g. 1000,10000."""
    try:
        return [positive_int(t) for t in csv_list(text)]
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated positive integers, got {text!r}") from None


def float_list(text: str) -> list[float]:
    """Comma-separated positive numbers, e.g. 1,3,10."""
    try:
        return [positive_float(t) for t in csv_list(text)]
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated positive numbers, got {text!r}") from None


def csv_list(text: str) -> list[str]:
    """A non-empty comma-separated list of names."""
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list, got {text!r}")
    return items


def choice_list(choices):
    """Type of a comma-separated list whose items are all in choices."""
    def parse(text: str) -> list[str]:
        items = csv_list(text)
        bad = [t for t in items if t not in choices]
        if bad:
            raise argparse.ArgumentTypeError(f"unknown {bad}; expected a comma-separated list "
                                             f"of {', '.join(choices)}")
        return items
    return parse
