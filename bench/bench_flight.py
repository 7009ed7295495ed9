"""Flight at the mission's speed: mission time against the minimum-time bound.

    python bench/bench_flight.py [--repeat N] [--drops N] [--clock X] [--json FILE]
    bash run bench            # the planning benchmark, then this section (--repeat 1)

For every bundled scenario it flies the mission in the built-in simulator (over
loopback, the real controller) and prints the simulated mission time (take-off to
arrival), the average speed, the minimum-time bound of the flown path at the vehicle's
limits (`verifly.controller.flight.path_min_time`: a trapezoidal or triangular profile
per straight segment, through each turn at no more than the corner speed) and their
ratio, medians over `--repeat` runs. The same run flies `demo` stop-and-go as well
(`MissionOptions(segments=False)`: one grid move at a time from rest to rest, as the seed
flew): the baseline.
Timed plans and policies fly one move per time step by design; their ratio shows the
schedule, not the pilot.

`--drops N` then drops a box at random distances ahead of a drone at full speed, N
seeds (`tests/drop_box.py`, the oracle from the simulator's trajectory), and counts
collisions and stops beyond the braking horizon and inside the braking distance.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

from drop_box import CLOCK as DROP_CLOCK  # noqa: E402  (tests/ is not a package)
from drop_box import fly_drop  # noqa: E402
from verifly.controller import MissionOptions, client_factory, run_mission  # noqa: E402
from verifly.controller.mission import REACTION_WALL  # noqa: E402
from verifly.engines.resolve import make_engine  # noqa: E402
from verifly.planning import Mission  # noqa: E402
from verifly.scenario import load_scenario  # noqa: E402
from verifly.scenarios import resolve  # noqa: E402
from verifly.sim import Scene, Simulator  # noqa: E402

SCENARIOS = ("demo", "demo_fly", "demo_fly_behind", "battery_costs", "known_drone", "wind",
             "prob_drone")  # fmt: skip


def fly_once(name: str, clock: float, segments: bool = True) -> dict[str, Any]:
    """One mission of a bundled scenario; its speed figures from the summary."""
    sc = load_scenario(resolve(name))
    # Timed plans and policies at 10x at most, as their tests fly them (a step's slack).
    speed = clock if Mission.from_scenario(sc).empty else min(clock, 10.0)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        with Simulator(Scene.from_scenario(sc), port=0, clock_speed=speed, out_dir=out) as sim:
            r = run_mission(
                sc,
                client_factory=client_factory("127.0.0.1", sim.port),
                engine=make_engine("storm"),
                out_dir=out,
                options=MissionOptions(
                    clock_speed=speed, trajectory_from_sim=True, segments=segments, figure=False
                ),  # fmt: skip
            )
    return {
        "outcome": r.outcome, "mode": r.mode, "replans": r.replans,
        "mission_time_s": r.mission_time_s, "min_time_bound_s": r.min_time_bound_s,
        "time_ratio": r.time_ratio, "average_speed": r.average_speed,
        "closest_m": r.min_clearance_m, "clock": speed,
    }  # fmt: skip


def _median(runs: list[dict[str, Any]], key: str) -> float | None:
    vals = [r[key] for r in runs if r[key] is not None]
    return statistics.median(vals) if vals else None


def section(repeat: int = 1, drops: int = 0, clock: float = 10.0) -> dict[str, Any]:
    """Fly, print the table, return the figures (for `bench/run.py` and --json)."""
    cases = [(n, True) for n in SCENARIOS] + [("demo", False)]
    rows = []
    for name, segments in cases:
        label = name if segments else f"{name} (stop-and-go)"
        print(f"... flight {label}", file=sys.stderr, flush=True)
        runs = [fly_once(name, clock, segments) for _ in range(repeat)]
        rows.append({"scenario": label, "runs": runs, **{
            k: _median(runs, k) for k in ("mission_time_s", "min_time_bound_s", "time_ratio",
                                          "average_speed", "closest_m")}})  # fmt: skip
    print("\nflight: simulated mission time vs the minimum-time bound of the "
          f"flown path, medians of {repeat}")  # fmt: skip
    print(f"{'scenario':<26}{'mode':<8}{'outcome':<9}{'replans':>8}{'time s':>9}"
          f"{'bound s':>9}{'ratio':>7}{'avg m/s':>9}{'closest m':>11}")  # fmt: skip
    fmt = lambda v, f: "-" if v is None else format(v, f)  # noqa: E731
    for row in rows:
        r0 = row["runs"][0]
        print(f"{row['scenario']:<26}{r0['mode']:<8}{r0['outcome']:<9}{r0['replans']:>8}"
              f"{fmt(row['mission_time_s'], '.2f'):>9}{fmt(row['min_time_bound_s'], '.2f'):>9}"
              f"{fmt(row['time_ratio'], '.2f'):>7}{fmt(row['average_speed'], '.2f'):>9}"
              f"{fmt(row['closest_m'], '.2f'):>11}")  # fmt: skip
    figures: dict[str, Any] = {"flights": rows}
    if drops:
        figures["drops"] = drop_section(drops)
    return figures


def drop_section(n: int) -> dict[str, Any]:
    """N seeds of the drop-box flight; counts by where the box fell."""
    reaction = 0.1 + REACTION_WALL * DROP_CLOCK
    seen = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(n):
            print(f"... drop seed {seed}", file=sys.stderr, flush=True)
            out = Path(tmp) / str(seed)
            out.mkdir()
            seen.append(fly_drop(seed, out, reaction))
    groups = {
        "beyond the horizon": [d for d in seen if d.beyond],
        "between": [d for d in seen if not d.beyond and not d.inside],
        "inside braking distance": [d for d in seen if d.inside],
    }
    print(f"\ndrop a box ahead of a drone at 5 m/s ({n} seeds, clock {DROP_CLOCK:g}): "
          "horizon = v^2/2a + v(poll + reaction), beyond = horizon + 1.5 m grid slack")  # fmt: skip
    print(f"{'where':<26}{'seeds':>6}{'collided':>9}{'stopped before':>16}{'said inside':>12}"
          f"{'braked (hover)':>15}{'min clear m':>12}{'max react s':>12}")  # fmt: skip
    out: dict[str, Any] = {}
    for where, ds in groups.items():
        clear = min((d.clearance for d in ds), default=float("nan"))
        react = max((d.reacted or 0.0 for d in ds), default=float("nan"))
        row = {
            "seeds": len(ds), "collided": sum(d.collided for d in ds),
            "stopped_before": sum(d.stopped_before for d in ds),
            "said_inside": sum(bool(d.inside_said) for d in ds),
            "braked": sum(d.first_command == "hover" for d in ds),
            "min_clearance_m": clear, "max_reaction_s": react,
        }  # fmt: skip
        out[where] = row
        print(f"{where:<26}{row['seeds']:>6}{row['collided']:>9}{row['stopped_before']:>16}"
              f"{row['said_inside']:>12}{row['braked']:>15}{clear:>12.2f}{react:>12.2f}")  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per scenario (median)")
    ap.add_argument("--drops", type=int, default=50, help="drop-box seeds (0: none)")
    ap.add_argument("--clock", type=float, default=10.0, help="the simulator's clock speed")
    ap.add_argument("--json", type=Path, default=HERE / "results" / "flight.json")
    args = ap.parse_args(argv)
    figures = section(args.repeat, args.drops, args.clock)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(figures, indent=2, default=str), encoding="utf-8")
    print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
