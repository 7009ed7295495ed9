"""The battery: one unit per time step, no step at zero.

A separate module that synchronises on every time-consuming action (the six moves, and
`[noop]` / `[wait]` where cost areas or other drones add them), the PRISM-idiomatic way
to restrict actions another module owns: under synchronous composition `[north]` can
only happen when the battery module's `[north] b>0` is enabled too. At `b=0` away from
the goal nothing is enabled; the engines turn that deadlock into a self-loop, so the
goal is never reached that way and the minimal time is infinite.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from verifly.model.program import Command, Fragment, Module, Variable

BATTERY_VAR = "b"


@dataclass(frozen=True)
class Battery:
    """`b : [0..capacity] init level`; every action in `actions` needs `b>0` and spends one."""

    capacity: int
    level: int
    actions: Sequence[str]
    name: str = BATTERY_VAR
    module: str = "battery"

    def fragment(self) -> Fragment:
        if self.capacity < 1:
            raise ValueError(f"battery capacity must be at least 1, not {self.capacity}")
        if not 0 <= self.level <= self.capacity:
            raise ValueError(f"battery level {self.level} outside 0..{self.capacity}")
        b = self.name
        commands = tuple(Command(a, f"{b}>0", f"({b}'={b}-1)") for a in self.actions)
        return Fragment(
            comment=f"Battery: {self.capacity} units, {self.level} at the start; "
            "one unit per move or wait step, none possible at 0.",
            modules=(Module(self.module, (Variable(b, 0, self.capacity, self.level),), commands),),
        )
