"""The planning benchmark: every route to a certified path, on the same worlds, in one run.

    python bench/run.py [--quick] [--repeat N] [--json FILE] [--worlds demo,200x200x50,400x400x60]
                        [--methods M,...] [--limit SECONDS] [--flight on|off|only]
    bash run bench [same options]

Worlds (`--worlds`): ``demo`` is the shipped demo scenario (the seed's tower) plus 40
seeded random boxes; ``demo0`` is the scenario alone; ``WxDxH`` (with
options like ``:boxes=120:seed=3``) is a seeded random world from `bench/worlds.py`.
``:wall=1`` adds a wall across the middle that the drone must climb over, so the
shortest path is longer than the L1 distance (the random worlds alone all have straight-line
optima, where the explicit route's lower bound is free; see `verifly.engines.storm.explicit`).

Methods, each timed from a World to a certified path (nothing cached between runs):

* ``bfs``: the baseline, a numpy BFS wavefront from the goal that stops at the start,
  and the path down it (`verifly.wavefront.wavefront_path`); no model checker, no
  certificate. ``bfs-full``: the same wavefront over every free point (the distance
  field: a plain numpy breadth-first wavefront), then the path.
* ``explicit``: `ExplicitStormEngine` (corridor; lower bound by Storm or by the potential
  check, whichever `lower="auto"` picks), ``explicit-storm`` / ``explicit-potential``
  force one of the two, ``explicit-full`` gives Storm the whole model (value iteration
  over the grid).
* ``planner-explicit``: verifly's planner end to end, `planning.plan(encoding="explicit")`:
  the explicit route plus writing the lean PRISM file, returning a `Plan`.
* ``storm-lean``, ``storm-seed``: verifly's planner (`planning.plan`) with the Storm engine on
  the PRISM text of each encoding; ``prism-lean``, ``prism-seed`` likewise with PRISM,
  when `prism` runs here.
* replanning after one box appears on the current path (a 3x3x3 box around the path's
  middle point; the drone is a quarter of the way along): ``bfs-replan``,
  ``explicit-replan`` (re-check the old path against the new mask, then replan reusing
  the last free mask, only the new box rewritten), ``planner-explicit-replan`` and
  ``storm-lean-replan`` (the planner's new-path model, from scratch).

Each (world, method) runs in its own process (so `peak MB` is its own: the process tree's
resident memory sampled every 0.1 s, or `ru_maxrss` if larger; it includes the Python
interpreter, stormpy and the world itself, compare with the ``bfs`` row). Times are
medians over `--repeat` runs; a method whose first run takes longer than 5 s is not
repeated, and one that runs past `--limit` is killed and reported as timed out. Ratios
are to ``bfs`` (``*-replan`` to ``bfs-replan``) of the same world in the same run.
Results go to `--json` (default `bench/results/run.json`) for comparing runs.

``--mission`` runs the mission-model section instead (`bench/mission_bench.py`):
battery and cost areas, a known drone, a probabilistic patrol drone and wind, each on
the explicit route beside Storm on the PRISM text of the same model, in the same run.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # bench/ is not a package

from harness import fmt, make_engine, peak_mb, spawn_case, text_table, timed  # noqa: E402
from verifly.world import Box, World  # noqa: E402
from worlds import DEMO_SCENARIO, load_world  # noqa: E402

DEMO_BOXES = 40
PLAN_METHODS = ["bfs", "bfs-full", "planner-explicit", "explicit", "explicit-potential", "explicit-storm",
                "explicit-full", "storm-lean",
                "storm-seed", "prism-lean", "prism-seed"]  # fmt: skip
REPLAN_METHODS = ["bfs-replan", "explicit-replan", "planner-explicit-replan", "storm-lean-replan"]
QUICK_METHODS = ["bfs", "bfs-full", "planner-explicit", "explicit", "explicit-potential", "explicit-full",
                 "storm-lean", "bfs-replan",
                 "explicit-replan"]  # fmt: skip
# Routes that take minutes and gigabytes on the big worlds (the text routes
# take 30-60 s on 200x200x50 already); run them there only when asked by --methods.
SLOW_ON_BIG = {"explicit-full", "explicit-storm", "storm-lean", "storm-seed", "prism-lean",
               "prism-seed", "storm-lean-replan"}  # fmt: skip
BIG_POINTS = 3_000_000

TARGETS = [
    # (world, method, seconds, MB, what)
    ("demo", "planner-explicit", 0.1, None, "demo world certified plan <= 0.1 s end to end"),
    ("demo", "explicit-replan", 0.05, None, "replan after a blocking box <= 50 ms"),
    ("200x200x50", "planner-explicit", 2.0, 2048, "200 x 200 x 50 <= 2 s and <= 2 GB"),
    ("400x400x60", "planner-explicit", 15.0, 12288, "400 x 400 x 60 plans, <= 15 s and <= 12 GB"),
]


# -- worlds ------------------------------------------------------------------------------
def demo_world(boxes: int = DEMO_BOXES, seed: int = 0) -> World:
    """The demo scenario plus `boxes` seeded random boxes; start and goal stay connected."""
    from verifly.scenario import load_scenario
    from verifly.wavefront import wavefront_path

    base = World.from_scenario(load_scenario(DEMO_SCENARIO))
    w, d, h = base.shape
    a = base.grid.alpha
    for attempt in range(100):
        rng = np.random.default_rng(seed * 1000 + attempt)
        world = base.copy()
        for _ in range(boxes):
            size = rng.integers((2, 2, 2), (9, 9, h - 4), endpoint=True)
            lo = [int(rng.integers(0, max(1, n - s))) for n, s in zip((w, d, h), size, strict=True)]
            lo[2] = 0 if rng.random() < 0.6 else lo[2]
            mn = tuple(base.grid.origin[k] + (lo[k] + 0.25) * a for k in range(3))
            mx = tuple(base.grid.origin[k] + (lo[k] + size[k] - 0.25) * a for k in range(3))
            world.add_object(Box(mn, mx))  # type: ignore[arg-type]
        s, g = world.start_index, world.goal_index
        if wavefront_path(world.blocked, s, g) is not None:
            return world
    raise RuntimeError("no connected demo world")


def add_wall(world: World) -> None:
    """A wall half-way from start to goal (one x, every y) up to 3 points below the top.

    Start and goal stay free and connected, but the drone must climb over: the shortest
    path is then longer than the L1 distance, so no lower bound comes for free.
    """
    w, d, h = world.shape
    a, o = world.grid.alpha, world.grid.origin
    x = (world.start_index[0] + world.goal_index[0]) // 2
    lo = (o[0] + (x - 0.25) * a, o[1] - a, o[2] - a)
    hi = (o[0] + (x + 0.25) * a, o[1] + d * a, o[2] + (h - 5 + 0.25) * a)
    world.add_object(Box(lo, hi), name="bench_wall")  # type: ignore[arg-type]


def make_world(spec: str) -> World:
    name, *opts = spec.split(":")
    kw = {k: int(v) for k, _, v in (o.partition("=") for o in opts)}
    wall = kw.pop("wall", 0)
    if name == "demo":
        world = demo_world(kw.get("boxes", DEMO_BOXES), kw.get("seed", 0))
    elif name == "demo0":
        world = load_world("demo")
    else:
        world = load_world(":".join([name] + [f"{k}={v}" for k, v in kw.items()]))
    if wall:
        add_wall(world)
    return world


def blocking_box(
    world: World, path: list[tuple[int, int, int]]
) -> tuple[Box, tuple[int, int, int]]:
    """A 3x3x3 box on the path's middle, and the drone's point a quarter of the way along.

    The box is moved along the path until it covers neither the drone nor the goal.
    """
    here = path[len(path) // 4]
    a = world.grid.alpha
    for k in range(len(path) // 2, len(path) - 1):
        centre = world.grid.point(path[k])
        box = Box(tuple(c - 0.25 * a for c in centre), tuple(c + 0.25 * a for c in centre))  # type: ignore[arg-type]
        rng = world.grid.box_range(world.inflate(box))
        assert rng is not None
        inside = [
            all(lo <= c <= hi for c, lo, hi in zip(p, *rng, strict=True)) for p in (here, path[-1])
        ]
        if not any(inside):
            return box, here
    raise RuntimeError("path too short to block")


# -- one case, in its own process ----------------------------------------------------------
def run_case(spec: str, method: str, repeat: int, limit: float) -> dict[str, Any]:
    """One (world, method): medians, model size, path length, certificate, own peak memory."""
    if spec.startswith("mission:"):
        from mission_bench import run_mission_case

        return run_mission_case(spec, method, repeat, limit)
    from verifly.engines.storm.explicit import ExplicitStormEngine, free_space
    from verifly.wavefront import FreeSpace, bfs, descend, wavefront_path

    world = make_world(spec)
    start, goal = world.start_index, world.goal_index
    out: dict[str, Any] = {"world": spec, "method": method, "shape": list(world.shape)}
    if method.endswith("-numpy"):  # the same route with every search in numpy layers
        import verifly.wavefront

        verifly.wavefront.COMPILED_FROM = 1 << 62
        method = method.removesuffix("-numpy")
    out["free_points"] = int((~world.blocked).sum())
    replan = method.endswith("-replan")
    base = method.removesuffix("-replan")
    here = start
    before: Any = None
    if replan:
        path0 = wavefront_path(world.blocked, start, goal)
        assert path0 is not None
        box, here = blocking_box(world, path0)
        if base == "explicit":
            before = ExplicitStormEngine().solve_world(world)
            assert before.path, "no initial plan"
            box, here = blocking_box(world, before.path)
        world.add_object(box, name="bench_blocker")
        out["replan_from"] = list(here)
    states = transitions = None
    extra: dict[str, Any] = {}
    if base == "bfs":
        times, path = timed(lambda: wavefront_path(world.blocked, here, goal), repeat)
        length = None if path is None else len(path) - 1
    elif base == "bfs-full":

        def full_field() -> list[int] | None:
            space = FreeSpace.from_blocked(world.blocked)
            to_goal = bfs(space, space.flat(goal))
            return (
                None if to_goal[space.flat(here)] < 0 else descend(space, to_goal, space.flat(here))
            )

        times, flats = timed(full_field, repeat)
        length = None if flats is None else len(flats) - 1
    elif base.startswith("explicit"):
        kw: dict[str, Any] = {}
        if base == "explicit-full":
            kw["method"] = "full"
        elif base in ("explicit-storm", "explicit-potential"):
            kw["lower"] = base.split("-")[1]
        engine = ExplicitStormEngine(**kw)
        if replan:
            assert before is not None and before.space is not None
            old_path = before.path

            def once() -> Any:
                prev = copy.copy(before)
                prev.space = FreeSpace(before.space.shape, before.space.free.copy(),
                                       before.space.strides, before.space.offsets)  # fmt: skip
                # Re-check the old path on the updated mask, then replan from the drone.
                space = free_space(world, prev)
                flats = np.array([space.flat(p) for p in old_path])
                blocked_at = (
                    int(np.argmin(space.free[flats])) if not space.free[flats].all() else None
                )
                result = engine.solve_world(world, start=here, previous=prev)
                result.message = f"old path blocked at point {blocked_at}"
                return result

            times, result = timed(once, repeat)
        else:
            times, result = timed(lambda: engine.solve_world(world, timeout=limit), repeat)
        length = len(result.path) - 1 if result.path else None
        states, transitions = result.states, result.transitions
        extra["precision"] = result.precision
        extra["certificate"] = {k: v for k, v in result.certificate.items() if k != "bounds"}
        extra["phases"] = {k: round(v, 5) for k, v in result.timings.items()}
        extra["message"] = result.message
    else:
        from verifly.planning import plan as plan_world

        engine_name, encoding = base.split("-", 1)
        if engine_name == "planner":  # planner-explicit: plan(..., encoding="explicit")
            engine_name = "storm"
        engine = make_engine(engine_name)

        def once() -> Any:
            with tempfile.TemporaryDirectory(prefix="verifly-bench-") as tmp:
                return plan_world(world, None, engine, start=here if replan else None,
                                  encoding=encoding, workdir=Path(tmp), timeout=limit)  # fmt: skip

        times, plan = timed(once, repeat)
        length, states, transitions = plan.length, plan.states, plan.transitions
        extra["precision"] = plan.precision
        extra["phases"] = {k: round(float(v), 5) for k, v in plan.timings.items()}
        if "; lower bound " in plan.precision:  # the explicit route's certificate
            method = plan.precision.split("; lower bound ", 1)[1].split(": ", 1)[1].split()[0]
            extra["certificate"] = {"lower_method": "storm" if "Pmax" in method else method}
    out.update(median_s=statistics.median(times), runs=times, length=length, states=states,
               transitions=transitions, peak_mb=peak_mb(), status="ok", **extra)  # fmt: skip
    return out


# -- report --------------------------------------------------------------------------------
def ratios(results: list[dict[str, Any]]) -> None:
    """Add `x_baseline` to each result: its median over its world's BFS (replan: BFS replan)."""
    base = {
        (r["world"], r["method"]): r.get("median_s") for r in results if r.get("status") == "ok"
    }
    for r in results:
        ref = base.get((r["world"], "bfs-replan" if r["method"].endswith("-replan") else "bfs"))
        if r.get("median_s") is not None and ref:
            r["x_baseline"] = r["median_s"] / ref


