"""The mission-model section of `bench/run.py`: each world on two routes.

* ``explicit``: verifly's planner as a user runs it (`planning.plan` with
  `encoding="auto"` and the Storm engine): numpy-built models handed to Storm, the
  PRISM text still written to the run folder.
* ``storm-text``: the same planner on the PRISM text of the same model
  (`encoding="lean"`: Storm parses and builds the text; for wind and the patrol drone
  the policy route on the written model).

Worlds (`mission_worlds.py`): ``mission:battery_costs`` (demo world, battery 120, a
cost area across the route), ``mission:known_drone`` (demo world, a drone crossing the
route at the time the plain plan would be there), ``mission:patrol`` (demo world, a
probabilistic drone on a 40-point route across the way), ``mission:wind50`` and
``mission:wind100`` (10 % perpendicular slip, two walls), ``mission:stochastic32``
(`bench_stochastic.py`'s 32 x 32 x 2 case). Ratios are text over explicit
medians of the same world in the same run.
"""

from __future__ import annotations

import math
import statistics
import tempfile
from pathlib import Path
from typing import Any

import mission_worlds
from harness import fmt, peak_mb, text_table, timed

MISSION_WORLDS = ["mission:battery_costs", "mission:known_drone", "mission:patrol",
                  "mission:stochastic32", "mission:wind50", "mission:wind100"]  # fmt: skip
MISSION_METHODS = ["explicit", "storm-text"]
TARGETS = [
    ("mission:battery_costs", 0.1, "demo world + battery 120 + cost area <= 0.1 s"),
    ("mission:known_drone", 0.5, "demo world + known drone (time-expanded) <= 0.5 s"),
    ("mission:patrol", 5.0, "demo world + probabilistic patrol drone (40 points) <= 5 s"),
    ("mission:stochastic32", 0.5, "bench_stochastic 32 x 32 x 2 <= 0.5 s"),
    ("mission:wind50", 0.5, "wind 10 % slip, 50^3, two walls <= 0.5 s"),
    ("mission:wind100", 3.0, "wind 10 % slip, 100^3, two walls <= 3 s"),
]


def make(spec: str) -> tuple[Any, Any]:
    """(World, Scenario) of a `mission:NAME` spec."""
    name = spec.removeprefix("mission:")
    return mission_worlds.WORLDS[name]()


def run_mission_case(spec: str, method: str, repeat: int, limit: float) -> dict[str, Any]:
    """One (mission world, route): medians and what the plan says."""
    from verifly import planning
    from verifly.engines.storm.engine import StormEngine

    world, scenario = make(spec)
    features = planning.Mission.from_scenario(scenario)
    encoding = "auto" if method == "explicit" else "lean"
    engine = StormEngine()

    def once() -> Any:
        with tempfile.TemporaryDirectory(prefix="verifly-bench-") as tmp:
            return planning.plan(world.copy(), features, engine=engine, workdir=Path(tmp),
                                timeout=limit, encoding=encoding)  # fmt: skip

    times, plan = timed(once, repeat)
    out: dict[str, Any] = {
        "world": spec,
        "method": method,
        "shape": list(world.shape),
        "median_s": statistics.median(times),
        "runs": times,
        "states": plan.states,
        "transitions": plan.transitions,
        "length": plan.length,
        "peak_mb": peak_mb(),
        "status": "ok",
        "precision": plan.precision,
        "phases": {k: round(float(v), 5) for k, v in plan.timings.items()},
        "message": plan.message,
    }
    # How far the flown policy falls below Pmax, and what the plan promises.
    if hasattr(plan, "to_dict") and getattr(plan, "pmax", None) is not None:
        d = plan.to_dict()
        for key in ("pmax_shortfall", "pmax_precision"):
            if d.get(key) is not None:
                out[key] = float(d[key])
    for key in ("time_steps", "battery_left", "probability", "pmax", "expected_moves"):
        v = getattr(plan, key, None)
        if v is not None:
            out[key] = v if not isinstance(v, float) or math.isfinite(v) else None
    return out


def ratios(results: list[dict[str, Any]]) -> None:
    """`x_text` on each explicit row: the text route's median over the explicit one."""
    by = {(r["world"], r["method"]): r for r in results}
    for r in results:
        if r["method"] != "explicit" or r.get("status") != "ok":
            continue
        text = by.get((r["world"], "storm-text"))
        if text and text.get("status") == "ok":
            r["x_text"] = text["median_s"] / r["median_s"]


def table(results: list[dict[str, Any]]) -> str:
    head = ["world", "method", "median s", "runs", "states", "transitions", "steps / P",
            "peak MB", "text / explicit", "status"]  # fmt: skip
    rows = [head]
    for r in results:
        answer = r.get("time_steps")
        stochastic = any(w in r["world"] for w in ("wind", "patrol", "stochastic"))
        if stochastic and r.get("probability") is not None:
            answer = fmt(r.get("probability"), ".10f")
        rows.append([
            r["world"], r["method"], fmt(r.get("median_s"), ".4f"),
            fmt(len(r.get("runs", [])) or None), fmt(r.get("states"), ","),
            fmt(r.get("transitions"), ","), fmt(answer), fmt(r.get("peak_mb"), ".0f"),
            fmt(r.get("x_text"), ".1f"), r.get("status", ""),
        ])  # fmt: skip
    return text_table(rows)


def targets(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The mission-model targets against this run's explicit medians."""
    by = {(r["world"], r["method"]): r for r in results}
    out = []
    for world, secs, what in TARGETS:
        r = by.get((world, "explicit"))
        if r is None:
            continue
        ok = r.get("status") == "ok" and r["median_s"] <= secs
        got = f"{r['median_s']:.4f} s" if r.get("status") == "ok" else r.get("status", "not run")
        text = by.get((world, "storm-text"))
        if text is not None:
            got += "; text route " + (
                f"{text['median_s']:.2f} s" if text.get("status") == "ok" else text["status"]
            )
        out.append({"target": what, "met": ok, "got": got})
    return out
