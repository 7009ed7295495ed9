"""The Python face of verifly: `load`, `plan`, `fly`, `sweep`, `check`.

`verifly/__init__.py` re-exports these; the `verifly` command is one client of them:
each command parses its flags, calls the function here and prints what it returns.
Keyword options are the command's flags (`clock_speed` for `--clock-speed`) and are
checked by the same functions (`verifly.options`: `clock_speed` as the scenario's
`sim.clock_speed`, `max_states` as `planning.max_states`, `airsim` as `HOST:PORT`), so a
value the command refuses is refused here, as an `InputError` naming the keyword.

Every failure is a `VeriflyError` (bad input, an engine or simulator that fails); nothing
here prints or exits. A mission that ends short of the goal is a result, not an error
(`MissionResult.outcome` and `exit_code` say how it ended), as is an unreachable goal
(`Plan.reachable` false) and a refuted guarantee (`SweepResult.verdict`).

Storm, Dask, matplotlib, scipy and pyarrow are imported inside the functions that use
them, so that `import verifly` (and `verifly.load`) loads none of them.

    >>> import verifly
    >>> report = verifly.check("demo")
    >>> report.grid, report.start, report.goal
    ((76, 53, 29), (40, 51, 2), (70, 42, 2))
    >>> verifly.fly("demo", clock_speed=0)
    Traceback (most recent call last):
    verifly.errors.InputError: clock_speed: 0: must be greater than 0 (as sim.clock_speed ...)
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TypedDict, TypeVar

from verifly import options
from verifly.errors import ExitCode, InputError
from verifly.jsondata import JsonObject
from verifly.scenario import Scenario, load_scenario
from verifly.scenarios import resolve

if TYPE_CHECKING:
    import pyarrow as pa

    from verifly.controller.result import MissionResult
    from verifly.controller.state import Event, MissionState
    from verifly.crosscheck import CrossCheck
    from verifly.engines.base import Engine
    from verifly.model.features import Mission
    from verifly.planning.result import Plan
    from verifly.sweep.runner import OnRow, SweepRun
    from verifly.sweep.spec import SweepSpec
    from verifly.world import World

ScenarioLike = str | os.PathLike[str] | Scenario  # a bundled name, a file, or loaded
PathLike = str | os.PathLike[str]
Address = str | tuple[str, int]  # "HOST:PORT" (or the pair `options.address` makes of it)
OnEvent = Callable[["Event", "MissionState"], None]  # `fly` calls it with every event

T = TypeVar("T")


class _MissionKeywords(TypedDict):
    """The `MissionOptions` that `fly` sets the same way on either simulator."""

    discovery: str | None
    write_objects: Path | None
    hold_timeout: float
    threaded: bool
    gust_seed: int | None


V = TypeVar("V")


# -- the options, checked as the command checks its flags --------------------------------


def _flag(keyword: str, convert: Callable[[V], T], value: V) -> T:
    """`value` through the flag's own check (`verifly.options`); its refusal as an InputError."""
    try:
        return convert(value)
    except argparse.ArgumentTypeError as exc:
        raise InputError(f"{keyword}: {exc}") from None


def _choose(keyword: str, value: str | None, choices: Sequence[str]) -> None:
    if value is not None and value not in choices:
        raise InputError(f"{keyword}={value!r}: choose from {', '.join(choices)}")


def _address(airsim: Address | None) -> tuple[str, int] | None:
    if airsim is None or isinstance(airsim, tuple):
        return airsim
    return _flag("airsim", options.address, airsim)


def _path(p: PathLike | None) -> Path | None:
    return None if p is None else Path(p)


def load(scenario: ScenarioLike, *, max_states: int | None = None) -> Scenario:
    """The scenario: a bundled name (`"demo"`), a TOML file, or a `Scenario` as it is.

    `max_states` overrides the file's `planning.max_states` while it is read. Raises
    `ScenarioError` with every problem found, each with its key and line.
    """
    if isinstance(scenario, Scenario):
        if max_states is not None:
            raise InputError(
                f"max_states: {scenario.name} is loaded already; give its name or path"
            )
        return scenario
    limit = None if max_states is None else _flag("max_states", options.max_states, max_states)
    return load_scenario(resolve(os.fspath(scenario)), max_states=limit)


# -- plan ---------------------------------------------------------------------------------


