"""Voxelising a million triangles: `blocked_by_mesh` and `mask_boxes` on a city-sized grid.

    python bench/bench_meshes.py [--case spheres|boxes|both] [--seed N]

The grid is 1000 x 1000 x 100 points at 1 m (1 km x 1 km x 100 m). `spheres`: 50
icospheres of 20,480 triangles (1,024,000), radius 10-40 m, overlapping at random, so the
triangles are smaller than a grid step (the many-candidates case). `boxes`: 83,334
blocks of 12 triangles (1,000,008), footprints 2-8 m, 5-50 m tall (large faces, long
runs). Prints wall and CPU seconds; CPU time is the honest figure on a shared machine
(the code is single-threaded numpy).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import trimesh

from verifly.meshes import blocked_by_mesh
from verifly.model.regions import mask_boxes
from verifly.world import Grid

GRID = Grid(100.0, (0.0, 0.0, 0.0), (1000, 1000, 100))


def spheres(rng: np.random.Generator) -> trimesh.Trimesh:
    base = trimesh.creation.icosphere(5)
    parts = []
    for _ in range(50):
        mesh = base.copy()
        mesh.apply_scale(rng.uniform(1000, 4000))
        mesh.apply_translation(rng.uniform([5000, 5000, 3000], [95000, 95000, 7000]))
        parts.append(mesh)
    return trimesh.util.concatenate(parts)


def boxes(rng: np.random.Generator) -> trimesh.Trimesh:
    n = 83_334
    base = trimesh.creation.box(extents=(1, 1, 1))
    size = rng.uniform([200, 200, 500], [800, 800, 5000], (n, 3))
    corner = rng.uniform(0, 98000, (n, 3)) * [1, 1, 0]
    vertices = (np.asarray(base.vertices)[None] + 0.5) * size[:, None] + corner[:, None]
    faces = np.asarray(base.faces)[None] + 8 * np.arange(n)[:, None, None]
    return trimesh.Trimesh(vertices.reshape(-1, 3), faces.reshape(-1, 3), process=False)


def timed(label: str, f, *args):  # type: ignore[no-untyped-def]
    wall, cpu = time.perf_counter(), time.process_time()
    out = f(*args)
    print(
        f"  {label}: {time.perf_counter() - wall:.2f} s wall, {time.process_time() - cpu:.2f} s CPU"
    )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", choices=["spheres", "boxes", "both"], default="both")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    for case in ["spheres", "boxes"] if args.case == "both" else [args.case]:
        mesh = {"spheres": spheres, "boxes": boxes}[case](np.random.default_rng(args.seed))
        print(f"{case}: {len(mesh.faces):,} triangles over {GRID.shape}")
        mask = timed("blocked_by_mesh", blocked_by_mesh, mesh, GRID)
        found = timed("mask_boxes", mask_boxes, mask)
        print(f"  {int(mask.sum()):,} points blocked, {len(found):,} boxes")


if __name__ == "__main__":
    main()
