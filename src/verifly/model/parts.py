"""The parts a drone model is assembled from, each with one job.

The move actions are `verifly.moves.MOVES`: `[north]` is +x, `[south]` -x, `[east]` +y,
`[west]` -y, `[up]` +z, `[down]` -z.

Lean parts (`GridMovement`, `PathMovement`, `BlockedTargets`) share the variable names
`x, y, z`; the seed parts (`SeedMovement`, `SeedObjects`) reproduce the 2021 model
(`x_pos, y_pos, z_pos, step`) for comparison.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from verifly.model.program import Command, Fragment, Module, RewardItem, Variable
from verifly.model.regions import IndexBox, box_condition
from verifly.moves import MOVE_ACTIONS, MOVES, Move, move_between
from verifly.world import Index3

LEAN_NAMES = ("x", "y", "z")
SEED_NAMES = ("x_pos", "y_pos", "z_pos")


def _update(names: Sequence[str], move: Move) -> str:
    v = names[move.axis]
    sign = "+" if move.delta > 0 else "-"
    return f"({v}'={v}{sign}1)"


@dataclass(frozen=True)
class GridMovement:
    """The drone moving freely one grid unit at a time, inside the grid (lean)."""

    shape: Index3
    start: Index3
    names: tuple[str, str, str] = LEAN_NAMES
    module: str = "drone"

    def fragment(self) -> Fragment:
        variables = tuple(
            Variable(n, 0, s - 1, p)
            for n, s, p in zip(self.names, self.shape, self.start, strict=True)
        )
        commands = []
        for m in MOVES:
            v = self.names[m.axis]
            guard = f"{v}<{self.shape[m.axis] - 1}" if m.delta > 0 else f"{v}>0"
            commands.append(Command(m.action, guard, _update(self.names, m)))
        return Fragment(
            comment="The drone: one grid unit per move, inside the grid.",
            modules=(Module(self.module, variables, tuple(commands)),),
        )


@dataclass(frozen=True)
class PathMovement:
    """The drone held to a path: `wp` counts the points passed, moves only go forward."""

    path: tuple[Index3, ...]
    shape: Index3
    names: tuple[str, str, str] = LEAN_NAMES
    module: str = "drone"
    index: str = "wp"

    def fragment(self) -> Fragment:
        if not self.path:
            raise ValueError("a path needs at least one point")
        for p in self.path:
            if not all(0 <= c < s for c, s in zip(p, self.shape, strict=True)):
                raise ValueError(f"path point {p} is outside the grid {self.shape}")
        n = len(self.path) - 1
        variables = (
            *(
                Variable(v, 0, s - 1, c)
                for v, s, c in zip(self.names, self.shape, self.path[0], strict=True)
            ),
            Variable(self.index, 0, n, 0),
        )
        commands = []
        for k in range(n):
            m = move_between(self.path[k], self.path[k + 1])
            # The target written as a constant, not `x+1`: at wp=k the drone is at
            # path[k], so it is the same move, and PRISM (which checks updates on every
            # state a guard allows, reachable or not) sees no out-of-range value.
            v = self.names[m.axis]
            update = f"({v}'={self.path[k + 1][m.axis]}) & ({self.index}'={k + 1})"
            commands.append(Command(m.action, f"{self.index}={k}", update))
        return Fragment(
            comment=f"The drone held to a path of {n} moves; {self.index} = points passed.",
            modules=(Module(self.module, variables, tuple(commands)),),
        )


@dataclass(frozen=True)
class BlockedTargets:
    """Obstacles as guards: a move may only enter a point outside every blocked box.

    One formula per move, `blocked_<move>`, true when the move's target is blocked; the
    move's commands get `!blocked_<move>`. Bounds that the move's own guard implies are
    left out, so a box against the grid's edge costs fewer comparisons.
    """

    boxes: tuple[IndexBox, ...]
    shape: Index3
    names: tuple[str, str, str] = LEAN_NAMES
    actions: tuple[str, ...] = MOVE_ACTIONS

    def fragment(self) -> Fragment:
        formulas, guards = [], []
        for m in MOVES:
            if m.action not in self.actions:
                continue
            domains = m.source_domains(self.shape)
            terms = [box_condition(self.names, b, domains, m.vector) for b in self.boxes]
            terms = [t for t in terms if t != "false"]
            if not terms:
                continue
            expr = "true" if "true" in terms else " | ".join(terms)
            formulas.append((f"blocked_{m.action}", expr))
            guards.append((m.action, f"!blocked_{m.action}"))
        return Fragment(
            comment=f"Obstacles: {len(self.boxes)} blocked box(es) of grid points, as move guards.",
            formulas=tuple(formulas),
            guards=tuple(guards),
        )


@dataclass(frozen=True)
class SeedMovement:
    """The 2021 drone module, verbatim: a move sets step 2, `[check]` sets it back to 1.

    Kept faithful, including its guards `x_pos + 1 < max_x` with `max_x` the number of
    points, so `x_pos` ranges over `0..max_x` but only reaches `0..max_x-1`.
    """

    shape: Index3
    start: Index3

    def fragment(self) -> Fragment:
        mx = ("max_x", "max_y", "max_z")
        constants = tuple(zip(mx, self.shape, strict=True))
        variables = (
            Variable("step", 1, 2, 1),
            *(
                Variable(n, 0, s, p)
                for n, s, p in zip(SEED_NAMES, self.shape, self.start, strict=True)
            ),
        )
        commands = [
            Command("change_pos", f"(step = 1)&({n} + 1 < {c})", f"({n}' = {n} + 1)&(step' = 2)")
            for n, c in zip(SEED_NAMES, mx, strict=True)
        ]
        commands += [
            Command("change_pos", f"(step = 1)&({n} - 1 >= 0)", f"({n}' = {n} - 1)&(step' = 2)")
            for n in SEED_NAMES
        ]
        commands.append(Command("check", "(step = 2)", "(step' = 1)"))
        return Fragment(
            comment="The seed's (2021) drone: step 1 moves, step 2 waits for the obstacle check.",
            constants=constants,
            modules=(Module("position", variables, tuple(commands)),),
        )


@dataclass(frozen=True)
class SeedObjects:
    """The 2021 obstacles: one module per object that blocks `[check]` inside its box."""

    boxes: tuple[tuple[int, IndexBox], ...]

    def fragment(self) -> Fragment:
        constants: list[tuple[str, int]] = []
        modules = []
        for obj_id, box in self.boxes:
            p = f"obj_{obj_id}"
            for axis, lo in zip("xyz", box.lo, strict=True):
                constants.append((f"{p}_min_{axis}", lo))
            for axis, hi in zip("xyz", box.hi, strict=True):
                constants.append((f"{p}_max_{axis}", hi))
            inside = "&".join(
                [f"({n} >= {p}_min_{a})" for n, a in zip(SEED_NAMES, "xyz", strict=True)]
                + [f"({n} <= {p}_max_{a})" for n, a in zip(SEED_NAMES, "xyz", strict=True)]
            )
            modules.append(Module(p, (), (Command("check", f"!({inside})", "true"),)))
        return Fragment(
            comment="The seed's obstacles: the check after a move is blocked inside an object.",
            constants=tuple(constants),
            modules=tuple(modules),
        )


@dataclass(frozen=True)
class Goal:
    """The `"goal"` label (and, as the seed had it, optionally a `goal` formula)."""

    expr: str
    formula: str | None = None

    @classmethod
    def at(cls, point: Index3, names: Sequence[str], *, formula: str | None = None) -> Goal:
        return cls(" & ".join(f"{n}={c}" for n, c in zip(names, point, strict=True)), formula)

    def fragment(self) -> Fragment:
        if self.formula:
            return Fragment(
                formulas=((self.formula, f"({self.expr})"),), labels=(("goal", self.formula),)
            )
        return Fragment(labels=(("goal", self.expr),))


@dataclass(frozen=True)
class MoveReward:
    """Reward 1 per move action: `Rmin` of reaching the goal is then the fewest moves."""

    actions: tuple[str, ...] = MOVE_ACTIONS
    structure: str = "moves"

    def fragment(self) -> Fragment:
        return Fragment(
            rewards=tuple(RewardItem(self.structure, a, "true", "1") for a in self.actions)
        )


OBJECTIVE = 'R{"moves"}min=? [ F "goal" ]'
REACHABILITY = 'Pmax=? [ F "goal" ]'


@dataclass(frozen=True)
class Objective:
    """The properties: fewest moves to the goal (the objective), and its probability."""

    properties: tuple[str, ...] = (OBJECTIVE, REACHABILITY)

    def fragment(self) -> Fragment:
        return Fragment(properties=self.properties)