def plan(
    scenario: ScenarioLike,
    *,
    engine: str | None = None,
    prism: str | None = None,
    encoding: str | None = None,
    airsim: Address | None = None,
    discovery: str | None = None,
    out: PathLike | None = None,
) -> Plan:
    """Plan the scenario's mission as `verifly plan` does, in the world `fly` would.

    The world is discovered in the built-in simulator's scene of the scenario, or in the
    simulator at `airsim` (`"HOST:PORT"`), from `discovery` (`scene`, `voxel`, `file`;
    default the scenario's `fly.discovery`). `engine` (`storm`, `prism`), `prism` (its
    executable) and `encoding` (`auto`, `lean`, `seed`, `explicit`) default to the
    scenario's `[planning]`. The run folder `out` (default `runs/plan-TIME`; a fresh
    subfolder of a folder that holds files) gets the model and `plan.json`, which is
    `Plan.to_json()`. An unreachable goal is a plan too: `reachable` false, `message` why.
    """
    from verifly import planning
    from verifly.discovery import SOURCES
    from verifly.model import ENCODINGS
    from verifly.worldbuild import world_summary

    address = _address(airsim)
    _choose("encoding", encoding, ("auto", *ENCODINGS, "explicit"))
    _choose("discovery", discovery, SOURCES)
    sc = load(scenario)
    settings = sc.planning
    mission = planning.Mission.from_scenario(sc)
    chosen_encoding = encoding or settings.encoding
    chosen, reason = _engine(engine, prism, sc, mission, chosen_encoding)
    folder = run_folder(_path(out))
    world = _first_world(sc, discovery, address, folder)
    made = planning.plan(
        world, mission, chosen, encoding=chosen_encoding, workdir=folder, timeout=settings.timeout
    )
    run = {"scenario": sc.name, "out": str(folder), "engine_reason": reason}
    result = dataclasses.replace(made, run={**run, "world": world_summary(world)})
    (folder / "plan.json").write_text(result.to_json(indent=2) + "\n", encoding="utf-8")
    return result


def _engine(
    engine: str | None, prism: str | None, scenario: Scenario, mission: Mission, encoding: str
) -> tuple[Engine, str]:
    """The engine the flags, then the scenario's `[planning]`, choose, and which won."""
    from verifly.engines.resolve import mission_needs, resolve_engine

    settings = scenario.planning
    return resolve_engine(
        engine,
        settings.engine,
        prism_path=prism or settings.prism_path,
        needs=mission_needs(mission, encoding),
    )


def _first_world(
    scenario: Scenario, discovery: str | None, address: tuple[str, int] | None, folder: Path
) -> World:
    """The world `verifly fly` plans its first path in (`worldbuild`)."""
    from verifly.simclient import client_factory
    from verifly.worldbuild import world_for

    if address is None:
        return world_for(scenario, discovery, out_dir=folder)
    with client_factory(*address, rpc_timeout=scenario.fly.rpc_timeout)() as client:
        client.ping()
        return world_for(scenario, discovery, client=client, out_dir=folder)


def _fresh(base: Path, name: str, what: str) -> Path:
    """A new folder `name` (or `name-N`) in `base`; `what` names it in the error."""
    options.writable_folder(base, "--out")
    for n in range(1000):
        candidate = base / (name if n == 0 else f"{name}-{n}")
        try:
            candidate.mkdir()
        except FileExistsError:
            continue
        return candidate
    raise InputError(f"{base}: could not make a fresh {what}")


def run_folder(out: Path | None) -> Path:
    """A plan's folder to write into that holds no user file."""
    name = "plan-" + time.strftime("%Y%m%d-%H%M%S")
    if out is None:
        return _fresh(Path.cwd() / "runs", name, f"run folder named {name}")
    if not any(options.writable_folder(out, "--out").iterdir()):
        return out  # new or empty: nothing of the user's to overwrite
    return _fresh(out, name, f"run folder named {name}")


# -- fly ----------------------------------------------------------------------------------


