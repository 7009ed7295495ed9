"""Blocked regions as few boxes as possible, and range conditions as short as possible.

The lean encoding guards every move with "the target point is not blocked", written
as a disjunction over boxes of grid indices. Fewer and simpler boxes mean shorter
guards, so before writing them we coalesce World's per-object ranges: drop boxes
inside others and merge pairs whose union is itself a box. The union of the result
is exactly the union of the input (no point gained or lost), which the tests check
against `World.blocked`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from verifly.triples import index3
from verifly.world import Index3


@dataclass(frozen=True)
class IndexBox:
    """An inclusive box of grid indices."""

    lo: Index3
    hi: Index3

    def contains(self, other: IndexBox) -> bool:
        return all(
            a <= c and d <= b
            for a, b, c, d in zip(self.lo, self.hi, other.lo, other.hi, strict=True)
        )

    def union_if_box(self, other: IndexBox) -> IndexBox | None:
        """The union when it is itself a box: equal on two axes, touching or overlapping on one."""
        differ = [k for k in range(3) if (self.lo[k], self.hi[k]) != (other.lo[k], other.hi[k])]
        if len(differ) > 1:
            return None
        if not differ:
            return self
        k = differ[0]
        if self.lo[k] > other.hi[k] + 1 or other.lo[k] > self.hi[k] + 1:
            return None
        lo = list(self.lo)
        hi = list(self.hi)
        lo[k] = min(self.lo[k], other.lo[k])
        hi[k] = max(self.hi[k], other.hi[k])
        return IndexBox(index3(lo), index3(hi))

    def points(self) -> Iterable[Index3]:
        for x in range(self.lo[0], self.hi[0] + 1):
            for y in range(self.lo[1], self.hi[1] + 1):
                for z in range(self.lo[2], self.hi[2] + 1):
                    yield (x, y, z)


def coalesce(boxes: Iterable[IndexBox]) -> list[IndexBox]:
    """Fewer boxes with the same union; deterministic (sorted) for reproducible models."""
    work = sorted(set(boxes), key=lambda b: (b.lo, b.hi))
    changed = True
    while changed:
        changed = False
        work = [b for b in work if not any(o != b and o.contains(b) for o in work)]
        for i in range(len(work)):
            for j in range(i + 1, len(work)):
                merged = work[i].union_if_box(work[j])
                if merged is not None:
                    work = [b for n, b in enumerate(work) if n not in (i, j)] + [merged]
                    work.sort(key=lambda b: (b.lo, b.hi))
                    changed = True
                    break
            if changed:
                break
    return work


def range_condition(var: str, lo: int, hi: int, domain: tuple[int, int]) -> str | None:
    """`lo <= var <= hi` without the bounds the variable's domain already implies.

    Returns None when the condition always holds on the domain, and "false" when never.
    """
    d_lo, d_hi = domain
    lo, hi = max(lo, d_lo), min(hi, d_hi)
    if lo > hi:
        return "false"
    if lo == hi:
        return f"{var}={lo}"
    parts = []
    if lo > d_lo:
        parts.append(f"{var}>={lo}")
    if hi < d_hi:
        parts.append(f"{var}<={hi}")
    return "&".join(parts) if parts else None


def box_condition(
    names: Sequence[str],
    box: IndexBox,
    domains: Sequence[tuple[int, int]],
    shift: Sequence[int] = (0, 0, 0),
) -> str:
    """Condition that point `(vars) + shift` lies in `box`, for vars within `domains`."""
    parts = []
    for var, lo, hi, dom, s in zip(names, box.lo, box.hi, domains, shift, strict=True):
        cond = range_condition(var, lo - s, hi - s, dom)
        if cond == "false":
            return "false"
        if cond is not None:
            parts.append(cond)
    return "(" + " & ".join(parts) + ")" if parts else "true"
