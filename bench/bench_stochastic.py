"""Benchmark the probabilistic-drone encodings: `explicit` and `progress` vs `product` (seed).

`explicit` is the numpy-built progress model handed to Storm
(`verifly.engines.storm.explicit_policy`); `progress` and `product` are PRISM text.

    python bench/bench_stochastic.py [--sizes 6,10,16,24,32,48] [--limit SECONDS]
                                     [--max-states N] [--json FILE]

World `N x N x 2`, no obstacles; we fly from one corner to the opposite one while the
other drone crosses the grid on a diagonal staircase route of about 2N points (advance
0.6, hover 0.3, drift 0.1). Each case is the whole `planning.plan` (write the model,
Storm parses and builds it, Pmax, max-prob sub-MDP, Rmin, policy evaluation and
extraction) in Storm's killable child process, with a time limit; a case is skipped
when its estimated states exceed `--max-states`, and an encoding stops after its
first failure. Prints a table and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from verifly import planning
from verifly.engines.storm.engine import StormPolicyEngine
from verifly.errors import EngineError
from verifly.planning import Mission
from verifly.scenario import OtherDroneSpec
from verifly.world import Grid, World

HERE = Path(__file__).resolve().parent


def case(n: int) -> tuple[World, SimpleNamespace, int]:
    grid = Grid(100.0, (0.0, 0.0, 0.0), (n, n, 2))
    world = World(grid, (0.0, 0.0, 0.0), (100.0 * (n - 1), 100.0 * (n - 1), 0.0))
    route, x, y = [], n - 1, 0
    while x >= 0 and y < n:
        route.append([x, y, 0])
        if len(route) % 2:
            x -= 1
        else:
            y += 1
    spec = OtherDroneSpec(name="other", grid_path=route, mode="probabilistic",
                          p_advance=0.6, p_hover=0.3, p_drift=0.1)  # fmt: skip
    sc = SimpleNamespace(source="bench", wind=None, other_drones=(spec,), battery=None,
                         cost_areas=())  # fmt: skip
    return world, sc, len(route)


def run(sizes: list[int], limit: float, max_states: int) -> list[dict[str, Any]]:
    engine = StormPolicyEngine()
    rows: list[dict[str, Any]] = []
    stopped: dict[str, str] = {}
    for n in sizes:
        world, sc, m = case(n)
        points = n * n * 2
        for enc, per_k in (("explicit", 1), ("progress", 1), ("product", 7)):
            est = points * m * per_k
            row: dict[str, Any] = {"size": f"{n}x{n}x2", "route": m, "encoding": enc,
                                   "estimated_states": est}  # fmt: skip
            if enc in stopped:
                row["status"] = f"skipped ({stopped[enc]} at a smaller size)"
            elif est > max_states:
                row["status"] = f"skipped (estimated {est:,} states > {max_states:,})"
                stopped[enc] = "state limit"
            else:
                t0 = time.perf_counter()
                try:
                    with tempfile.TemporaryDirectory() as tmp:
                        p = planning.plan(world, Mission.from_scenario(sc), engine=engine, workdir=Path(tmp),
                                            timeout=limit, encoding=enc)  # fmt: skip
                    row.update(
                        status="ok", states=p.states, transitions=p.transitions,
                        probability=p.probability, expected_moves=p.expected_moves,
                        seconds=time.perf_counter() - t0,
                        build=p.timings.get("build"), check=p.timings.get("check"),
                        lexicographic=sum(p.timings.get(k, 0.0) for k in
                                          ("sub_mdp", "expected_moves", "policy")),
                    )  # fmt: skip
                except EngineError as exc:
                    row.update(status=f"failed: {str(exc)[:80]}", seconds=time.perf_counter() - t0)
                    stopped[enc] = "time limit" if "time-out" in str(exc) else "failure"
            rows.append(row)
            print(_line(row), flush=True)
    return rows


def _line(r: dict[str, Any]) -> str:
    if r["status"] != "ok":
        return f"{r['size']:>9} {r['route']:>5} {r['encoding']:>8}  {r['status']}"
    return (
        f"{r['size']:>9} {r['route']:>5} {r['encoding']:>8} {r['states']:>10,} "
        f"{r['transitions']:>12,} {r['build']:>8.2f} {r['check']:>7.2f} "
        f"{r['lexicographic']:>7.2f} {r['seconds']:>8.2f}  P={r['probability']:.6f}"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="6,10,16,24,32,48")
    ap.add_argument("--limit", type=float, default=120.0, help="seconds per case")
    ap.add_argument("--max-states", type=int, default=5_000_000)
    ap.add_argument("--json", type=Path, default=HERE / "results" / "bench_stochastic.json")
    args = ap.parse_args(argv)
    print(f"{'world':>9} {'route':>5} {'encoding':>8} {'states':>10} {'transitions':>12} "
          f"{'build s':>8} {'Pmax s':>7} {'lex s':>7} {'total s':>8}")  # fmt: skip
    rows = run([int(s) for s in args.sizes.split(",")], args.limit, args.max_states)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"machine": platform.platform(), "python": sys.version,
                                     "limit_s": args.limit, "max_states": args.max_states,
                                     "cases": rows}, indent=1))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