def fly(
    scenario: ScenarioLike,
    *,
    airsim: Address | None = None,
    engine: str | None = None,
    prism: str | None = None,
    out: PathLike | None = None,
    write_objects: PathLike | None = None,
    discovery: str | None = None,
    clock_speed: float | None = None,
    hold_timeout: float = 60.0,
    sync: bool = False,
    gust_seed: int | None = None,
    fault_engine: str | None = None,
    fault_sim_speed: float | None = None,
    on_event: OnEvent | None = None,
) -> MissionResult:
    """Fly the mission as `verifly fly` does; the report folder is written.

    Without `airsim` the built-in simulator runs in this process with the scenario's
    scene, at `clock_speed` (default the scenario's `sim.clock_speed`); with
    `airsim="HOST:PORT"` the mission flies in that simulator (clock speed default 1).
    `on_event(event, state)` is called with every event as it happens (`event.kind`,
    `event.data`; `controller.state`); an exception it raises ends the mission. `sync`
    runs the three loops in turn on one thread; `gust_seed` injects the wind model's
    drifts; `fault_engine` and `fault_sim_speed` are the command's fault drills.

    Every input is checked before anything starts. A mission that ends short of the
    goal is returned, not raised: `outcome` says how, `exit_code` what the command exits
    with, `report_dir` and `summary` where and what the report is.
    """
    from verifly import planning
    from verifly.discovery import SOURCES

    address = _address(airsim)
    _choose("discovery", discovery, SOURCES)
    speed = None if clock_speed is None else _flag("clock_speed", options.clock_speed, clock_speed)
    hold = _flag("hold_timeout", options.duration, hold_timeout)
    if gust_seed is not None and (isinstance(gust_seed, bool) or not isinstance(gust_seed, int)):
        raise InputError(f"gust_seed: {gust_seed!r} is not a whole number")
    sc = load(scenario)
    objects = _path(write_objects)
    if objects is not None:
        options.new_file(objects, "--write-objects")
    mission = planning.Mission.from_scenario(sc)
    chosen, _reason = _engine(engine, prism, sc, mission, sc.planning.encoding)
    drill = None
    if fault_engine is not None:
        from verifly.testing.faulty import from_spec

        # Testing the failsafes by hand: the resolved engine, misbehaving on cue.
        chosen = drill = from_spec(chosen, fault_engine)
    folder = report_folder(_path(out))
    common = _MissionKeywords(
        discovery=discovery,
        write_objects=objects,
        hold_timeout=hold,
        threaded=not sync,
        gust_seed=gust_seed,
    )
    try:
        return _fly(sc, chosen, folder, address, speed, fault_sim_speed, common, on_event)
    except KeyboardInterrupt:
        _startup_summary(folder, sc)
        raise
    finally:
        if drill is not None:  # which calls went where, and which were faulted
            text = json.dumps(dict(spec=fault_engine, **drill.report()), indent=2) + "\n"
            (folder / "fault_engine.json").write_text(text, encoding="utf-8")


def report_folder(out: Path | None) -> Path:
    """A fresh folder for this mission; never one holding earlier files."""
    name = "fly-" + time.strftime("%Y%m%d-%H%M%S")
    if out is not None and not any(options.writable_folder(out, "--out").iterdir()):
        return out  # new or empty: nothing of the user's to overwrite
    return _fresh(out if out is not None else Path.cwd() / "runs", name, "report folder")


def _startup_summary(folder: Path, scenario: Scenario) -> None:
    """A stop signal before the mission began still leaves a summary.json saying so."""
    summary = folder / "summary.json"
    if summary.exists():
        return
    d = {
        "outcome": "interrupted",
        "message": "interrupted during start-up, before the mission began",
        "exit_code": int(ExitCode.INTERRUPTED),
        "out_dir": str(folder),
        "scenario": scenario.name,
        "steps": 0,
        "replans": 0,
    }
    summary.write_text(json.dumps(d, indent=2) + "\n", encoding="utf-8")


def _fly(
    scenario: Scenario,
    engine: Engine,
    folder: Path,
    address: tuple[str, int] | None,
    clock_speed: float | None,
    fault_sim_speed: float | None,
    common: _MissionKeywords,
    on_event: OnEvent | None,
) -> MissionResult:
    from verifly.controller import MissionOptions, client_factory, run_mission

    if address is not None:
        # On AirSim the other drones are flown by someone else.
        opts = MissionOptions(clock_speed=clock_speed or 1.0, fly_others=False, **common)
        factory = client_factory(*address, rpc_timeout=scenario.fly.rpc_timeout)
        return run_mission(
            scenario,
            client_factory=factory,
            engine=engine,
            out_dir=folder,
            options=opts,
            on_event=on_event,
        )
    from verifly.sim import Scene, Simulator

    speed = clock_speed or scenario.sim.clock_speed
    sim = Simulator(Scene.from_scenario(scenario), port=0, clock_speed=speed, out_dir=folder)
    try:  # the controller is still told `speed`: it must read the simulator's clock
        sim.faults.set(sim_speed=fault_sim_speed)
    except ValueError as exc:
        raise InputError(f"--fault-sim-speed: {exc}") from None
    sim.start()
    try:
        opts = MissionOptions(clock_speed=speed, trajectory_from_sim=True, **common)
        factory = client_factory("127.0.0.1", sim.port, rpc_timeout=scenario.fly.rpc_timeout)
        return run_mission(
            scenario,
            client_factory=factory,
            engine=engine,
            out_dir=folder,
            options=opts,
            on_event=on_event,
        )
    finally:
        sim.stop()


