"""The verdict: do the flights agree with what the model checker certified?

For each variant (one `--vary` combination) the flights are Bernoulli trials with an
unknown success probability p; the plan certifies p* (its `probability`). We report the
empirical rate k/n with its exact Clopper–Pearson 95 % interval, and test H0: p >= p*
against H1: p < p* with the one-sided exact binomial test, p-value P(X <= k | n, p*).
Below alpha = 0.01 the guarantee is refuted by simulation (exit 7). Each variant is
tested at alpha on its own (several variants: a family-wise error up to m * alpha).

The mean number of commands flown (moves and one-step waits) is reported with its 95 %
Student-t interval beside the plan's `expected_moves`, which counts the same commands
until the goal or a crash (the model's absorbing states): so the mean is over the
flights that ended at the goal or in a collision, the colliding move counted (the
controller does not count it as flown).
That comparison is shown (`moves_agree`), not tested.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

from scipy import stats

from verifly.jsondata import JsonObject

ALPHA = 0.01
LEVEL = 0.95


def clopper_pearson(k: int, n: int, level: float = LEVEL) -> tuple[float, float]:
    """The exact two-sided interval for a binomial proportion (k successes of n)."""
    if n <= 0:
        return (0.0, 1.0)
    a = 1.0 - level
    lo = 0.0 if k == 0 else float(stats.beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(stats.beta.ppf(1 - a / 2, k + 1, n - k))
    return (lo, hi)


def shortfall_p_value(k: int, n: int, p: float) -> float:
    """One-sided exact binomial test of H0 p >= `p` (H1: below): P(X <= k | n, p)."""
    if n <= 0:
        return 1.0
    return float(stats.binom.cdf(k, n, min(max(p, 0.0), 1.0)))


def mean_interval(values: Sequence[float], level: float = LEVEL) -> tuple[float, float, float]:
    """(mean, low, high): the Student-t interval of the mean (a point for one value)."""
    n = len(values)
    if n == 0:
        return (math.nan, math.nan, math.nan)
    mean = sum(values) / n
    if n == 1:
        return (mean, mean, mean)
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * sd / math.sqrt(n)
    return (mean, mean - half, mean + half)


@dataclass
class VariantVerdict:
    """One variant's flights against its certificate."""

    variant: str
    params: str
    n: int
    successes: int
    rate: float
    interval: tuple[float, float]
    certified: float | None
    p_value: float | None
    refuted: bool
    mean_moves: float | None
    moves_interval: tuple[float, float] | None
    expected_moves: float | None
    moves_agree: bool | None
    failed_seeds: list[int] = field(default_factory=list)
    outcomes: dict[str, int] = field(default_factory=dict)


def _num(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def judge_variant(rows: Sequence[JsonObject], plan_only: bool = False) -> VariantVerdict:
    """The verdict of one variant's rows (all of one `variant`)."""
    n = len(rows)
    ok = [r for r in rows if r["ok"]]
    k = len(ok)
    probs = [r["probability"] for r in rows if r.get("probability") is not None]
    certified = min(probs) if probs else None  # planning is deterministic: all equal
    expected = next(
        (r["expected_moves"] for r in rows if r.get("expected_moves") is not None), None
    )
    p_value = None if plan_only or certified is None else shortfall_p_value(k, n, certified)
    moves = [
        float(r["moves"])
        + float(r.get("waits") or 0)
        + (1.0 if r["outcome"] == "collision" else 0.0)
        for r in rows
        if r.get("moves") is not None and r["outcome"] in ("goal", "collision", "planned")
    ]
    mean, lo, hi = mean_interval(moves)
    agree = None
    if moves and expected is not None and math.isfinite(expected) and len(moves) > 1:
        agree = lo <= expected <= hi
    outcomes: dict[str, int] = {}
    for r in rows:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    return VariantVerdict(
        variant=rows[0]["variant"] if rows else "-",
        params=rows[0]["params"] if rows else "{}",
        n=n,
        successes=k,
        rate=k / n if n else math.nan,
        interval=clopper_pearson(k, n),
        certified=certified,
        p_value=p_value,
        refuted=p_value is not None and p_value < ALPHA,
        mean_moves=_num(mean) if moves else None,
        moves_interval=(float(lo), float(hi)) if moves else None,
        expected_moves=expected,
        moves_agree=agree,
        failed_seeds=sorted(int(r["seed"]) for r in rows if not r["ok"]),
        outcomes=outcomes,
    )


def judge(rows: Sequence[JsonObject], plan_only: bool = False) -> list[VariantVerdict]:
    """One verdict per variant, in the order the variants first appear."""
    groups: dict[str, list[JsonObject]] = {}
    for r in rows:
        groups.setdefault(r["variant"], []).append(r)
    return [judge_variant(g, plan_only) for g in groups.values()]


def verdict_dict(v: VariantVerdict) -> JsonObject:
    d = asdict(v)
    d["interval"] = list(v.interval)
    d["moves_interval"] = list(v.moves_interval) if v.moves_interval else None
    return d
