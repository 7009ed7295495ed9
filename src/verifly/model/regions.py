"""Blocked regions as few boxes as possible, and range conditions as short as possible.

The lean encoding guards every move with "the target point is not blocked", written
as a disjunction over boxes of grid indices. Fewer and simpler boxes mean shorter
guards, so before writing them we coalesce World's per-object ranges: drop boxes
inside others and merge pairs whose union is itself a box. The union of the result
is exactly the union of the input (no point gained or lost), which the tests check
against `World.blocked`. `mask_boxes` does the same for a mask with no boxes behind it
(a mesh's or a point cloud's, from `verifly.meshes`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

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


def mask_boxes(mask: np.ndarray) -> list[IndexBox]:
    """Disjoint inclusive index boxes whose union is exactly the True points of a 3-D mask.

    Greedy and vectorised: maximal runs along z; runs of equal z extent on consecutive y
    (same x) merged; then those slabs of equal y and z extent on consecutive x merged. A
    block-shaped building is one box. Sorted by (lo, hi), so the model text is
    reproducible.
    """
    m = np.asarray(mask, dtype=bool)
    if m.ndim != 3:
        raise ValueError(f"mask_boxes needs a 3-D mask, not shape {m.shape}")
    starts = m.copy()
    starts[:, :, 1:] &= ~m[:, :, :-1]
    ends = m.copy()
    ends[:, :, :-1] &= ~m[:, :, 1:]
    x, y, z0 = np.nonzero(starts)  # both in C order: run r's start and end pair up
    z1 = np.nonzero(ends)[2]
    del starts, ends
    x, (y0, y1), z0, z1 = _merge_consecutive(x, y, (z0, z1))
    (x0, x1), y0, y1, z0, z1 = _merge_consecutive_x(x, y0, y1, z0, z1)
    rows = np.stack([x0, y0, z0, x1, y1, z1], axis=1)
    rows = rows[np.lexsort(rows.T[::-1])]
    return [IndexBox(index3(r[:3]), index3(r[3:])) for r in rows.tolist()]


def _runs(same_as_previous: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and last position of each run of a sorted sequence, from a continuation flag."""
    first = np.flatnonzero(~same_as_previous)
    last = np.append(first[1:] - 1, len(same_as_previous) - 1) if len(first) else first
    return first, last


def _merge_consecutive(
    x: np.ndarray, y: np.ndarray, zs: tuple[np.ndarray, np.ndarray]
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray], np.ndarray, np.ndarray]:
    """Merge z runs with equal (x, z0, z1) on consecutive y into (x, y0..y1, z0, z1)."""
    z0, z1 = zs
    order = np.lexsort((y, z1, z0, x))
    x, y, z0, z1 = x[order], y[order], z0[order], z1[order]
    cont = np.zeros(len(x), dtype=bool)
    cont[1:] = (x[1:] == x[:-1]) & (z0[1:] == z0[:-1]) & (z1[1:] == z1[:-1]) & (y[1:] == y[:-1] + 1)
    first, last = _runs(cont)
    return x[first], (y[first], y[last]), z0[first], z1[first]


def _merge_consecutive_x(
    x: np.ndarray, y0: np.ndarray, y1: np.ndarray, z0: np.ndarray, z1: np.ndarray
) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Merge slabs with equal (y0, y1, z0, z1) on consecutive x into boxes."""
    order = np.lexsort((x, z1, z0, y1, y0))
    x, y0, y1, z0, z1 = x[order], y0[order], y1[order], z0[order], z1[order]
    cont = np.zeros(len(x), dtype=bool)
    cont[1:] = (
        (y0[1:] == y0[:-1])
        & (y1[1:] == y1[:-1])
        & (z0[1:] == z0[:-1])
        & (z1[1:] == z1[:-1])
        & (x[1:] == x[:-1] + 1)
    )
    first, last = _runs(cont)
    return (x[first], x[last]), y0[first], y1[first], z0[first], z1[first]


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