# -- check --------------------------------------------------------------------------------


@dataclass(frozen=True)
class CheckReport:
    """What `verifly check` reports: the grid, start, goal and obstacles it would plan on.

    `to_dict()` is `verifly check --json` (the schema's `check`).
    """

    scenario: str  # the scenario file
    grid: tuple[int, int, int]  # grid points along x, y, z
    grid_points: int
    free_points: int  # outside every obstacle
    start: tuple[int, int, int]
    goal: tuple[int, int, int]
    objects: int  # obstacles discovered
    events: int  # scripted world changes
    vehicles: tuple[str, ...]
    world: JsonObject  # `worldbuild.world_summary`: fingerprint, blocked, objects
    model: tuple[str, ...]  # what the model contains, one line per feature, then objective
    cross_check: CrossCheck | None = None  # with `cross_check=True`

    def to_dict(self) -> JsonObject:
        d: JsonObject = {
            "scenario": self.scenario,
            "grid": list(self.grid),
            "grid_points": self.grid_points,
            "free_points": self.free_points,
            "start": list(self.start),
            "goal": list(self.goal),
            "objects": self.objects,
            "events": self.events,
            "vehicles": list(self.vehicles),
            "world": self.world,
            "model": list(self.model),
        }
        if self.cross_check is not None:
            d["cross_check"] = self.cross_check.to_dict()
        return d


def check(
    scenario: ScenarioLike, *, max_states: int | None = None, cross_check: bool = False
) -> CheckReport:
    """Validate a scenario and say what verifly would plan on, as `verifly check` does.

    `max_states` overrides `planning.max_states`; `cross_check` also solves the model
    with Storm's sound and exact methods and PRISM where it runs (`verifly.crosscheck`).
    Raises `ScenarioError` (every problem, with its line) for a scenario that is unusable.
    """
    from verifly.worldbuild import discover_world, world_summary

    sc = load(scenario, max_states=max_states)
    found = discover_world(sc)  # the world `verifly plan` and `verifly fly` plan in
    world = found.world
    model = _model_lines(sc, world)
    xc = None
    if cross_check:
        from verifly.crosscheck import cross_check as run_cross_check

        xc = run_cross_check(sc)
    return CheckReport(
        scenario=sc.source,
        grid=world.shape,
        grid_points=world.grid.size,
        free_points=int(world.grid.size - world.blocked.sum()),
        start=world.start_index,
        goal=world.goal_index,
        objects=len(found.boxes),
        events=len(sc.events),
        vehicles=tuple(v.name for v in sc.vehicles),
        world=world_summary(world),
        model=model,
        cross_check=xc,
    )


def _model_lines(scenario: Scenario, world: World) -> tuple[str, ...]:
    """What the model contains, one line per feature, then the objective."""
    from verifly.model.composed import describe
    from verifly.planning import Mission

    mission = Mission.from_scenario(scenario)
    if mission.empty:
        return ("objective: the fewest moves (no battery, cost areas, other drones or wind)",)
    return tuple(describe(mission, world))


# -- sweep --------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepResult:
    """A sweep's rows, its verdict on the guarantee, and where it is written."""

    rows: pa.Table  # this sweep's rows of OUT/results (columns: `sweep.table.SCHEMA`)
    summary: JsonObject  # OUT/summary.json: per variant, rates, intervals, p-values
    run: SweepRun  # how the run went: counts, lost tasks, interrupted, wall time
    out: Path

    @property
    def verdict(self) -> str:
        """`flights agree with the guarantee`, `guarantee refuted by simulation` or `planned`."""
        verdict: str = self.summary["verdict"]
        return verdict

    @property
    def refuted(self) -> bool:
        return bool(self.summary["refuted"])

    @property
    def exit_code(self) -> int:
        """What `verifly sweep` exits with: 0 agree, 7 refuted, 130 interrupted, 1 lost."""
        if self.run.interrupted:
            return int(ExitCode.INTERRUPTED)
        if self.refuted:
            return int(ExitCode.REFUTED)
        return int(ExitCode.FAILURE if self.summary["missing"] else ExitCode.OK)


