"""Write the bundled city: src/verifly/data/scenarios/large/city.glb and city.toml.

A 1 km x 1 km town, 100 m of sky, planned at 1 m: a ring road, a street grid of uneven
blocks, and in every block a few lots, each a building of one of five kinds: a block
(one box), an L (two overlapping boxes), a courtyard (four walls), a tower on a podium
(two boxes), or a turned tower (one box rotated about z). Start and goal are at street
crossings in opposite quarters of the town. Every box is its own closed
mesh, so the file is watertight piece by piece (`verifly.meshes.watertight_problem`).
The file is in metres, z up (`mesh_units = "m"`, `mesh_up = "z"` in city.toml); the
numbers come from one seeded generator, so rerunning writes the same city.

    python scripts/make_city.py [--seed 7] [--out DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import trimesh

SIZE = 1000.0  # m, each side
SKY = 100.0  # m
RING = 25.0  # m kept free along the edge: the ring road the start and goal are on
OUT = Path(__file__).resolve().parents[1] / "src/verifly/data/scenarios/large"

TOML = """\
name = "city"
description = "A generated town (scripts/make_city.py, seed {seed}): {n} buildings on a street grid, 1 km x 1 km x 100 m at 1 m; fly across town along its streets, 3 m up."
discretization_factor = 100.0
x_0 = 0.0
y_0 = 0.0
z_0 = 0.0
x_max = 100000.0
y_max = 100000.0
z_max = 10000.0
start_x = {start[0]!r}
start_y = {start[1]!r}
start_z = 300.0
goal_x = {goal[0]!r}
goal_y = {goal[1]!r}
goal_z = 300.0
objects_file = "city.glb"
mesh_units = "m"
mesh_up = "z"

[planning]
max_states = 100_000_000
timeout = 3600.0
"""


def box(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> trimesh.Trimesh:
    return trimesh.creation.box(bounds=np.array([lo, hi], dtype=float))


def splits(rng: np.random.Generator, lo: float, hi: float, size: tuple[float, float],
           gap: tuple[float, float]) -> list[tuple[float, float]]:  # fmt: skip
    """Cut [lo, hi] into spans of `size` separated by gaps of `gap` (whole metres)."""
    out, at = [], lo
    while True:
        length = float(rng.integers(*size))
        if at + length > hi:
            if hi - at >= size[0]:
                out.append((at, hi))
            return out
        out.append((at, at + length))
        at += length + float(rng.integers(*gap))


def building(rng: np.random.Generator, x0: float, y0: float, x1: float, y1: float) -> list[trimesh.Trimesh]:  # fmt: skip
    """One building on the lot [x0, x1] x [y0, y1], of a kind drawn at random."""
    w, d = x1 - x0, y1 - y0
    kind = rng.choice(["block", "ell", "court", "tower", "turned"], p=[0.35, 0.25, 0.12, 0.2, 0.08])
    low = float(rng.integers(6, 25))
    if kind == "ell" and min(w, d) >= 14:
        a, b = float(rng.integers(5, int(w / 2))), float(rng.integers(5, int(d / 2)))
        return [box((x0, y0, 0), (x1, y0 + b, low)),
                box((x0, y0, 0), (x0 + a, y1, low + float(rng.integers(0, 15))))]  # fmt: skip
    if kind == "court" and min(w, d) >= 24:
        t, h = float(rng.integers(4, 8)), low + 4
        return [box((x0, y0, 0), (x1, y0 + t, h)), box((x0, y1 - t, 0), (x1, y1, h)),
                box((x0, y0 + t, 0), (x0 + t, y1 - t, h)),
                box((x1 - t, y0 + t, 0), (x1, y1 - t, h))]  # fmt: skip
    if kind == "tower" and min(w, d) >= 16:
        tall = float(rng.integers(40, 96))
        m = min(w, d) / 4
        podium = box((x0, y0, 0), (x1, y1, min(low, 12.0)))
        return [podium, box((x0 + m, y0 + m, 0), (x1 - m, y1 - m, tall))]
    if kind == "turned" and min(w, d) >= 20:
        side = min(w, d) / 1.5
        tall = float(rng.integers(30, 90))
        t = trimesh.creation.box(extents=(side, side * 0.8, tall))
        t.apply_transform(trimesh.transformations.rotation_matrix(rng.uniform(0.2, 1.2), [0, 0, 1]))
        t.apply_translation(((x0 + x1) / 2, (y0 + y1) / 2, tall / 2))
        return [t]
    return [box((x0, y0, 0), (x1, y1, low + float(rng.integers(0, 12))))]


def city(seed: int) -> tuple[list[trimesh.Trimesh], list[float], list[float]]:
    """The buildings, each one mesh of closed boxes, in metres; the streets' centre lines."""
    rng = np.random.default_rng(seed)
    buildings = []
    streets = (50, 95), (10, 21)  # block length, street width (m)
    xs = splits(rng, RING, SIZE - RING, *streets)
    ys = splits(rng, RING, SIZE - RING, *streets)
    for bx0, bx1 in xs:
        for by0, by1 in ys:
            for lx0, lx1 in splits(rng, bx0, bx1, (12, 45), (3, 7)):
                for ly0, ly1 in splits(rng, by0, by1, (12, 45), (3, 7)):
                    buildings.append(trimesh.util.concatenate(building(rng, lx0, ly0, lx1, ly1)))
    return buildings, centre_lines(xs), centre_lines(ys)


def centre_lines(blocks: list[tuple[float, float]]) -> list[float]:
    return [(a[1] + b[0]) / 2 for a, b in zip(blocks, blocks[1:], strict=False)]


def near(lines: list[float], at: float) -> float:
    """The street centre line nearest `at`, on a whole metre (a grid point at 1 m)."""
    return float(round(min(lines, key=lambda v: abs(v - at))))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    buildings, xs, ys = city(args.seed)
    start = near(xs, 150) * 100, near(ys, 150) * 100  # cm, at a crossing in the south-west
    goal = near(xs, 850) * 100, near(ys, 850) * 100  # and one in the north-east
    scene = trimesh.Scene()
    for i, b in enumerate(buildings, start=1):
        scene.add_geometry(b, geom_name=f"building_{i:04d}")
    args.out.mkdir(parents=True, exist_ok=True)
    glb = args.out / "city.glb"
    glb.write_bytes(scene.export(file_type="glb"))
    (args.out / "city.toml").write_text(
        TOML.format(seed=args.seed, n=len(buildings), start=start, goal=goal)
    )
    boxes = sum(len(b.faces) // 12 for b in buildings)
    print(f"{glb}: {len(buildings)} buildings, {boxes} boxes, {glb.stat().st_size:,} bytes")


if __name__ == "__main__":
    main()
