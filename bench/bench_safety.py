"""The guarantee in the scene, at scale: `bash run bench --safety [--worlds N]`.

Two sections, both measured from the simulator's own records (`trajectory.jsonl`),
never from the plan:

1. **Random worlds** (`verifly.testing.worlds`, seeds 0..N-1, default 300), each planned
   and flown on the plain, battery, known-drone and wind routes, un-paced in the built-in
   simulator. Printed: worlds and flights flown, goals, unreachable worlds, collisions,
   unsafe audits, the smallest clearance less the drone's radius, the worst tracking error.
2. **Tracking at full speed**: the worst distance from the flown trajectory to its
   certified segments, threaded and paced as `verifly fly` flies, through turns
   (`fine_corner`, and random worlds at every grid step from 25 to 200 cm), segment
   preemption and braking (`demo_fly`: a wall appears ahead), and in the simulator's
   continuous gusts (`[sim.wind]`, as `--gusts physics` flies them).

Flights run on two worker processes (the machines here have two cores).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "src"))

_engine: Any = None


def _fly_world(job: tuple[int, str]) -> dict[str, Any]:
    from verifly.engines.resolve import make_engine
    from verifly.testing.worlds import fly_builtin, load_safety_world

    global _engine
    if _engine is None:
        _engine = make_engine("storm")
    from verifly.worldbuild import world_for

    seed, route = job
    sc = load_safety_world(seed, route)
    if sc is None:
        return {"seed": seed, "route": route, "outcome": "invalid"}
    drifts: list[Any] = []
    with tempfile.TemporaryDirectory(prefix="verifly-safety-") as tmp:
        r = fly_builtin(sc, Path(tmp), _engine, seed=seed, drift_log=drifts)
    audit = r.audit or {}
    world = world_for(sc)
    if any(not world.is_free(actual) for _h, _i, actual in drifts):
        # The model's own drift into a box or off the grid: a crash its probability counts.
        return {"seed": seed, "route": route, "outcome": "model_crash", "unsafe": False,
                "clearance_m": None, "tracking_m": None, "radius_m": sc.sim.drone_radius / 100,
                "alpha": sc.discretization_factor}  # fmt: skip
    return {
        "seed": seed, "route": route, "outcome": r.outcome, "alpha": sc.discretization_factor,
        "radius_m": sc.sim.drone_radius / 100.0, "clearance_m": r.min_clearance_m,
        "tracking_m": r.max_tracking_error_m, "unsafe": bool(audit.get("unsafe")),
    }  # fmt: skip


def _fly_paced(job: tuple[str, dict[str, Any]]) -> dict[str, Any]:
    """One threaded, paced flight as `verifly fly` flies it; its tracking figures."""
    from verifly.controller import MissionOptions, client_factory, run_mission
    from verifly.engines.resolve import make_engine
    from verifly.scenario import load_scenario, scenario_from_dict
    from verifly.scenarios import resolve
    from verifly.sim import Scene, Simulator

    label, spec = job
    if "bundled" in spec:
        sc = load_scenario(resolve(spec["bundled"]))
    else:
        sc = scenario_from_dict(spec["data"], source=label)
    speed = spec.get("clock_speed", 10.0)
    with tempfile.TemporaryDirectory(prefix="verifly-track-") as tmp:
        sim = Simulator(Scene.from_scenario(sc), port=0, clock_speed=speed, out_dir=Path(tmp))
        sim.start()
        try:
            r = run_mission(
                sc, client_factory=client_factory("127.0.0.1", sim.port),
                engine=make_engine("storm"), out_dir=Path(tmp),
                options=MissionOptions(clock_speed=speed, figure=False, trajectory_from_sim=True),
            )  # fmt: skip
        finally:
            sim.stop()
    return {
        "case": label, "outcome": r.outcome, "tracking_m": r.max_tracking_error_m,
        "tolerance_m": r.tracking_tolerance_m, "clearance_m": r.min_clearance_m,
        "radius_m": sc.sim.drone_radius / 100.0, "alpha": sc.discretization_factor,
        "unsafe": bool((r.audit or {}).get("unsafe")),
    }  # fmt: skip


def _tracking_jobs(per_alpha: int) -> list[tuple[str, dict[str, Any]]]:
    from verifly.testing.worlds import ALPHAS, load_safety_world, safety_world

    jobs: list[tuple[str, dict[str, Any]]] = [
        ("fine_corner (turns, 50 cm)", {"bundled": "fine_corner"}),
        ("edge_wall (turns, climb)", {"bundled": "edge_wall"}),
        ("demo_fly (preempt, braking)", {"bundled": "demo_fly"}),
    ]
    seed = 10_000
    for alpha in ALPHAS:
        found = 0
        while found < per_alpha and seed < 20_000:
            seed += 1
            data = safety_world(seed, "plain")
            if data["discretization_factor"] != alpha or load_safety_world(seed) is None:
                continue
            found += 1
            sc = load_safety_world(seed)
            assert sc is not None
            data = {**data, "objects": [
                {"name": o.name, "min": list(o.min), "max": list(o.max)} for o in sc.objects
            ]}  # fmt: skip
            jobs.append((f"random {alpha:g} cm #{seed}", {"data": data}))
            gusty = {**data, "sim": {**data["sim"], "wind": {"gust": 2.0, "seed": seed}}}
            jobs.append((f"random {alpha:g} cm #{seed}, gusts 2 m/s", {"data": gusty}))
    return jobs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=300, help="random worlds (seeds 0..N-1)")
    ap.add_argument("--per-alpha", type=int, default=2, help="paced worlds per grid step")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=Path, default=HERE / "results" / "safety.json")
    args = ap.parse_args(argv)
    from verifly.discovery import TRACKING_TOLERANCE_CM
    from verifly.testing.worlds import ROUTES

    t0 = time.monotonic()
    ctx = mp.get_context("forkserver")  # not daemonic: Storm starts a child of its own
    jobs = [(seed, route) for seed in range(args.worlds) for route in ROUTES]
    with ProcessPoolExecutor(args.workers, mp_context=ctx) as pool:
        flights = []
        for f in pool.map(_fly_world, jobs, chunksize=4):
            flights.append(f)
            if len(flights) % 100 == 0:
                bad = sum(x["outcome"] == "collision" or x.get("unsafe", False) for x in flights)
                print(f"  ... {len(flights)} of {len(jobs)} flights, {bad} collisions or "
                      f"unsafe, {time.monotonic() - t0:.0f} s", file=sys.stderr, flush=True)  # fmt: skip
        paced = list(pool.map(_fly_paced, _tracking_jobs(args.per_alpha)))
    wall = time.monotonic() - t0
    flown = [f for f in flights if f["outcome"] != "invalid"]
    outcomes = Counter(f["outcome"] for f in flown)
    margins = [f["clearance_m"] - f["radius_m"] for f in flown if f["clearance_m"] is not None]
    tracks = [f["tracking_m"] for f in flown if f["tracking_m"] is not None]
    worst = max(flown, key=lambda f: f["tracking_m"] or 0.0) if flown else None
    print(f"safety: {args.worlds} random worlds x {len(ROUTES)} routes, {wall:.0f} s wall")
    known = ("goal", "unreachable", "model_crash", "collision", "unsafe")
    other = {k: v for k, v in outcomes.items() if k not in known}
    print(f"  flights flown            {len(flown)} ({outcomes.get('goal', 0)} at the goal, "
          f"{outcomes.get('unreachable', 0)} in unreachable worlds, "
          f"{outcomes.get('model_crash', 0)} wind flights a drift ended in a crash the model "
          f"counts; {len(flights) - len(flown)} not valid scenarios)")  # fmt: skip
    print(f"  collisions               {outcomes.get('collision', 0)}")
    print(f"  unsafe audits            {sum(f['unsafe'] for f in flown)}")
    print(f"  other outcomes           {sum(other.values())} {dict(other) if other else ''}")
    if margins:
        print(f"  minimum clearance        {min(margins):+.3f} m beyond the drone's radius")
    if tracks and worst is not None:
        print(f"  worst tracking error     {max(tracks) * 100:.1f} cm (seed {worst['seed']} "
              f"{worst['route']}, {worst['alpha']:g} cm grid), tolerance "
              f"{TRACKING_TOLERANCE_CM:g} cm")  # fmt: skip
    print("\ntracking at full speed (threaded, paced, 10x):")
    for p in paced:
        t, tol = p["tracking_m"], p.get("tolerance_m")
        shown = "-" if t is None else f"{t * 100:5.1f} cm"
        limit = "" if tol is None else f" (tolerance {tol * 100:.0f} cm)"
        print(f"  {p['case']:<40} {p['outcome']:<12} tracking {shown}{limit}")
    measured = [p["tracking_m"] for p in paced if p["tracking_m"] is not None]
    calm = [
        p["tracking_m"] for p in paced if p["tracking_m"] is not None and "gust" not in p["case"]
    ]
    if measured:
        print(f"  worst: {max(calm) * 100:.1f} cm calm, {max(measured) * 100:.1f} cm in gusts; "
              f"tolerance {TRACKING_TOLERANCE_CM:g} cm")  # fmt: skip
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"flights": flights, "paced": paced, "wall_s": wall}, indent=1))
    over = [p for p in paced if p["tracking_m"] is not None and p["tracking_m"] > p["tolerance_m"]]
    print(f"  over their tolerance: {len(over)} of {len(paced)}")
    print(f"\nwrote {args.json}")
    bad = outcomes.get("collision", 0) + sum(f["unsafe"] for f in flown)
    bad += sum(p["outcome"] == "collision" or p["unsafe"] for p in paced)
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
