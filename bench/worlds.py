"""Worlds for benchmarks: seeded random box worlds and a breadth-first-search baseline.

A benchmark world is described by a short spec string so that a case can be re-created
in a fresh process (each case runs in its own process to get its own peak memory):
``demo`` is the shipped demo scenario, ``WxDxH`` (e.g. ``200x200x50``) a random world of
that many grid points with seeded boxes, optionally ``WxDxH:boxes=120:seed=3``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from verifly.moves import MOVE_DELTAS
from verifly.world import Box, Grid, Index3, World

ROOT = Path(__file__).resolve().parent.parent
DEMO_SCENARIO = ROOT / "scenarios" / "demo.toml"
ALPHA = 100.0  # cm between grid points, as in the demo scenario

_OFFSETS = np.array(MOVE_DELTAS, dtype=np.int64)


def random_world(
    shape: tuple[int, int, int] = (200, 200, 50),
    *,
    boxes: int = 120,
    seed: int = 0,
    alpha: float = ALPHA,
) -> World:
    """A box of operation of `shape` grid points with `boxes` random towers and blocks.

    Start and goal sit near opposite corners at low altitude, are free, and are connected
    (checked by BFS); if a draw disconnects them the next seed offset is tried, so a spec
    always names the same world.
    """
    for attempt in range(100):
        rng = np.random.default_rng(seed * 1000 + attempt)
        upper = tuple(n * alpha + alpha / 2 for n in shape)
        grid = Grid.from_bounds(alpha, (0.0, 0.0, 0.0), upper)  # type: ignore[arg-type]
        assert grid.shape == tuple(shape), grid.shape
        start_idx = (2, 2, 1)
        goal_idx = (shape[0] - 3, shape[1] - 3, 1)
        world = World(grid, grid.point(start_idx), grid.point(goal_idx))
        for _ in range(boxes):
            size = rng.integers(
                low=(2, 2, 3),
                high=(max(3, shape[0] // 8), max(3, shape[1] // 8), max(4, shape[2] - 2)),
                endpoint=True,
            )
            lo = [int(rng.integers(0, max(1, n - s))) for n, s in zip(shape, size, strict=True)]
            lo[2] = 0 if rng.random() < 0.7 else lo[2]  # most boxes stand on the ground
            mn = tuple(grid.origin[k] + (lo[k] + 0.25) * alpha for k in range(3))
            mx = tuple(grid.origin[k] + (lo[k] + size[k] - 0.25) * alpha for k in range(3))
            world.add_object(Box(mn, mx))  # type: ignore[arg-type]
        free = world.is_free(start_idx) and world.is_free(goal_idx)
        if free and bfs_length(world.blocked, start_idx, goal_idx) is not None:
            return world
    raise RuntimeError(f"no connected random world for shape {shape}, seed {seed}")


def parse_spec(spec: str) -> tuple[str, dict[str, int]]:
    name, *opts = spec.split(":")
    kw = {}
    for opt in opts:
        key, _, value = opt.partition("=")
        kw[key] = int(value)
    return name, kw


def load_world(spec: str) -> World:
    """The world a spec names (see module docstring)."""
    name, kw = parse_spec(spec)
    if name == "demo":
        from verifly.scenario import load_scenario

        return World.from_scenario(load_scenario(DEMO_SCENARIO))
    dims = tuple(int(v) for v in name.lower().split("x"))
    if len(dims) != 3:
        raise ValueError(f"world spec {spec!r}: expected 'demo' or 'WxDxH'")
    return random_world(dims, **kw)  # type: ignore[arg-type]


def bfs_distances(blocked: np.ndarray, start: Index3, goal: Index3 | None = None) -> np.ndarray:
    """Breadth-first distances (6-neighbour unit moves) from `start` over free points.

    Frontier-at-a-time on flat indices, so the work is linear in the points visited and
    vectorised; stops once `goal` is reached. Unreached points are -1.
    """
    shape = blocked.shape
    free = ~blocked.reshape(-1)
    dist = np.full(free.size, -1, dtype=np.int32)
    s = np.ravel_multi_index(start, shape)
    g = np.ravel_multi_index(goal, shape) if goal is not None else -1
    if not free[s]:
        return dist.reshape(shape)
    dist[s] = 0
    frontier = np.array([s], dtype=np.int64)
    d = 0
    while frontier.size and not (g >= 0 and dist[g] >= 0):
        d += 1
        coords = np.stack(np.unravel_index(frontier, shape), axis=1)
        nxt = (coords[:, None, :] + _OFFSETS[None, :, :]).reshape(-1, 3)
        ok = np.all((nxt >= 0) & (nxt < np.array(shape)), axis=1)
        flat = np.ravel_multi_index(tuple(nxt[ok].T), shape)
        flat = flat[free[flat] & (dist[flat] < 0)]
        frontier = np.unique(flat)
        dist[frontier] = d
    return dist.reshape(shape)


def bfs_length(blocked: np.ndarray, start: Index3, goal: Index3) -> int | None:
    """Fewest unit moves from start to goal, or None if the goal cannot be reached."""
    d = int(bfs_distances(blocked, start, goal)[goal])
    return d if d >= 0 else None


def bfs_path(blocked: np.ndarray, start: Index3, goal: Index3) -> list[Index3] | None:
    """One shortest path, walked back from the goal along decreasing distance."""
    dist = bfs_distances(blocked, start, goal)
    if dist[goal] < 0:
        return None
    path = [goal]
    cur = np.array(goal)
    while dist[tuple(cur)] > 0:
        for off in _OFFSETS:
            n = cur + off
            if np.all(n >= 0) and np.all(n < dist.shape) and dist[tuple(n)] == dist[tuple(cur)] - 1:
                cur = n
                break
        path.append(tuple(int(v) for v in cur))  # type: ignore[arg-type]
    return path[::-1]
