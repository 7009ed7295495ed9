"""Cost areas (the seed's noop areas): entering a point inside costs extra steps.

A wait counter `w : [0..max_wait] init 0` in its own module. A move sets `w` to the
wait steps of its *target* point (`wait_<move>`, a formula: the largest `wait_steps` of
the areas holding that point, 0 outside every area); while `w>0` only `[noop]` is
enabled, and it counts `w` down. Every time-consuming action synchronises on this
module, so moves are only possible at `w=0` and a `[noop]` is one time step (and one
battery unit when the battery module is present, since it synchronises on `[noop]`).

Which points an area holds: those whose grid coordinates lie inside the box (closed),
i.e. `ceil((min - origin) / alpha) <= p <= floor((max - origin) / alpha)` on every
axis. Unlike obstacles no inflation and no conservative rounding: an area is a cost, not
a danger. The start point costs nothing (the drone is already there); arriving at the
goal ends the mission, so waits owed there are not counted.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from verifly.model.parts import LEAN_NAMES
from verifly.model.program import Command, Fragment, Module, Variable
from verifly.model.regions import IndexBox, box_condition
from verifly.moves import MOVES
from verifly.triples import index3
from verifly.world import Box, Grid, Index3

WAIT_VAR = "w"
NOOP = "noop"


def area_points(grid: Grid, box: Box) -> IndexBox | None:
    """The grid points inside `box` (closed, clipped to the grid); None if there are none."""
    lo = [
        max(0, math.ceil((v - o) / grid.alpha - 1e-9))
        for v, o in zip(box.min, grid.origin, strict=True)
    ]
    hi = [
        min(n - 1, math.floor((v - o) / grid.alpha + 1e-9))
        for v, o, n in zip(box.max, grid.origin, grid.shape, strict=True)
    ]
    if any(a > b for a, b in zip(lo, hi, strict=True)):
        return None
    return IndexBox(index3(lo), index3(hi))


@dataclass(frozen=True)
class CostArea:
    """Grid points that cost `wait_steps` extra steps each time one is entered."""

    points: IndexBox
    wait_steps: int
    name: str = ""

    def holds(self, p: Index3) -> bool:
        return all(a <= c <= b for a, c, b in zip(self.points.lo, p, self.points.hi, strict=True))


def wait_steps_at(areas: Sequence[CostArea], p: Index3) -> int:
    """Wait steps owed on entering `p`: the largest of the areas holding it (0 if none)."""
    return max((a.wait_steps for a in areas if a.holds(p)), default=0)


@dataclass(frozen=True)
class CostAreas:
    """The wait counter module: moves set `w` from their target, `[noop]` counts it down.

    `hold_actions` are other time-consuming actions (e.g. `[wait]`) that must also wait
    for `w=0`; they get the guard conjunct `w=0` (they would only waste a step anyway).
    """

    areas: tuple[CostArea, ...]
    shape: Index3
    names: tuple[str, str, str] = LEAN_NAMES
    hold_actions: tuple[str, ...] = ()
    var: str = WAIT_VAR
    module: str = "costs"

    @property
    def max_wait(self) -> int:
        return max((a.wait_steps for a in self.areas), default=0)

    def fragment(self) -> Fragment:
        if not self.areas:
            raise ValueError("cost areas: none given")
        w = self.var
        # Largest cost first: the first area that holds the target gives its cost.
        ordered = sorted(self.areas, key=lambda a: -a.wait_steps)
        formulas, commands = [], []
        for m in MOVES:
            domains, shift = m.source_domains(self.shape), m.vector
            expr = "0"
            for area in reversed(ordered):
                cond = box_condition(self.names, area.points, domains, shift)
                if cond == "false":
                    continue
                expr = (
                    str(area.wait_steps)
                    if cond == "true"
                    else f"({cond} ? {area.wait_steps} : {expr})"
                )
            if expr == "0":
                commands.append(Command(m.action, f"{w}=0", "true"))
            else:
                formulas.append((f"wait_{m.action}", expr))
                commands.append(Command(m.action, f"{w}=0", f"({w}'=wait_{m.action})"))
        commands.append(Command(NOOP, f"{w}>0", f"({w}'={w}-1)"))
        listed = ", ".join(
            f"{a.name or 'area'} {a.points.lo}..{a.points.hi}: {a.wait_steps}" for a in self.areas
        )
        return Fragment(
            comment=f"Cost areas (grid points, wait steps per entered point): {listed}.\n"
            f"A move sets {w} to its target's wait steps; [{NOOP}] counts {w} down; "
            f"moves need {w}=0.",
            formulas=tuple(formulas),
            modules=(Module(self.module, (Variable(w, 0, self.max_wait, 0),), tuple(commands)),),
            guards=tuple((a, f"{w}=0") for a in self.hold_actions),
        )
