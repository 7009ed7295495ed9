"""The compiled search (`verifly.compiled_bfs`) against the numpy layers it replaces on
big grids, and both against a plain queue BFS written here: the same distance at every
point, the same points left unreached when the search stops early."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from verifly import compiled_bfs
from verifly.wavefront import UNREACHED, FreeSpace, bfs_layers, wavefront_path


def oracle(blocked: np.ndarray, source: tuple[int, int, int]) -> np.ndarray:
    """Distances by a Python queue over (x, y, z), unpadded: nothing shared with verifly."""
    dist = np.full(blocked.shape, -1, dtype=np.int64)
    if blocked[source]:
        return dist
    dist[source] = 0
    todo = deque([source])
    while todo:
        x, y, z = todo.popleft()
        for dx, dy, dz in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)):
            n = (x + dx, y + dy, z + dz)
            inside = all(0 <= c < s for c, s in zip(n, blocked.shape, strict=True))
            if inside and not blocked[n] and dist[n] < 0:
                dist[n] = dist[x, y, z] + 1
                todo.append(n)
    return dist


def unpadded(space: FreeSpace, flat_dist: np.ndarray) -> np.ndarray:
    return flat_dist.reshape(space.padded_shape)[1:-1, 1:-1, 1:-1]


worlds = st.tuples(
    st.integers(1, 9), st.integers(1, 9), st.integers(1, 6), st.floats(0.0, 0.6), st.integers(0, 99)
)


@settings(max_examples=60, deadline=None)
@given(worlds, st.integers(0, 10_000), st.integers(0, 10_000))
def test_compiled_distances_equal_the_oracle_and_numpy(world, a: int, b: int) -> None:
    w, d, h, density, seed = world
    blocked = np.random.default_rng(seed).random((w, d, h)) < density
    space = FreeSpace.from_blocked(blocked)
    source = np.unravel_index(a % blocked.size, blocked.shape)
    source = tuple(int(i) for i in source)
    flat = space.flat(source)
    compiled = compiled_bfs.bfs(space.free, space.offsets, flat, None, None)
    assert (unpadded(space, compiled) == oracle(blocked, source)).all()
    assert (compiled == bfs_layers(space, flat)).all()
    # Stopped early, both leave exactly the same points unreached.
    stop = space.flat(tuple(int(i) for i in np.unravel_index(b % blocked.size, blocked.shape)))
    for depth in (0, 1, 3):
        assert (
            compiled_bfs.bfs(space.free, space.offsets, flat, None, depth)
            == bfs_layers(space, flat, max_depth=depth)
        ).all()
    assert (
        compiled_bfs.bfs(space.free, space.offsets, flat, stop, None)
        == bfs_layers(space, flat, stop=stop)
    ).all()


@pytest.mark.slow
@pytest.mark.parametrize("density", [0.1, 0.3])
def test_a_200_cube_world_is_searched_alike(density: float) -> None:
    """At 8 million points `wavefront.bfs` runs compiled; numpy gives the same field, and
    the path the wavefront planner finds has the length the distances say."""
    rng = np.random.default_rng(int(density * 10))
    blocked = rng.random((200, 200, 200)) < density
    start, goal = (0, 0, 0), (199, 199, 199)
    blocked[start] = blocked[goal] = False
    space = FreeSpace.from_blocked(blocked)
    s, g = space.flat(start), space.flat(goal)
    compiled = compiled_bfs.bfs(space.free, space.offsets, g, None, None)
    assert (compiled == bfs_layers(space, g)).all()
    path = wavefront_path(blocked, start, goal, space=space)
    if compiled[s] == UNREACHED:
        assert path is None
    else:
        assert path is not None and len(path) - 1 == compiled[s]
        steps = np.abs(np.diff(np.array(path), axis=0)).sum(axis=1)
        assert (steps == 1).all() and not any(blocked[p] for p in path)