def sweep(
    scenario: ScenarioLike,
    *,
    seeds: Iterable[int] | str = range(20),
    vary: Sequence[str] = (),
    plan_only: bool = False,
    gusts: str = "model",
    workers: int | None = None,
    scheduler: str | None = None,
    connect_timeout: float = 10.0,
    clock_speed: float | None = None,
    out: PathLike | None = None,
    resume: bool = False,
    keep_flights: bool = False,
    fault_drift_success: float | None = None,
    on_row: OnRow | None = None,
) -> SweepResult:
    """Fly (or with `plan_only`, plan) the mission once per seed and `vary` value on Dask.

    As `verifly sweep` does: `seeds` (an iterable of whole numbers, or `"A:B"`), `vary`
    (`["wind.success=0.8,0.9"]`: every combination), `gusts` (`model` or `physics`), on
    a local cluster of `workers` processes or the Dask `scheduler` given. `on_row(row,
    run)` is called as each row arrives. The scenario must be a file (a name, a path, or
    a `Scenario` loaded from one): its variants are made from the file's keys.
    """
    from verifly.sweep import build_spec, connect, draw, run_sweep, summarise, write_summary

    _cluster_options(workers, scheduler, connect_timeout)
    speed = None if clock_speed is None else _flag("clock_speed", options.clock_speed, clock_speed)
    spec = build_spec(
        _scenario_file(scenario),
        seeds=_seeds(seeds),
        vary=list(vary),
        plan_only=plan_only,
        gusts=gusts,
        drift_success=fault_drift_success,
        clock_speed=speed,
    )
    folder = sweep_folder(_path(out), resume)
    with connect(scheduler, workers, connect_timeout) as client:
        run = run_sweep(spec, client, folder, on_row=on_row, keep_flights=keep_flights)
    summary = summarise(spec, run, folder)
    with contextlib.suppress(Exception):  # a failed figure must not hide the verdict
        draw(spec, summary, folder)
    write_summary(summary, folder)
    return SweepResult(rows=_rows(spec, folder), summary=summary, run=run, out=folder)


def _cluster_options(workers: int | None, scheduler: str | None, connect_timeout: float) -> None:
    if workers is not None and workers < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    if workers is not None and scheduler is not None:
        raise InputError(
            "--workers sizes the local cluster; with --scheduler the cluster's workers run the tasks"
        )
    if not connect_timeout > 0:
        raise InputError(f"--connect-timeout must be positive, got {connect_timeout}")


def _seeds(seeds: Iterable[int] | str) -> tuple[int, ...]:
    from verifly.sweep import parse_seeds

    if isinstance(seeds, str):
        return parse_seeds(seeds)
    out = tuple(seeds)
    if not out or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in out):
        raise InputError(f"seeds: {out!r}: need one or more whole numbers >= 0")
    if len(set(out)) != len(out):
        raise InputError(f"seeds: {out!r}: a seed is given twice")
    return out


def _scenario_file(scenario: ScenarioLike) -> Path:
    if not isinstance(scenario, Scenario):
        return resolve(os.fspath(scenario))
    if not Path(scenario.source).is_file():
        raise InputError(
            f"{scenario.name}: a sweep reads its scenario file (for --vary), and "
            f"{scenario.source!r} is none; write the scenario as TOML and pass its path"
        )
    return Path(scenario.source)


def sweep_folder(out: Path | None, resume: bool) -> Path:
    """A fresh folder, or with `resume` the folder of the sweep to finish."""
    if resume:
        if out is None or not (out / "results").is_dir():
            raise InputError(f"--resume needs --out DIR of an earlier sweep (no {out}/results)")
        return out
    if out is None:
        out = Path.cwd() / "runs" / ("sweep-" + time.strftime("%Y%m%d-%H%M%S"))
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError(
            f"--out {out}: exists and is not empty; pass --resume to finish that sweep "
            "or choose another folder"
        )
    out.mkdir(parents=True, exist_ok=True)
    return out


def _rows(spec: SweepSpec, folder: Path) -> pa.Table:
    import pyarrow as pa
    import pyarrow.compute as pc

    from verifly.sweep import ResultTable

    table = ResultTable(folder / "results").read()
    keys = pa.array([t.key for t in spec.tasks()], type=pa.string())
    return table.filter(pc.is_in(table["key"], value_set=keys))
