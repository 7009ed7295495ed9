"""The drone's six unit moves (and the wait), once, for every part of verifly.

Axes and names follow the frames in `verifly.world`: grid x is Unreal x (NED north), grid
y is Unreal y (NED east), grid z is Unreal z (up). So `north` is +x, `south` -x, `east`
+y, `west` -y, `up` +z, `down` -z, in that order: the PRISM models' action order, the
explicit models' move codes 0..5 (`WAIT_CODE` is 6) and the wavefront's offsets all
index this one table.

`verifly.trust` reads it too. It is data (six unit vectors), not logic, and a wrong table
would fail the independent oracles in `tests/` (which write their own unit moves).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from verifly.world import Index3


@dataclass(frozen=True)
class Move:
    """A unit move along one grid axis, named like the PRISM action."""

    action: str
    axis: int
    delta: int

    @property
    def vector(self) -> Index3:
        """The move as a grid offset, e.g. `(0, -1, 0)` for `west`."""
        v = [0, 0, 0]
        v[self.axis] = self.delta
        return (v[0], v[1], v[2])

    def source_domains(self, shape: Index3) -> list[tuple[int, int]]:
        """Per axis, the values a variable can have where this move is enabled.

        The move's own guard keeps the drone off the grid's far edge along its axis, so
        bounds it implies can be dropped from conditions on the move's source.
        """
        out = [(0, s - 1) for s in shape]
        lo, hi = out[self.axis]
        out[self.axis] = (lo, hi - 1) if self.delta > 0 else (lo + 1, hi)
        return out


MOVES: tuple[Move, ...] = (
    Move("north", 0, +1),
    Move("south", 0, -1),
    Move("east", 1, +1),
    Move("west", 1, -1),
    Move("up", 2, +1),
    Move("down", 2, -1),
)
MOVE_ACTIONS: tuple[str, ...] = tuple(m.action for m in MOVES)
MOVE_DELTAS: tuple[Index3, ...] = tuple(m.vector for m in MOVES)

WAIT = "wait"  # hover one time step (missions with other drones)
NO_MOVE: Index3 = (0, 0, 0)  # the wait's offset
# The explicit models' code of staying put (a wait, or an absorbing state's self-loop);
# 0..5 index `MOVES`.
WAIT_CODE = len(MOVES)
ACTION_DELTAS: Mapping[str, Index3] = {
    **dict(zip(MOVE_ACTIONS, MOVE_DELTAS, strict=True)),
    WAIT: NO_MOVE,
}


def step(p: Sequence[int], d: Sequence[int]) -> Index3:
    """The point `p + d` (no bounds check)."""
    return (int(p[0]) + int(d[0]), int(p[1]) + int(d[1]), int(p[2]) + int(d[2]))


def move_of(vector: Sequence[int]) -> Move:
    """The unit move with this grid offset; ValueError if it is not one."""
    v = tuple(int(c) for c in vector)
    for m in MOVES:
        if m.vector == v:
            return m
    raise ValueError(f"{v} is not a unit move")


def move_between(a: Index3, b: Index3) -> Move:
    """The unit move from `a` to `b`; ValueError if they are not neighbours."""
    try:
        return move_of([q - p for p, q in zip(a, b, strict=True)])
    except ValueError:
        raise ValueError(f"{b} is not one unit move from {a}") from None
