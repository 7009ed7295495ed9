"""One sweep task on a worker: plan, fly in the built-in simulator, report one row.

A task is one whole mission as `verifly fly` flies it — the real controller in its
synchronous twin (`threaded=False`) against the real simulator over loopback through
the `cosysairsim` client — with three differences that make a sweep fast and seeded:
the simulator is un-paced (`Simulator(unpaced=True)`: each command is flown as fast as
the CPU allows and answered at its simulated end; between commands time passes at the
clock speed, so `sim_time` includes the controller's think time, a few ms per move, and
timed waits still come; `--clock-speed` sets that pace), the per-flight figure is off, and the seed drives the injected gusts
(`--gusts model`: `testing.gusts.Gusts`, the planning model's own drifts), the
simulator's wind field (`--gusts physics`: `[sim.wind].seed`) and the probabilistic
drones' moves. The report folder is a temporary one, removed after the row is read from
it, unless the task asks to keep it.

Storm runs in the worker's own process (`isolate=False`): a Dask worker is a daemon
process, which may not start the forkserver child the isolated engine uses, and one
engine per worker process pays Storm's start once per worker, not once per task.
The scenario's `planning.timeout` is then checked after each solve, not during.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import shutil
import tempfile
import time
import traceback
from pathlib import Path
from typing import TYPE_CHECKING

from verifly.jsondata import JsonObject
from verifly.sweep.spec import Task

if TYPE_CHECKING:  # for the hints only: the code imports engines where it uses them
    from verifly.engines.base import Engine
    from verifly.scenario import Scenario

log = logging.getLogger("verifly.sweep")


@functools.lru_cache(maxsize=4)
def worker_engine(name: str | None, prism_path: str | None) -> Engine:
    """One engine per worker process and choice (Storm's libraries load once)."""
    from verifly.engines.resolve import make_engine, resolve_engine

    if name in (None, "storm"):
        from verifly.engines.storm.engine import StormEngine

        engine = StormEngine(isolate=False)
        ok, why = engine.available()
        if ok:
            return engine
        if name == "storm":
            raise RuntimeError(why)
    if name == "prism":
        return make_engine("prism", prism_path)
    return resolve_engine(None, None, prism_path=prism_path)[0]


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return "local"


def seeded(task: Task) -> Scenario:
    """The task's scenario with the seed in its simulator wind (physics gusts)."""
    sc = task.scenario
    if task.gusts == "physics" and sc.sim.wind is not None:
        wind = sc.sim.wind.model_copy(update={"seed": task.seed})
        return dataclasses.replace(sc, sim=sc.sim.model_copy(update={"wind": wind}))
    return sc


def _base_row(task: Task) -> JsonObject:
    return {
        "key": task.key,
        "seed": task.seed,
        "variant": ", ".join(f"{k}={v}" for k, v in task.params) or "-",
        "params": task.params_json,
        "mode": "plan" if task.plan_only else f"fly/{task.gusts}",
        "outcome": "error",
        "ok": False,
        "exit_code": 1,
        "message": "",
        "moves": None,
        "waits": None,
        "drifts": None,
        "battery_left": None,
        "min_clearance_m": None,
        "sim_time": None,
        "wall_time": None,
        "probability": None,
        "expected_moves": None,
        "engine": None,
        "engine_time": None,
        "states": None,
        "worker": _worker_name(),
        "task_wall": None,
    }


def run_task(task: Task) -> JsonObject:
    """Run `task` and return its row; a failure of the task is a row, not an exception."""
    t0 = time.perf_counter()
    # A closed msgpack-rpc client leaves its read task pending on the thread's loop;
    # asyncio logs each one as it is collected ("Task was destroyed but it is pending!"),
    # two per flight: noise on a worker's terminal, not a fault of the flight.
    logging.getLogger("asyncio").setLevel(logging.CRITICAL)
    row = _base_row(task)
    folder = Path(tempfile.mkdtemp(prefix="verifly-task-"))
    try:
        sc = seeded(task)
        engine = worker_engine(sc.planning.engine, sc.planning.prism_path)
        if task.plan_only:
            _plan(task, sc, engine, folder, row)
        else:
            _fly(task, sc, engine, folder, row)
    except Exception as exc:  # a task's bug is its row's message; the sweep goes on
        row["message"] = f"{type(exc).__name__}: {exc}"
        log.warning("task %s failed:\n%s", task.key, traceback.format_exc(limit=8))
    finally:
        if task.keep_flight is None:
            shutil.rmtree(folder, ignore_errors=True)
        else:
            dest = Path(task.keep_flight)
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.move(str(folder), dest)
    row["task_wall"] = time.perf_counter() - t0
    return row


def _plan(task: Task, sc: Scenario, engine: Engine, folder: Path, row: JsonObject) -> None:
    from verifly import planning
    from verifly.worldbuild import world_for

    plan = planning.plan(
        world_for(sc, out_dir=folder),  # the world the flight would plan in
        planning.Mission.from_scenario(sc),
        engine,
        encoding=sc.planning.encoding,
        workdir=folder,
        timeout=sc.planning.timeout,
    )
    row.update(
        outcome="planned" if plan.reachable else "unreachable",
        ok=bool(plan.reachable),
        exit_code=0 if plan.reachable else 3,
        message=plan.message or "",
        moves=plan.length if plan.reachable else None,
        waits=sum(plan.waits) if isinstance(plan, planning.SchedulePlan) else None,
        probability=plan.probability,
        expected_moves=plan.expected_moves,
        battery_left=plan.battery_left if isinstance(plan, planning.SchedulePlan) else None,
        engine=plan.engine,
        engine_time=float(plan.timings.get("total", 0.0)),
        states=plan.states,
    )


def _fly(task: Task, sc: Scenario, engine: Engine, folder: Path, row: JsonObject) -> None:
    from verifly.controller import MissionOptions, client_factory, run_mission
    from verifly.discovery import mission_world
    from verifly.sim import Scene, Simulator
    from verifly.simclient import ClientFactory
    from verifly.testing.gusts import Gusts, gusty_factory

    gusts = None
    speed = task.clock_speed or sc.sim.clock_speed
    # Lockstep needs a world that changes only between moves: the synchronous twin cannot
    # see a scripted event during a move it flies un-paced, so it would fly through a
    # wall that appears meanwhile. Scenarios with [[events]] fly as `verifly fly` does.
    lockstep = not sc.events
    sim = Simulator(
        Scene.from_scenario(sc),
        port=0,
        clock_speed=speed,
        out_dir=folder,
        unpaced=lockstep,
        keep_samples=False,
    )
    sim.start()
    try:
        rpc = sc.fly.rpc_timeout
        if task.gusts == "model" and sc.wind is not None:
            wind = sc.wind
            if task.drift_success is not None:  # the fault: flights drift more than planned
                wind = wind.model_copy(update={"success": task.drift_success})
            gusts = Gusts(mission_world(sc), wind, task.seed)
            factory: ClientFactory = gusty_factory("127.0.0.1", sim.port, gusts, rpc_timeout=rpc)
        else:
            factory = client_factory("127.0.0.1", sim.port, rpc_timeout=rpc)
        opts = MissionOptions(
            clock_speed=speed,
            threaded=not lockstep,
            figure=False,
            trajectory_from_sim=True,
            traffic_seed=task.seed,
        )
        result = run_mission(
            sc, client_factory=factory, engine=engine, out_dir=folder, options=opts
        )
    finally:
        sim.stop()
    plan_event = _first_plan(folder / "events.jsonl")
    timings = plan_event.get("timings") or {}
    row.update(
        outcome=result.outcome,
        ok=result.outcome == "goal",
        exit_code=int(result.exit_code),
        message=result.message or "",
        moves=result.steps,
        waits=result.waits,
        drifts=len(gusts.drifts) if gusts is not None else None,
        battery_left=result.battery_left,
        min_clearance_m=result.min_clearance_m,
        sim_time=result.sim_time,
        wall_time=result.wall_time,
        probability=result.probability if result.probability is not None else _certain(plan_event),
        expected_moves=result.expected_moves
        if result.expected_moves is not None
        else _length(plan_event),
        engine=plan_event.get("engine"),
        engine_time=float(timings["total"]) if "total" in timings else None,
        states=plan_event.get("states"),
    )


def _first_plan(events: Path) -> JsonObject:
    try:
        with events.open(encoding="utf-8") as f:
            for line in f:
                e = json.loads(line)
                if e.get("kind") == "plan":
                    return e
    except OSError:
        pass
    return {}


def _certain(plan_event: JsonObject) -> float | None:
    """A deterministic plan's guarantee: 1 when it reached the goal, else 0."""
    if not plan_event:
        return None
    return 1.0 if plan_event.get("reachable") else 0.0


def _length(plan_event: JsonObject) -> float | None:
    length = plan_event.get("length")
    return float(length) if plan_event.get("reachable") and length is not None else None
