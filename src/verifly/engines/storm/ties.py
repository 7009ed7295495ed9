"""Which choices count as of maximal probability: ties that keep a stated promise.

Both Storm routes (`policy` from the PRISM text, `explicit_policy` on the
numpy-built models) compute the lexicographic policy the same way: keep in each state
the choices whose one-step probability is within a tolerance of the best, then the
fewest expected moves among them. The tolerance trades probability for moves:

* With drifts to every side the strictly best policy circles, waiting for a drift to
  carry it on (bundled `wind`: 73 expected moves and a likeliest run that never reaches
  the goal, to gain 1.3e-6). No tie-free rule avoids that: the fewest expected moves of
  any policy, randomised ones included, within 1.2e-6 of Pmax there is above 26.98 (a
  linear program over the occupation measures says so; tests/test_policy_ties.py).
* A relative `tie` of 1e-6 per state flies straight but may lose about `tie` per move:
  3.4e-5 below Pmax on the 50^3 two-wall world, 8.2e-5 on 100^3.

So the policy keeps a promise instead: `pmax - probability <= promise` (the
`pmax_precision` of `verifly plan --json`, default `PMAX_PRECISION`), `probability`
being its own sound value on its induced chain and `pmax` Storm's value or a sound
upper bound. `tie_schedule` gives the tolerances widest first (the relative `tie`,
then absolute ones ten times smaller each, down to the error of the values chosen by);
`attain` takes the first pass that keeps the promise, so among the promise-keeping
tolerances it flies the fewest moves. Only if none does (values too coarse) is the
best pass returned, its shortfall then reported above the promise.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from typing import NotRequired, TypedDict, TypeVar

import numpy as np

PMAX_PRECISION = 2e-6


class TiePass(TypedDict):
    """What one tie pass found; each solver's pass adds its own keys (its models)."""

    probability: float  # the policy's own probability of the goal (sound)
    rmin: float  # its fewest expected moves at the start
    tie: NotRequired[float]  # set by `attain`: the pass's tie
    tie_kind: NotRequired[str]  # "relative" or "absolute"


P = TypeVar("P", bound=TiePass)
TIE_SHRINK = 10.0
OBJECTIVE = (
    "max probability of reaching the goal safely within pmax_precision (choices within "
    "tie of the best one-step probability count as equal: relative at first, absolute "
    "and ten times smaller each pass until pmax - probability <= pmax_precision); then "
    "fewest expected moves"
)


def tie_schedule(
    v: np.ndarray, tie: float, floor: float
) -> Iterator[tuple[str, float, np.ndarray]]:
    """(kind, tie, per-state tolerance) widest first: `tie` relative to v, then absolute.

    `floor` is the error of `v` and of one-step values computed from it: a tolerance
    below it would drop genuinely optimal choices, so the schedule ends there.
    """
    yield "relative", tie, np.maximum(tie, floor) * v
    t = tie / TIE_SHRINK
    while t > floor:
        yield "absolute", t, np.full(v.shape, t)
        t /= TIE_SHRINK
    if tie > floor:
        yield "absolute", floor, np.full(v.shape, floor)


def attain(
    passes: Iterable[tuple[str, float, np.ndarray]],
    one_pass: Callable[[np.ndarray], P],
    pmax: float,
    promise: float,
) -> P:
    """The first pass whose policy keeps `pmax - probability <= promise`.

    `one_pass(tol)` returns at least `probability` (the policy's own, sound) and `rmin`
    (its fewest expected moves at the start). A pass whose Rmin is infinite has lost a
    choice that makes progress (the values are too coarse for its tie): the passes stop
    there. If none keeps the promise, the pass of highest probability is returned.
    """
    best: P | None = None
    for kind, tie, tol in passes:
        got = one_pass(tol)
        if best is not None and not math.isfinite(got["rmin"]):
            break
        got["tie"], got["tie_kind"] = float(tie), kind
        if best is None or got["probability"] > best["probability"]:
            best = got
        if pmax - got["probability"] <= promise:
            return got
    assert best is not None, "tie_schedule yields at least one pass"
    return best
