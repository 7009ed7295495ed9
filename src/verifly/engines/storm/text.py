"""Storm, through stormpy 2.x, on PRISM text: the functions every Storm engine shares.

`engine.py` holds the engine classes; this module holds no class, so the Storm modules
(`engine`, `policy`, `explicit`) import it and not each other.

The model is always written to the run folder first and Storm parses that file, so the
model checked is byte for byte the one the user can open in PRISM.

Time-outs
---------
stormpy runs Storm in-process and offers no way to interrupt it, so by default
(`isolate=True`) each solve runs in a child process (`verifly.engines.storm.child`).
The parent waits at most `timeout` seconds for the answer, then kills the child and
raises `EngineTimeout` naming the phase it was in (parse, build, check, run).
Everything is bounded: parsing, building, checking and following the scheduler. With `isolate=False` Storm runs in the caller's process
(useful for debugging); then the time-out is only checked between phases, so one long
phase can overrun it, and the error says so.

Soundness
---------
Checking uses `stormpy.environments.sound()`: Storm's topological min-max solver with
soundness forced (its sub-solvers are sound value-iteration variants that bound the
error from both sides) at precision 1e-6 relative. `EngineResult.precision` states
this. Probabilities 0 and 1 and infinite rewards come from Storm's graph analysis, so
"unreachable" is exact, not a numerical verdict.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

from verifly.engines.base import (
    Capabilities,
    EngineResult,
    ExplicitRoute,
    Objective,
    PrismModel,
)
from verifly.engines.storm.child import run_storm
from verifly.errors import EngineError

if TYPE_CHECKING:
    import stormpy  # no stubs: its objects are Any to mypy, named for the reader

GOAL_LABEL = "goal"
DEFAULT_PRECISION = 1e-6
STORM_OBJECTIVES: frozenset[Objective] = frozenset(
    {"min_moves", "min_time_steps", "reach_probability", "max_prob_then_min_expected"}
)
STORM_ROUTES: frozenset[ExplicitRoute] = frozenset(
    {"grid", "costs", "known_drones", "wind", "prob_drone"}
)


def storm_capabilities(*, isolate: bool) -> Capabilities:
    """Storm solves every objective, on PRISM text and on every numpy-built route."""
    return Capabilities(
        objectives=STORM_OBJECTIVES,
        models=frozenset({"deterministic", "stochastic"}),
        policies=True,
        prism_text=True,
        explicit_routes=STORM_ROUTES,
        process="child" if isolate else "in_process",
    )


def storm_message(exc: BaseException) -> str:
    """Storm's own words, without the C++ exception class prefix noise."""
    text = str(exc).strip()
    return text or type(exc).__name__


def sound_environment(precision: float) -> tuple[Any, str]:
    import stormpy
    import stormpy.environments as envs

    env = envs.sound()
    mm = env.solver().min_max()
    mm.precision = stormpy.Rational(precision)
    desc = (
        f"sound: Storm {str(mm.method).split('.')[-1].lower()} min-max solver, "
        f"soundness forced, precision {precision:g} "
        f"{'relative' if mm.relative_termination_criterion else 'absolute'}"
    )
    return env, desc


def valuations(
    model_path: str, model: stormpy.models.SparseModel, states: Sequence[int]
) -> list[dict[str, int]]:
    """The variables' values in `states` of a model Storm built from `model_path`.

    Where no command of the file can ever fire (a check model whose first move is
    blocked), Storm's parser simplifies every variable into a constant and the one state
    it builds has an empty valuation; that state's values are the variables' initial
    values, read from the file parsed without simplification.
    """
    out: list[dict[str, int]] = []
    for state in states:
        raw = json.loads(str(model.state_valuations.to_json(state)))
        out.append({k: int(v) for k, v in raw.items()} if raw else {})
    if any(not v for v in out):
        initial = _initial_values(model_path)
        out = [v or dict(initial) for v in out]
    return out


def _initial_values(model_path: str) -> dict[str, int]:
    import stormpy

    program = stormpy.parse_prism_program(model_path, simplify=False)
    values: dict[str, int] = {}
    for module in program.modules:
        for var in module.integer_variables:
            values[var.name] = int(var.initial_value_expression.evaluate_as_int())
        for var in module.boolean_variables:
            values[var.name] = int(var.initial_value_expression.evaluate_as_bool())
    return values


def _follow(
    model: stormpy.models.SparseModel,
    result: stormpy.CheckResult,
    is_reward: bool,
    values: Sequence[float],
) -> list[int]:
    """States along the scheduler's run from the initial state.

    Stops at a goal state, on a state seen before (Storm's self-loop on a deadlock, or a
    cycle), or where a reward objective is infinite (the scheduler is arbitrary there).
    Where a choice is probabilistic the most likely successor is taken.
    """
    scheduler = result.get_scheduler()
    matrix = model.transition_matrix
    goal = (
        model.labeling.get_states(GOAL_LABEL) if model.labeling.contains_label(GOAL_LABEL) else None
    )
    state = int(model.initial_states[0])
    run, seen = [state], {state}
    while len(run) <= model.nr_states:
        if goal is not None and goal.get(state):
            break
        if is_reward and not math.isfinite(values[state]):
            break
        choice = scheduler.get_choice(state).get_deterministic_choice()
        row = matrix.get_row_group_start(state) + choice
        entries = [(e.value, e.column) for e in matrix.get_row(row)]
        if not entries:
            break
        nxt = int(max(entries, key=lambda vc: (vc[0], -vc[1]))[1])
        if nxt in seen:
            break
        run.append(nxt)
        seen.add(nxt)
        state = nxt
    return run