def table(results: list[dict[str, Any]]) -> str:
    head = ["world", "method", "median s", "runs", "states", "transitions", "length",
            "peak MB", "x BFS", "lower bound by / status"]  # fmt: skip
    rows = [head]
    for r in results:
        cert = r.get("certificate") or {}
        note = r.get("status", "")
        if note == "ok":
            note = str(cert.get("lower_method") or cert.get("method") or "")
            if r["method"].startswith(("storm", "prism")):
                note = "engine's own (whole model)"
            if r["method"].startswith("bfs"):
                note = "none (baseline, not certified)"
        rows.append([
            r["world"], r["method"], fmt(r.get("median_s"), ".4f"), fmt(len(r.get("runs", [])) or None),
            fmt(r.get("states"), ","), fmt(r.get("transitions"), ","), fmt(r.get("length")),
            fmt(r.get("peak_mb"), ".0f"), fmt(r.get("x_baseline"), ".1f"), note,
        ])  # fmt: skip
    return text_table(rows)


def targets(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The planning targets against this run's medians (only for worlds that were run)."""
    by = {(r["world"], r["method"]): r for r in results}
    out = []
    for world, method, secs, mb, what in TARGETS:
        r = by.get((world, method))
        if r is None:
            continue
        ok = (
            r.get("status") == "ok" and r["median_s"] <= secs and (mb is None or r["peak_mb"] <= mb)
        )
        got = f"{r.get('median_s', float('nan')):.4f} s, {r.get('peak_mb', float('nan')):.0f} MB"
        out.append({"target": what, "met": ok, "got": got})
    names = (
        "planner-explicit",
        "explicit-potential",
        "bfs",
        "bfs-full",
        "prism-lean",
        "prism-seed",
    )
    demo = {m: by.get(("demo", m)) for m in names}

    def median(m: str) -> float | None:
        r = demo.get(m)
        return r.get("median_s") if r and r.get("status") == "ok" else None

    for m in ("planner-explicit", "explicit-potential"):
        for b in ("bfs", "bfs-full"):
            if median(m) and median(b):
                x = median(m) / median(b)  # type: ignore[operator]
                what = f"demo {m} within 6 x of the {b} baseline"
                out.append({"target": what, "met": x <= 6.0, "got": f"{x:.1f} x"})
    if median("planner-explicit"):
        prism = [median(m) for m in ("prism-lean", "prism-seed") if median(m)]
        what = "demo >= 10 x faster than PRISM"
        if prism:
            x = min(prism) / median("planner-explicit")  # type: ignore[operator, type-var]
            out.append({"target": what, "met": x >= 10, "got": f"{x:.1f} x"})
        else:
            out.append({"target": what, "met": None, "got": "PRISM not run (not on PATH)"})
    return out


def choose(
    worlds: list[str], wanted: list[str] | None, quick: bool
) -> tuple[list[tuple[str, str]], list[str]]:
    """The (world, method) cases to run, and a note for each left out."""
    from verifly.engines.prism.engine import PrismEngine

    prism_ok, prism_why = PrismEngine().available()
    cases, notes = [], []
    for spec in worlds:
        methods = wanted or (QUICK_METHODS if quick else PLAN_METHODS + REPLAN_METHODS)
        if spec.startswith("mission:"):
            from mission_bench import MISSION_METHODS

            methods = [m for m in (wanted or MISSION_METHODS) if m in MISSION_METHODS]
        big = (
            int(np.prod([int(v) for v in spec.split(":")[0].split("x")])) >= BIG_POINTS
            if "x" in spec
            else False
        )
        for m in methods:
            if m.startswith("prism") and not prism_ok:
                notes.append(f"{spec} {m}: skipped, {prism_why}")
            elif big and m in SLOW_ON_BIG and not wanted:
                notes.append(f"{spec} {m}: skipped on a world this big (ask with --methods)")
            else:
                cases.append((spec, m))
    return cases, notes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--quick", action="store_true", help="demo world only, the main methods, 3 runs"
    )
    ap.add_argument(
        "--repeat", type=int, default=None, help="runs per case (median; default 5, quick 3)"
    )
    ap.add_argument("--json", type=Path, default=HERE / "results" / "run.json")
    ap.add_argument("--worlds", default=None, help="comma-separated world specs")
    ap.add_argument("--methods", default=None, help="comma-separated methods (default: all)")
    ap.add_argument("--limit", type=float, default=120.0, help="seconds per planning run")
    ap.add_argument(
        "--mission",
        action="store_true",
        help="the mission-model section: its worlds, explicit beside the text route",
    )
    ap.add_argument("--case", nargs=2, metavar=("WORLD", "METHOD"), help=argparse.SUPPRESS)
    ap.add_argument(
        "--flight", choices=("on", "off", "only"), default="on",
        help="the flight section (bench_flight.py): after planning, skipped, or alone",
    )  # fmt: skip
    ap.add_argument(
        "--safety", action="store_true",
        help="the guarantee in the scene (bench_safety.py): random worlds flown and audited",
    )  # fmt: skip
    ap.add_argument(
        "--scale", action="store_true",
        help="city scale (bench_scale.py): start-up, kilometre worlds, compiled vs numpy search",
    )  # fmt: skip
    args, rest = ap.parse_known_args(argv)
    if args.scale:
        from bench_scale import main as scale_main

        extra = ["--repeat", str(args.repeat)] if args.repeat else []
        return int(scale_main(rest + extra + (["--quick"] if args.quick else [])))
    if args.safety:
        from bench_safety import main as safety_main

        return int(safety_main((["--worlds", args.worlds] if args.worlds else []) + rest))
    if rest:
        ap.error(f"unrecognized arguments: {' '.join(rest)}")
    repeat = args.repeat or (3 if args.quick else 5)
    if args.case:
        print(json.dumps(run_case(args.case[0], args.case[1], repeat, args.limit)))
        return 0
    if args.flight == "only":
        return flight_section(args.quick)
    default = "demo,demo:wall=1,200x200x50,200x200x50:wall=1,400x400x60,400x400x60:wall=1"
    worlds_arg = args.worlds or ("demo,demo:wall=1" if args.quick else default)
    if args.mission:
        from mission_bench import MISSION_WORLDS

        worlds_arg = args.worlds or ",".join(MISSION_WORLDS)
    worlds = [w for w in worlds_arg.split(",") if w]
    wanted = [m for m in args.methods.split(",") if m] if args.methods else None
    cases, notes = choose(worlds, wanted, args.quick)
    results = []
    for spec, method in cases:
        print(f"... {spec} {method}", file=sys.stderr, flush=True)
        budget = args.limit * min(repeat, 3) + 120.0  # world generation and imports on top
        results.append(
            spawn_case(Path(__file__).resolve(), spec, method, repeat, args.limit, budget)
        )
    plain = [r for r in results if not r["world"].startswith("mission:")]
    mission = [r for r in results if r["world"].startswith("mission:")]
    checked: list[dict[str, Any]] = []
    if plain:
        ratios(plain)
        print(table(plain))
        checked += targets(plain)
    for note in notes:
        print(f"  {note}")
    if checked:
        print("\ntargets:")
        for t in checked:
            mark = {True: "met", False: "NOT met", None: "n/a"}[t["met"]]
            print(f"  [{mark}] {t['target']}: {t['got']}")
    if mission:
        import mission_bench

        mission_bench.ratios(mission)
        print("\nmission models: explicit route beside Storm on the PRISM text")
        print(mission_bench.table(mission))
        done = mission_bench.targets(mission)
        print("\nmission-model targets:")
        for t in done:
            print(f"  [{'met' if t['met'] else 'NOT met'}] {t['target']}: {t['got']}")
        checked += done
    report = {
        "repeat": repeat,
        "limit_s": args.limit,
        "python": sys.version.split()[0],
        "machine": platform.platform(),
        "cpus": os.cpu_count(),
        "load_avg": os.getloadavg(),
        "notes": notes,
        "targets": checked,
        "results": results,
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2), encoding="utf-8")
    print(f"\nwrote {args.json}")
    return flight_section(args.quick) if args.flight == "on" else 0


def flight_section(quick: bool) -> int:
    """Mission time vs the minimum-time bound (bench_flight.py, its own JSON)."""
    from bench_flight import main as flight_main

    return int(flight_main(["--repeat", "1", "--drops", "0"] if quick else []))


if __name__ == "__main__":
    raise SystemExit(main())
