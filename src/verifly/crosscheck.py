"""Cross-check: the same model through independent solvers, and how far they differ.

Why. A plan is only as good as the number the engine computed for it. Storm's default
value iteration can stop early; its sound methods bound the error from both sides at a
stated precision; its exact mode computes the value in rational arithmetic (no error at
all); PRISM is a separate implementation. Running one model through each and reporting
the largest difference catches a wrong value from any single one of them.

* `storm-sound`: the float model, `stormpy.environments.sound()` (the engine's own
  setting: topological solver with soundness forced, precision 1e-6 relative).
* `storm-exact`: the model built with rational numbers (`stormpy.build_model[Rational]`)
  and checked with `stormpy.environments.exact()`. Where every choice has a single
  successor (the deterministic path models) rational search is used, which is much
  faster there than the default exact policy iteration; elsewhere Storm's default.
* `prism`: PRISM's command line, when `PrismEngine().available()` says it runs, by a
  sound method: `-intervaliter` for a probability, `-exact` for a reward on models of
  up to 20 000 states (larger ones: PRISM's default, exact on deterministic models).

Storm's two values are computed in a killable child process (`engines.storm.child`),
so `timeout` bounds every method.

Agreement: the sound value must lie within its stated precision of the exact one
(`precision * max(1, |exact|)`); PRISM's value is held to the same bound. Infinite
values (goal unreachable, from graph analysis) agree only with infinity.
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from verifly.engines.storm.child import Progress, run_in_child
from verifly.errors import EngineError, VeriflyError
from verifly.model.prism_model import PrismModel
from verifly.scenario import Scenario

PRECISION = 1e-6  # the sound method's relative precision (the engine's default)
MAX_EXACT_DIGITS = 80  # longer fractions are reported by their float value only


@dataclass
class MethodValue:
    """One solver's answer at the initial state."""

    method: str
    value: float | None  # None: not run (unavailable) or failed
    seconds: float = 0.0
    exact: str | None = None  # the rational value, when short enough to print
    note: str = ""


@dataclass
class CrossCheck:
    """Every solver's value for one model, and whether they agree."""

    scenario: str
    objective: str
    states: int
    methods: list[MethodValue] = field(default_factory=list)
    largest_difference: float | None = None
    tolerance: float = 0.0
    agree: bool = True

    def to_dict(self) -> dict[str, object]:
        return asdict(self)

    def value(self, method: str) -> float | None:
        return next((m.value for m in self.methods if m.method == method), None)


def scenario_model(scenario: Scenario) -> PrismModel:
    """The model `verifly plan` would check for this scenario (from its start)."""
    from verifly.planning import Mission, model_of
    from verifly.worldbuild import world_for

    # The world plan and fly plan in.
    return model_of(world_for(scenario), Mission.from_scenario(scenario))


def storm_value(
    model_path: str, objective: str, exact: bool, progress: Progress | None = None
) -> tuple[float, str | None, int, str]:
    """Storm's value at the initial state, float and sound or rational and exact; plain
    data out (it runs in `storm.child`'s process, whose output goes nowhere: Storm's C++
    log lines, e.g. about log10 of GMP rationals, would break `--json` output)."""
    import stormpy
    import stormpy.environments as envs

    if progress is not None:
        progress("parse")
    program = stormpy.parse_prism_program(model_path)
    props = stormpy.parse_properties(objective, program)
    if progress is not None:
        progress("build")
    if exact:
        model = stormpy.build_model[stormpy.Rational](program, props)
        env = envs.exact()
        note = "rational arithmetic"
        if model.nr_transitions == model.nr_choices:  # no probabilistic branching
            env.solver().min_max().method = envs.MinMaxMethod.RATIONAL_SEARCH
            note += ", rational search"
        else:
            note += f", {str(env.solver().min_max().method).split('.')[-1].lower()}"
    else:
        model = stormpy.build_model(program, props)
        env = envs.sound()
        env.solver().min_max().precision = stormpy.Rational(PRECISION)
        method = str(env.solver().min_max().method).split(".")[-1].lower()
        note = f"sound ({method} min-max solver), precision {PRECISION:g} relative"
    if progress is not None:
        progress("check")
    result = stormpy.model_checking(model, props[0], environment=env)
    raw = result.get_value(int(model.initial_states[0]))
    text = str(raw)
    value = math.inf if text in ("inf", "Infinity") else float(raw)
    shown = text if exact and len(text) <= MAX_EXACT_DIGITS else None
    return value, shown, int(model.nr_states), note


def _difference(a: float, b: float) -> float:
    if math.isinf(a) or math.isinf(b):
        return 0.0 if a == b else math.inf
    return abs(a - b)


def cross_check(
    scenario: Scenario, *, workdir: Path | None = None, prism: bool = True, timeout: float = 600.0
) -> CrossCheck:
    """Solve the scenario's model with every available method; see the module docstring.

    Each method has `timeout` seconds (Storm's in a killable child process); one that
    fails or runs out of time is reported with why, and the methods do not agree.
    """
    model = scenario_model(scenario)
    with tempfile.TemporaryDirectory(prefix="verifly-xc-") as tmp:
        folder = Path(workdir) if workdir is not None else Path(tmp)
        model_path, _ = model.write(folder)
        out = CrossCheck(scenario.name, model.objective, 0)
        for method, exact in (("storm-sound", False), ("storm-exact", True)):
            t = time.perf_counter()
            try:
                value, shown, states, note = run_in_child(
                    storm_value, str(model_path), model.objective, exact, on=str(model_path),
                    timeout=timeout,
                )  # fmt: skip
            except EngineError as exc:
                out.methods.append(MethodValue(method, None, note=f"failed: {exc}"))
                continue
            out.states = states
            out.methods.append(MethodValue(method, value, time.perf_counter() - t, shown, note))
        if prism:
            out.methods.append(_prism(model, folder / "prism", out.states, timeout))
    values = {m.method: m.value for m in out.methods if m.value is not None}
    ref = values.get("storm-exact")
    if ref is None:
        out.agree = False
        return out
    out.tolerance = PRECISION * max(1.0, abs(ref)) if math.isfinite(ref) else 0.0
    diffs = [_difference(v, ref) for k, v in values.items() if k != "storm-exact"]
    out.largest_difference = max(diffs, default=0.0)
    out.agree = "storm-sound" in values and out.largest_difference <= out.tolerance
    return out


EXACT_STATES = 20_000  # PRISM's -exact (rational policy iteration) up to this many states


def _prism(model: PrismModel, folder: Path, states: int, timeout: float) -> MethodValue:
    """PRISM's value by a sound method: interval iteration for a probability, exact
    arithmetic for a reward on small models, else its default (then said so)."""
    from verifly.engines.prism.engine import PrismEngine, is_probability

    engine = PrismEngine()
    ok, why = engine.available()
    if not ok:
        return MethodValue("prism", None, note=f"not available: {why}")
    if is_probability(model.objective):
        method = "intervaliter"
    else:
        method = "exact" if states <= EXACT_STATES else "default"
    t = time.perf_counter()
    try:
        value, precision, _ = engine.value(model, workdir=folder, timeout=timeout, method=method)
    except (EngineError, VeriflyError) as exc:
        return MethodValue("prism", None, time.perf_counter() - t, note=f"failed: {exc}")
    return MethodValue("prism", float(value), time.perf_counter() - t, note=f"{why}, {precision}")