def parse_and_build(
    model_path: str,
    properties: str,
    labels: Sequence[str],
    timings: dict[str, float],
    phase: Callable[[str], None],
    *,
    all_labels: bool = False,
) -> tuple[stormpy.io.PrismProgram, list[stormpy.logic.Property], stormpy.models.SparseModel]:
    """Parse a PRISM file and its properties and build the sparse model for them.

    Checks that the model has each of `labels`; keeps state valuations and choice
    labels (needed to read a scheduler); records `parse` and `build` (parse + build)
    in `timings`. Raises `EngineError` with Storm's message.
    """
    import stormpy

    t0 = time.perf_counter()
    phase("parse")
    try:
        program = stormpy.parse_prism_program(model_path)
        props = stormpy.parse_properties(properties, program)
    except RuntimeError as exc:
        raise EngineError(f"Storm could not parse {model_path}: {storm_message(exc)}") from None
    if not props:
        raise EngineError(f"Storm found no property in {properties!r}")
    present = {program.labels[i].name for i in range(len(program.labels))}
    for needed in labels:
        if needed not in present:
            raise EngineError(f'{model_path}: the model has no label "{needed}"')
    timings["parse"] = time.perf_counter() - t0

    phase("build")
    t1 = time.perf_counter()
    try:
        options = stormpy.BuilderOptions([p.get_raw_formula() for p in props])
        options.set_build_state_valuations()
        options.set_build_choice_labels()
        if all_labels:
            options.set_build_all_labels()
        model = stormpy.build_model(program, options=options)
    except RuntimeError as exc:
        raise EngineError(f"Storm could not build {model_path}: {storm_message(exc)}") from None
    timings["build"] = time.perf_counter() - t1 + timings["parse"]
    return program, props, model


class TextSolution(TypedDict):
    """What `solve_file` found (plain data: it crosses from Storm's child process)."""

    value: float
    run: list[dict[str, int]]
    states: int
    transitions: int
    choices: int
    timings: dict[str, float]
    precision: str
    message: str


def solve_file(
    model_path: str,
    properties: Sequence[str],
    *,
    precision: float = DEFAULT_PRECISION,
    progress: Callable[[str], None] | None = None,
) -> TextSolution:
    """Parse, build and check a PRISM file with Storm; plain data out (crosses processes).

    `properties[0]` is the objective. Raises `EngineError` with Storm's message.
    """
    import stormpy

    def phase(name: str) -> None:
        if progress is not None:
            progress(name)

    timings: dict[str, float] = {}
    _program, props, model = parse_and_build(
        model_path, ";".join(properties), (GOAL_LABEL,), timings, phase
    )

    phase("check")
    t2 = time.perf_counter()
    env, desc = sound_environment(precision)
    objective = props[0]
    try:
        result = stormpy.model_checking(model, objective, extract_scheduler=True, environment=env)
    except RuntimeError as exc:
        raise EngineError(f"Storm could not check {properties[0]}: {storm_message(exc)}") from None
    if result is None or not result.has_scheduler:
        raise EngineError(f"Storm gave no scheduler for {properties[0]}")
    values = list(result.get_value_vector())
    timings["check"] = time.perf_counter() - t2

    phase("run")
    t3 = time.perf_counter()
    is_reward = objective.get_raw_formula().is_reward_operator_formula
    states = _follow(model, result, is_reward, values)
    run = valuations(model_path, model, states)
    timings["run"] = time.perf_counter() - t3
    deadlocks = (
        model.labeling.get_states("deadlock").get_number_of_set_bits()
        if model.labeling.contains_label("deadlock")
        else 0
    )
    return {
        "value": float(values[int(model.initial_states[0])]),
        "run": run,
        "states": int(model.nr_states),
        "transitions": int(model.nr_transitions),
        "choices": int(model.nr_choices),
        "timings": timings,
        "precision": desc,
        "message": f"{deadlocks} deadlock state(s) given self-loops by Storm" if deadlocks else "",
    }


def solve_text(
    model: PrismModel, *, workdir: Path, timeout: float, precision: float, isolate: bool
) -> EngineResult:
    """Write the model, check its objective with Storm and follow the optimal scheduler."""
    model_path, _ = model.write(Path(workdir))
    t0 = time.perf_counter()
    out = run_storm(
        solve_file, str(model_path), [model.objective], precision=precision,
        isolate=isolate, on=str(model_path), timeout=timeout,
    )  # fmt: skip
    timings = dict(out["timings"])
    timings["total"] = time.perf_counter() - t0
    return EngineResult(
        engine="storm",
        value=out["value"],
        run=out["run"],
        states=out["states"],
        transitions=out["transitions"],
        timings=timings,
        precision=out["precision"],
        choices=out["choices"],
        message=out["message"],
    )


def storm_available() -> tuple[bool, str]:
    """Whether stormpy imports here, and its version (or what to install)."""
    try:
        import stormpy
    except ImportError as exc:
        return False, f"stormpy is not installed ({exc}); pip install 'stormpy>=2,<3'"
    return True, f"stormpy {stormpy.__version__}"
