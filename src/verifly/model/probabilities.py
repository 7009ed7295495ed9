"""Probabilities written exactly, so every command's branches sum to exactly 1.

A float such as `1 - 0.9` is `0.09999999999999998`; written with `repr` it makes a
command whose probabilities sum to `24999999999999999/25000000000000000`, which
PRISM's `-exact` engine and Storm's exact mode refuse. Here a user's probability is read
as the short decimal it was written as (`0.9` is 9/10, `0.3333333333333333` is 1/3),
every split and sum is done in rational arithmetic, and each branch is written as a
decimal when its denominator has only the factors 2 and 5 (`0.025`), else as a
quotient PRISM and Storm both evaluate exactly (`1/3`).
"""

from __future__ import annotations

from collections.abc import Sequence
from fractions import Fraction

_MAX_DENOMINATOR = 10**9


def exact(p: float | int | str | Fraction) -> Fraction:
    """The rational a user meant by `p`: its shortest decimal, or a nearby small quotient."""
    if isinstance(p, Fraction):
        return p
    f = Fraction(repr(float(p))) if not isinstance(p, str) else Fraction(p)
    near = f.limit_denominator(_MAX_DENOMINATOR)
    return near if abs(float(near) - float(f)) <= 1e-15 else f


def prob_text(p: Fraction) -> str:
    """`p` as PRISM text that means exactly `p`: a finite decimal, or `n/d`."""
    if p < 0 or p > 1:
        raise ValueError(f"probability {p} outside [0, 1]")
    d = p.denominator
    twos = fives = 0
    while d % 2 == 0:
        d //= 2
        twos += 1
    while d % 5 == 0:
        d //= 5
        fives += 1
    if d != 1:
        return f"{p.numerator}/{p.denominator}"
    if p.denominator == 1:
        return str(p.numerator)
    digits = max(twos, fives)
    text = f"{p.numerator * 10**digits // p.denominator:0{digits + 1}d}"
    return f"{text[:-digits]}.{text[-digits:]}"


def distribution(weights: Sequence[Fraction]) -> list[Fraction]:
    """`weights` made to sum to exactly 1: the largest absorbs a rounding remainder.

    The remainder is at most what `exact` rounded away (about 1e-15 for inputs that the
    scenario checks sum to 1 within 1e-9); an exact sum is left as it is.
    """
    out = list(weights)
    total = sum(out, Fraction(0))
    if total != 1 and out:
        i = max(range(len(out)), key=lambda j: out[j])
        out[i] += 1 - total
        if out[i] < 0:
            raise ValueError(f"probabilities sum to {float(total)!r}, not 1")
    return out
