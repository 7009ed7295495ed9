"""Benchmark path planning: each encoding and engine against a plain BFS on the grid.

    python bench/bench_plan.py [--repeat N] [--json FILE] [--worlds demo,200x200x50]
                               [--limit SECONDS] [--engines storm,prism] [--encodings seed,lean]

Every case (world x method) runs in its own Python process, so its peak memory is its
own (the process tree's resident memory, sampled every 0.1 s, so that Storm's forkserver
child and PRISM's JVM count; or the case's `ru_maxrss` if larger), and so a case that
runs past its time budget can be killed and reported as timed out rather than hanging
the benchmark. Times are medians over `--repeat` runs inside that process.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from harness import fmt, make_engine, peak_mb, spawn_case, text_table  # noqa: E402

METHODS_BASE = ["bfs"]


def run_case(world_spec: str, method: str, repeat: int, limit: float) -> dict[str, Any]:
    """One case in this process: returns medians, model size, path length and peak memory."""
    from worlds import bfs_length, load_world

    world = load_world(world_spec)
    start, goal = world.start_index, world.goal_index
    out: dict[str, Any] = {"world": world_spec, "method": method, "shape": list(world.shape)}
    out["free_points"] = int((~world.blocked).sum())
    totals: list[float] = []
    builds: list[float] = []
    checks: list[float] = []
    if method == "bfs":
        for _ in range(repeat):
            t = time.perf_counter()
            length = bfs_length(world.blocked, start, goal)
            totals.append(time.perf_counter() - t)
        out.update(length=length, reachable=length is not None, states=out["free_points"])
        out["transitions"] = None
    else:
        engine_name, encoding = method.split("-", 1)
        from verifly.planning import plan as plan_world

        planner_engine = make_engine(engine_name)
        plan = None
        for _ in range(repeat):
            with tempfile.TemporaryDirectory(prefix="verifly-bench-") as tmp:
                t = time.perf_counter()
                plan = plan_world(
                    world,
                    None,
                    planner_engine,
                    encoding=encoding,
                    workdir=Path(tmp),
                    timeout=limit,
                )
                wall = time.perf_counter() - t
            timings = dict(getattr(plan, "timings", {}) or {})
            totals.append(wall)
            if "build" in timings:
                builds.append(float(timings["build"]))
            if "check" in timings:
                checks.append(float(timings["check"]))
        assert plan is not None
        out.update(
            reachable=bool(plan.reachable),
            length=plan.length,
            states=plan.states,
            transitions=plan.transitions,
        )
    out["median_s"] = statistics.median(totals)
    out["build_s"] = statistics.median(builds) if builds else None
    out["check_s"] = statistics.median(checks) if checks else None
    out["runs"] = totals
    out["peak_mb"] = peak_mb()
    out["status"] = "ok"
    return out


def table(results: list[dict[str, Any]]) -> str:
    """The results as a fixed-width table, with each method's time as a multiple of BFS."""
    base = {r["world"]: r for r in results if r["method"] == "bfs" and r.get("status") == "ok"}
    head = ["world", "method", "median s", "build s", "check s", "states", "transitions",
            "length", "peak MB", "x BFS", "status"]  # fmt: skip
    rows = [head]
    for r in results:
        b = base.get(r["world"])
        ratio = None
        if b and r.get("median_s") is not None and b["median_s"] > 0:
            ratio = r["median_s"] / b["median_s"]
        length = r.get("length")
        if b and length is not None and b.get("length") is not None and length != b["length"]:
            length = f"{length} (BFS {b['length']})"
        rows.append([
            r["world"], r["method"], fmt(r.get("median_s"), ".3f"), fmt(r.get("build_s"), ".3f"),
            fmt(r.get("check_s"), ".3f"), fmt(r.get("states"), ","),
            fmt(r.get("transitions"), ","), fmt(length), fmt(r.get("peak_mb"), ".0f"),
            fmt(ratio, ".1f"), r.get("status", ""),
        ])  # fmt: skip
    return text_table(rows)


def methods(engines: list[str], encodings: list[str]) -> tuple[list[str], list[str]]:
    """The methods to run, and a note for each engine left out (and why)."""
    chosen = list(METHODS_BASE)
    skipped = []
    for eng in engines:
        if eng == "prism":
            from verifly.engines.prism.engine import PrismEngine

            ok, why = PrismEngine().available()
            if not ok:
                skipped.append(f"prism: {why}")
                continue
        chosen += [f"{eng}-{enc}" for enc in encodings]
    return chosen, skipped


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per case (median reported)")
    ap.add_argument("--json", type=Path, default=HERE / "results" / "bench_plan.json")
    ap.add_argument("--worlds", default="demo,200x200x50", help="comma-separated world specs")
    ap.add_argument("--engines", default="storm,prism")
    ap.add_argument("--encodings", default="seed,lean")
    ap.add_argument("--limit", type=float, default=300.0, help="seconds per planning run")
    ap.add_argument("--case", nargs=2, metavar=("WORLD", "METHOD"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)

    if args.case:
        print(json.dumps(run_case(args.case[0], args.case[1], args.repeat, args.limit)))
        return 0

    worlds = [w for w in args.worlds.split(",") if w]
    chosen, skipped = methods(args.engines.split(","), args.encodings.split(","))
    for note in skipped:
        print(f"skipped {note}", file=sys.stderr)
    results = []
    for world in worlds:
        for method in chosen:
            print(f"... {world} {method}", file=sys.stderr, flush=True)
            budget = args.limit * args.repeat + 60.0  # world generation and imports on top
            results.append(spawn_case(Path(__file__).resolve(), world, method, args.repeat,
                                      args.limit, budget))  # fmt: skip
    print(table(results))
    report = {
        "repeat": args.repeat,
        "limit_s": args.limit,
        "skipped": skipped,
        "python": sys.version.split()[0],
        "machine": platform.platform(),
        "cpus": os.cpu_count(),
        "results": results,
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2), encoding="utf-8")
    print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
