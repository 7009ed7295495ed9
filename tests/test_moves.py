"""The one unit-move table: every consumer's view of it agrees with a hand-written one."""

from __future__ import annotations

import pytest

from verifly.moves import (
    ACTION_DELTAS,
    MOVE_ACTIONS,
    MOVE_DELTAS,
    MOVES,
    NO_MOVE,
    WAIT,
    WAIT_CODE,
    move_between,
    move_of,
)
from verifly.wavefront import FreeSpace

# Written out here, independently of verifly.moves: the order is the PRISM action order.
EXPECTED = {
    "north": (1, 0, 0),
    "south": (-1, 0, 0),
    "east": (0, 1, 0),
    "west": (0, -1, 0),
    "up": (0, 0, 1),
    "down": (0, 0, -1),
}


def test_table_order_and_vectors() -> None:
    assert tuple(EXPECTED) == MOVE_ACTIONS
    assert tuple(EXPECTED.values()) == MOVE_DELTAS
    assert dict(ACTION_DELTAS) == {**EXPECTED, "wait": (0, 0, 0)}
    assert ACTION_DELTAS[WAIT] == NO_MOVE and WAIT_CODE == len(MOVES) == 6


def test_move_between_and_move_of() -> None:
    for name, d in EXPECTED.items():
        a = (3, 4, 5)
        b = (a[0] + d[0], a[1] + d[1], a[2] + d[2])
        assert move_between(a, b).action == name
        assert move_of(d).action == name
    for bad in ((0, 0, 0), (1, 1, 0), (2, 0, 0)):
        with pytest.raises(ValueError):
            move_of(bad)
    with pytest.raises(ValueError, match="not one unit move"):
        move_between((0, 0, 0), (0, 2, 0))


def test_source_domains_drop_the_far_edge() -> None:
    shape = (4, 5, 6)
    for m in MOVES:
        doms = m.source_domains(shape)
        for axis, (lo, hi) in enumerate(doms):
            # The points from which the move stays inside the grid, along every axis.
            ok = [v for v in range(shape[axis]) if 0 <= v + m.vector[axis] < shape[axis]]
            assert (lo, hi) == (min(ok), max(ok))


def test_wavefront_offsets_follow_the_table() -> None:
    import numpy as np

    space = FreeSpace.from_blocked(np.zeros((3, 4, 5), dtype=bool))
    here = space.flat((1, 1, 1))
    for k, d in enumerate(EXPECTED.values()):
        assert space.index(here + int(space.offsets[k])) == (1 + d[0], 1 + d[1], 1 + d[2])
