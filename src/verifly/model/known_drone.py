"""Other drones on known paths: a clock, their positions, and keep-away guards.

Time is one counter `t : [0..T] init start_step` in a `timer` module that synchronises on
every time-consuming action (the moves, `[wait]`, and `[noop]` with cost areas), so one
action is one time step, and all other drones share it. `T` is the last step of the
longest route; `t` stops there, since every drone hovers at its route's end after it.

Drone `i`'s position at the current and the next step are formulas of `t` only
(`o<i>_x` and `o<i>_nx`, ...: piecewise constant, as nested conditionals), so the model
gains no states beyond the clock. A step from point `p` to point `q` (q = p for
`[wait]` and `[noop]`) is forbidden when `q` lies within the safety distance
(Chebyshev, in grid points) of a drone's *next* position, or, with safety distance 0,
when it swaps places with a drone (q is its current point and p its next). With a
safety distance of at least 1 a swap already puts `q` next to the drone's next point.

`[wait]` (hover one step in place) is added here, owned by the clock module: waiting
only matters when something else moves.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from verifly.model.parts import LEAN_NAMES
from verifly.model.program import Command, Fragment, Module, Variable
from verifly.moves import ACTION_DELTAS, MOVE_ACTIONS, NO_MOVE, WAIT
from verifly.world import Index3

CLOCK_VAR = "t"


@dataclass(frozen=True)
class KnownDrone:
    """A drone that is at `route[t]` at step `t`, and at `route[-1]` after the route ends."""

    route: tuple[Index3, ...]
    safety_distance: int = 0
    name: str = ""

    def __post_init__(self) -> None:
        if not self.route:
            raise ValueError(f"drone {self.name!r}: a route needs at least one point")
        if self.safety_distance < 0:
            raise ValueError(f"drone {self.name!r}: safety distance must be at least 0")

    def at(self, step: int) -> Index3:
        return self.route[min(max(step, 0), len(self.route) - 1)]

    def too_close(self, p: Index3, step: int) -> bool:
        """Whether point `p` is within the safety distance of this drone at `step`."""
        q = self.at(step)
        return max(abs(a - b) for a, b in zip(p, q, strict=True)) <= self.safety_distance


def _piecewise(values: Sequence[int], var: str) -> str:
    """`values[t]` as an expression of `t` (t in 0..len-1): nested `t<=k ? v : ...`."""
    runs: list[tuple[int, int]] = []  # (last t of the run, value)
    for t, v in enumerate(values):
        if runs and runs[-1][1] == v:
            runs[-1] = (t, v)
        else:
            runs.append((t, v))
    expr = str(runs[-1][1])
    for last, v in reversed(runs[:-1]):
        expr = f"({var}<={last} ? {v} : {expr})"
    return expr


def _offset(name: str, d: int) -> str:
    return name if d == 0 else f"{name}{'-' if d > 0 else '+'}{abs(d)}"


@dataclass(frozen=True)
class KnownDrones:
    """The clock module, the other drones' position formulas and the keep-away guards.

    `actions` are the time-consuming actions other parts own (the moves, `[noop]`);
    `[wait]` is added. Names of the formulas are `o1_x`, `o1_nx`, ... for drone 1.
    """

    drones: tuple[KnownDrone, ...]
    start_step: int = 0
    names: tuple[str, str, str] = LEAN_NAMES
    actions: tuple[str, ...] = MOVE_ACTIONS
    var: str = CLOCK_VAR
    module: str = "timer"  # not `clock`: a PRISM keyword

    @property
    def horizon(self) -> int:
        return max(len(d.route) for d in self.drones) - 1

    @property
    def time_actions(self) -> tuple[str, ...]:
        return (*self.actions, WAIT)

    def fragment(self) -> Fragment:
        if not self.drones:
            raise ValueError("known drones: none given")
        t, horizon = self.var, self.horizon
        start = min(max(self.start_step, 0), horizon)
        formulas: list[tuple[str, str]] = []
        for i, d in enumerate(self.drones, 1):
            for k, axis in enumerate("xyz"):
                now = [d.at(s)[k] for s in range(horizon + 1)]
                nxt = [d.at(s + 1)[k] for s in range(horizon + 1)]
                formulas.append((f"o{i}_{axis}", _piecewise(now, t)))
                formulas.append((f"o{i}_n{axis}", _piecewise(nxt, t)))
        guards: list[tuple[str, str]] = []
        for action in self.time_actions:
            delta = ACTION_DELTAS.get(action, NO_MOVE)
            terms = [self._conflict(i, d, delta) for i, d in enumerate(self.drones, 1)]
            formulas.append((f"near_{action}", " | ".join(terms)))
            guards.append((action, f"!near_{action}"))
        update = "true" if horizon == 0 else f"({t}'=min({t}+1,{horizon}))"
        commands = [Command(a, "true", update) for a in self.time_actions]
        listed = "; ".join(
            f"{d.name or f'drone {i}'}: {len(d.route)} points, safety {d.safety_distance}"
            for i, d in enumerate(self.drones, 1)
        )
        return Fragment(
            comment=f"Other drones on known routes ({listed}); {t} = time step, stops at "
            f"{horizon}.\nA step may not end within a drone's safety distance of its next "
            "point, nor swap places with it; [wait] hovers one step.",
            formulas=tuple(formulas),
            modules=(Module(self.module, (Variable(t, 0, horizon, start),), tuple(commands)),),
            guards=tuple(guards),
        )

    def _conflict(self, i: int, drone: KnownDrone, delta: Index3) -> str:
        """The step by `delta` ends too close to drone `i`'s next point, or swaps with it."""
        s = drone.safety_distance
        near = []
        for v, axis, d in zip(self.names, "xyz", delta, strict=True):
            n = f"o{i}_n{axis}"
            if s == 0:
                near.append(f"{v}={_offset(n, d)}")
            else:  # -s <= v + d - n <= s
                near.append(f"{v}-{n}<={s - d} & {n}-{v}<={s + d}")
        terms = [f"({' & '.join(near)})"]
        if s == 0 and any(delta):
            swap = [
                f"{v}={_offset(f'o{i}_{axis}', d)} & {v}=o{i}_n{axis}"
                for v, axis, d in zip(self.names, "xyz", delta, strict=True)
            ]
            terms.append(f"({' & '.join(swap)})")
        return " | ".join(terms)
