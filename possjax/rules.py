"""The rules a config value may be held to: integers, reals, strings, flags and choices, each with its range.

Ground floor (it imports nothing of possjax): the typed configs of the algorithms declare one per field
(`possjax.hyper`), and `possjax.validation` holds every other key of a run config to one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Integer:
    low: int | None = None  # inclusive
    nullable: bool = False
    below: int | None = None  # exclusive upper bound, shown as a power of two

    def describe(self) -> str:
        if self.below is not None:
            return f"an integer in [{self.low}, 2**{self.below.bit_length() - 1})"
        return {None: "an integer", 0: "a non-negative integer", 1: "a positive integer"}.get(
            self.low, f"an integer >= {self.low}") + (" or null" if self.nullable else "")

    def problem(self, value) -> str | None:
        if value is None and self.nullable:
            return None
        if (not isinstance(value, int) or isinstance(value, bool) or (self.low is not None and value < self.low)
                or (self.below is not None and value >= self.below)):
            return self.describe()
        return None


@dataclass(frozen=True)
class Real:
    low: float | None = None
    high: float | None = None
    low_open: bool = False  # True: value > low (not >=)
    high_open: bool = False  # True: value < high (not <=)
    nullable: bool = False  # None allowed (e.g. "null: use lr")

    def describe(self) -> str:
        lo = "" if self.low is None else ("(" if self.low_open else "[") + f"{self.low:g}"
        hi = "" if self.high is None else f"{self.high:g}" + (")" if self.high_open else "]")
        if self.low is not None and self.high is not None:
            text = f"a number in {lo}, {hi}"
        elif self.low is not None:
            text = f"a number {'>' if self.low_open else '>='} {self.low:g}"
        elif self.high is not None:
            text = f"a number {'<' if self.high_open else '<='} {self.high:g}"
        else:
            text = "a finite number"
        return text + (" or null" if self.nullable else "")

    def problem(self, value) -> str | None:
        if value is None:
            return None if self.nullable else self.describe()
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            return self.describe()
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return self.describe()
        if self.high is not None and (value >= self.high if self.high_open else value > self.high):
            return self.describe()
        return None


@dataclass(frozen=True)
class Text:
    nullable: bool = False

    def problem(self, value) -> str | None:
        if value is None and self.nullable:
            return None
        return None if isinstance(value, str) else "a string" + (" or null" if self.nullable else "")


@dataclass(frozen=True)
class Choice:
    """One of a few strings (or values) that pick a code path."""

    values: tuple
    why: str = ""  # shown after the choices, e.g. why an option other algos have is not one
    nullable: bool = False  # None allowed (e.g. "null: the shared activation")

    def problem(self, value) -> str | None:
        if (value is None and self.nullable) or (isinstance(value, str) and value in self.values):
            return None
        return (f"one of {', '.join(map(str, self.values))}" + (" or null" if self.nullable else "")
                + (f" ({self.why})" if self.why else ""))


@dataclass(frozen=True)
class Flag:
    def problem(self, value) -> str | None:
        return None if isinstance(value, bool) else "true or false"


POSITIVE = Integer(1)
COUNT = Integer(0)
RATE = Real(0.0, low_open=True)  # learning rates and widths: > 0
OPTIONAL_RATE = Real(0.0, low_open=True, nullable=True)
FRACTION = Real(0.0, 1.0)  # probabilities and discounts: [0, 1]
