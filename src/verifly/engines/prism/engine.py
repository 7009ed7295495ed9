"""The PRISM command-line tool as a verifly engine (tested against PRISM 4.10.2).

PRISM runs as a subprocess in its own process group (killed whole on verifly's
time-out; PRISM's own `-timeout` is passed too, a little shorter, so a slow run ends
with PRISM's `Error: Timeout` and its log). Everything it says is read back from its
log and its exported files by `verifly.engines.prism.parsers`, and the strategy is
followed by `verifly.engines.prism.strategy`.

Two modes:

* ``"strategy"`` (default): check the objective and export the strategy as the
  induced model of the states it reaches
  (``-exportstrat NAME.strat.dot:type=dot,reach=true,states=true``), plus the states
  (``.sta``) and labels (``.lab``) to know the goal. The run is the likeliest path of
  the induced chain from the initial state to a goal state (for a deterministic model:
  the strategy's one run). A model whose moves share one action (the seed encoding) is
  followed by choice index instead (``-explicit``, ``type=indices``, ``-exporttrans``).
  A probability's value is PRISM's sound interval iteration (a run of its own: PRISM
  builds no strategy with it). `solve_policy` gives the lexicographic policy of the
  wind and other-drone models (`verifly.engines.prism.policy`).
* ``"witness"``: the seed's approach (its get_path and model_possible): check
  ``A [ G !"goal" ]``; when false PRISM prints a path after ``Counterexample/witness``,
  one state per line. It is a path, not an optimal one; its value is its number of moves.

Failures are one line naming what happened and the model file (PRISM missing, Java
missing, out of memory, time-out, PRISM's `Error:`), raised as `EngineUnavailable`,
`EngineTimeout` or `EngineError`; the files stay in the run folder.
"""

from __future__ import annotations

import math
import os
import re
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Literal

from verifly.engines.base import Capabilities, Engine, EngineResult, PolicyData, PrismModel
from verifly.engines.prism.parsers import (  # noqa: F401  (re-exported for callers)
    InducedChain,
    PrismStats,
    PrismValue,
    State,
    parse_errors,
    parse_labels_file,
    parse_result,
    parse_results,
    parse_states_file,
    parse_stats,
    parse_strategy,
    parse_strategy_dot,
    parse_strategy_indices,
    parse_tra,
    parse_warnings,
    parse_witness,
    read_export,
    tail,
)
from verifly.engines.prism.process import (  # noqa: F401  (re-exported for callers)
    ENV_EXECUTABLE,
    JVM_START_MARGIN,
    PrismRun,
    check_run,
    last_line,
    missing_message,
    resolve_executable,
    run_prism,
)
from verifly.engines.prism.strategy import (  # noqa: F401
    chain_policy,
    chain_values,
    follow_chain,
    follow_indices,
    likeliest_run,
)
from verifly.errors import EngineError, EngineTimeout, EngineUnavailable

GOAL_LABEL = "goal"
WITNESS_PROPERTY = 'A [ G !"goal" ]'

Mode = Literal["strategy", "witness"]


# -- the engine ------------------------------------------------------------------------


class PrismEngine(Engine):
    """PRISM's command line, checked and followed through its exported files."""

    name = "prism"
    capabilities = Capabilities(
        objectives=frozenset(
            {"min_moves", "min_time_steps", "reach_probability", "max_prob_then_min_expected"}
        ),
        models=frozenset({"deterministic", "stochastic"}),
        policies=True,
        prism_text=True,
        explicit_routes=frozenset(),  # PRISM reads its own language only
        process="child",  # PRISM's JVM, in its own process group
    )

    def __init__(
        self,
        executable: str | None = None,
        *,
        mode: Mode = "strategy",
        java_max_mem: str | None = None,
        extra_args: Sequence[str] = (),
        version_timeout: float = 30.0,
        own_timeout: float | None = None,
    ) -> None:
        if mode not in ("strategy", "witness"):
            raise ValueError(f"mode must be 'strategy' or 'witness', not {mode!r}")
        self.requested = executable
        self.executable = resolve_executable(executable)
        self.mode: Mode = mode
        self.java_max_mem = java_max_mem
        self.extra_args = tuple(extra_args)
        self.version_timeout = version_timeout
        # PRISM's own -timeout in s; None: derived from each call's time-out (`_base`).
        self.own_timeout = own_timeout

    # -- availability ------------------------------------------------------------------
    def _missing_message(self) -> str:
        return missing_message(self.requested)

    def _run(self, cmd: list[str], cwd: Path, timeout: float) -> PrismRun:
        return run_prism(cmd, cwd, timeout)

    def _check(self, run: PrismRun, model_file: Path) -> None:
        check_run(run, model_file, self._memory())

    def _require(self) -> str:
        if self.executable is None:
            raise EngineUnavailable(self._missing_message())
        return self.executable

    def available(self) -> tuple[bool, str]:
        """Runs ``prism -version``: found on PATH is not enough, the JVM must start too."""
        if self.executable is None:
            return False, self._missing_message()
        try:
            run = self._run([self.executable, "-version"], Path.cwd(), self.version_timeout)
        except EngineTimeout:
            return False, f"{self.executable} -version did not answer in {self.version_timeout:g} s"
        except EngineError as exc:
            return False, str(exc)
        if run.returncode != 0 or "PRISM" not in run.output:
            java = " (is Java 17 installed? PRISM_JAVA names it)" if run.returncode == 127 else ""
            return False, f"{self.executable} -version failed{java}: {last_line(run.output)}"
        version = next((ln.strip() for ln in run.output.splitlines() if "PRISM" in ln), "")
        return True, version

    def version(self) -> str:
        ok, text = self.available()
        return text if ok else ""

    # -- running -----------------------------------------------------------------------
    def _memory(self) -> str:
        """The Java heap: as given, else $PRISM_JAVAMAXMEM (PRISM's own), else 4g (PRISM's
        default of 1g is too little for the demo's seed encoding)."""
        return self.java_max_mem or os.environ.get("PRISM_JAVAMAXMEM") or "4g"

    def _base(self, timeout: float | None = None) -> list[str]:
        cmd = [self._require()]
        # A JVM out of heap otherwise lingers until PRISM's timer ends it (seen: the
        # OutOfMemoryError at once, the exit 100 s later), so it exits on the spot.
        cmd += ["-javamaxmem", self._memory(), "-javaparams", "-XX:+ExitOnOutOfMemoryError"]
        if timeout is not None:
            # PRISM's own time-out, before verifly's kill, so that the usual end of a
            # slow run is PRISM's "Error: Timeout" with its log. PRISM's timer starts
            # only once its JVM is up, so at least JVM_START_MARGIN is left for that.
            own = min(int(timeout * 0.9) - 1, int(timeout - JVM_START_MARGIN))
            if self.own_timeout is not None:
                own = min(own, int(self.own_timeout))
            cmd += ["-timeout", str(max(1, own))]
        return cmd

    @staticmethod
    def shared_action(model: PrismModel) -> bool:
        """Whether every move has one action (the seed's `[change_pos]`): then PRISM's
        export by action cannot tell the moves apart, and choice indices are used."""
        return len(set(model.move_actions)) == 1

    def command(self, model: PrismModel, workdir: Path, timeout: float | None = None) -> list[str]:
        """The PRISM command line `solve` runs in strategy mode for this model."""
        del workdir  # PRISM runs in the work folder; every file name is relative to it
        n = model.name
        if self.shared_action(model):
            # One engine (explicit) for the strategy and the exported files, so that the
            # choice indices of the one are those of the other.
            return self._base(timeout) + [
                f"{n}.pm", f"{n}.props", "-prop", "1", "-explicit",
                "-exportstrat", f"{n}.strat.idx:type=indices", "-exporttrans", f"{n}.tra",
                "-exportstates", f"{n}.sta", "-exportlabels", f"{n}.lab", *self.extra_args,
            ]  # fmt: skip
        return self._base(timeout) + [
            # PRISM's default engine builds first (it checks initial values against the
            # ranges, which `-explicit` does not), then switches to explicit for the strategy.
            f"{n}.pm", f"{n}.props", "-prop", "1",
            "-exportstrat", f"{n}.strat.dot:type=dot,reach=true,states=true",
            "-exportstates", f"{n}.sta", "-exportlabels", f"{n}.lab",
            *self.extra_args,
        ]  # fmt: skip

    def _go(self, cmd: list[str], model: PrismModel, workdir: Path, timeout: float,
            log: str = "prism.log") -> PrismRun:  # fmt: skip
        run = self._run(cmd, workdir, timeout)
        (workdir / log).write_text(run.output, encoding="utf-8")
        self._check(run, workdir / f"{model.name}.pm")
        return run

    # -- solve -------------------------------------------------------------------------
    def solve(self, model: PrismModel, *, workdir: Path, timeout: float) -> EngineResult:
        """Check the objective, export the strategy, follow it from "init" to "goal"."""
        self._require()
        workdir = Path(workdir)
        model.write(workdir)
        if self.mode == "witness":
            return self._solve_witness(model, workdir, timeout)
        t0 = time.monotonic()
        sound: tuple[float, str] | None = None
        engine = self
        if is_probability(model.objective):
            # PRISM's default value iteration is not sound (it stopped 5e-6 short on a wind
            # model); the value comes from interval iteration, the strategy (which PRISM
            # does not build with it) from value iteration at epsilon 1e-10.
            v, note, _ = self.value(model, workdir=workdir, timeout=timeout, method="intervaliter")
            sound = (v, note)
            engine = self._tight()
        left = timeout - (time.monotonic() - t0)
        run = engine._go(engine.command(model, workdir, left), model, workdir, left)
        values = parse_results(run.output)
        if not values:
            raise EngineError(
                f"PRISM printed no 'Result:' line (model {workdir / (model.name + '.pm')})"
            )
        if sound is not None:
            values[0] = PrismValue(sound[0], sound[1], str(sound[0]))
        stats = parse_stats(run.output)
        notes = list(stats.warnings)
        run_vals: list[dict[str, int]] = []
        if math.isfinite(values[0].value) and values[0].value > 0 and self.shared_action(model):
            names, states = parse_states_file(read_export(workdir / f"{model.name}.sta"))
            labels = parse_labels_file(read_export(workdir / f"{model.name}.lab"))
            i0, goal_idx = _initial_and_goal(labels, model)
            choice = parse_strategy_indices(read_export(workdir / f"{model.name}.strat.idx"))
            tra = parse_tra(read_export(workdir / f"{model.name}.tra"))
            run_idx = follow_indices(choice, tra, i0, goal_idx)
            if run_idx[-1] in goal_idx:
                run_vals = [dict(zip(names, states[i], strict=True)) for i in run_idx]
            else:
                notes.append("the strategy does not reach the goal from the initial state")
        elif math.isfinite(values[0].value) and values[0].value > 0:
            names, chain, init, goal = self._exports(model, workdir, stats)
            states = follow_chain(chain, init, goal)
            if states[-1] in goal:
                run_vals = [dict(zip(names, v, strict=True)) for v in states]
            else:
                notes.append("the strategy does not reach the goal from the initial state")
        return EngineResult(
            engine=self.name,
            value=values[0].value,
            run=run_vals,
            states=stats.states,
            transitions=stats.transitions,
            timings=_timings(stats, time.monotonic() - t0),
            precision=values[0].note if sound else _precision(values[0]),
            choices=stats.choices,
            message="; ".join(notes),
        )

    def _tight(self) -> PrismEngine:
        """This engine with value iteration to epsilon 1e-10 (for strategies)."""
        return PrismEngine(self.requested, java_max_mem=self.java_max_mem,
                           extra_args=(*self.extra_args, "-epsilon", "1e-10"))  # fmt: skip

    def _exports(
        self, model: PrismModel, workdir: Path, stats: PrismStats
    ) -> tuple[tuple[str, ...], InducedChain, State, set[State]]:
        """Variable names, the strategy's induced chain, the initial and goal states."""
        names, states = parse_states_file(read_export(workdir / f"{model.name}.sta"))
        if stats.variables and tuple(stats.variables) != names:
            raise EngineError(f"PRISM's variables {stats.variables} differ from {names}")
        labels = parse_labels_file(read_export(workdir / f"{model.name}.lab"))
        init_idx, goal_idx = _initial_and_goal(labels, model)
        chain = parse_strategy_dot(read_export(workdir / f"{model.name}.strat.dot"))
        return names, chain, states[init_idx], {states[i] for i in goal_idx}

    def value(
        self, model: PrismModel, *, workdir: Path, timeout: float, method: str = "default"
    ) -> tuple[float, str, PrismStats]:
        """The objective's value by one of PRISM's methods, no strategy: `"intervaliter"`
        (sound, for probabilities), `"exact"` (rational arithmetic) or `"default"`."""
        self._require()
        workdir = Path(workdir)
        model.write(workdir)
        flags = {
            "default": [],
            # Interval iteration collapses end components in a quotient MDP that needs
            # more action variables than PRISM preallocates (20) on composed models.
            "intervaliter": ["-intervaliter", "-epsilon", "1e-10", "-ddextraactionvars", "100"],
            "exact": ["-exact"],
        }[method]
        cmd = self._base(timeout) + [f"{model.name}.pm", f"{model.name}.props", "-prop", "1",
                                     *flags, *self.extra_args]  # fmt: skip
        run = self._go(cmd, model, workdir, timeout, log=f"prism-{method}.log")
        values = parse_results(run.output)
        if not values:
            raise EngineError(f"PRISM printed no 'Result:' line (model {model.name}.pm)")
        return values[0].value, _precision(values[0], method), parse_stats(run.output)

    def solve_policy(self, model: PrismModel, *, workdir: Path, timeout: float) -> PolicyData:
        """Max probability of the goal, then fewest expected moves, both by PRISM (see
        `verifly.engines.prism.policy`); the strategy in every state it reaches."""
        from verifly.engines.prism.policy import solve_policy

        self._require()
        workdir = Path(workdir)
        model.write(workdir)

        def prism(args: list[str], log: str, left: float) -> str:
            cmd = self._base(left) + [*args, *self.extra_args]
            return self._go(cmd, model, workdir, left, log=log).output

        return solve_policy(model, workdir, timeout, prism)

    def _solve_witness(self, model: PrismModel, workdir: Path, timeout: float) -> EngineResult:
        names: tuple[str, ...] = tuple(model.variables)
        cmd = self._base(timeout) + [f"{model.name}.pm", "-pf", WITNESS_PROPERTY]
        cmd += list(self.extra_args)
        run = self._go(cmd, model, workdir, timeout)
        holds = parse_result(run.output)
        stats = parse_stats(run.output)
        names = stats.variables or names
        path = parse_witness(run.output)
        run_vals = []
        for state in path:
            if len(state) != len(names):
                raise EngineError(f"witness state {state} does not match variables {names}")
            run_vals.append(dict(zip(names, state, strict=True)))
        notes = list(stats.warnings)
        if holds:  # A [ G !goal ] holds: no path reaches the goal (the seed's model_possible)
            value = math.inf
            run_vals = []
        elif not run_vals:
            raise EngineError(
                'A [ G !"goal" ] is false but PRISM printed no counterexample/witness path '
                f"(model {workdir / (model.name + '.pm')})"
            )
        else:
            value = float(_moves(run_vals, model))
            notes.append("witness path (not necessarily optimal)")
        return EngineResult(
            engine=self.name,
            value=value,
            run=run_vals,
            states=stats.states,
            transitions=stats.transitions,
            timings=_timings(stats, run.seconds),
            precision="witness",
            choices=stats.choices,
            message="; ".join(notes),
        )


def is_probability(prop: str) -> bool:
    """Whether a property asks for a probability (`P=?`, `Pmax=?`, `Pmin=?`)."""
    return bool(re.match(r"^\s*P(min|max)?\s*=\s*\?", prop))


def _timings(stats: PrismStats, total: float) -> dict[str, float]:
    timings = {"total": total}
    if stats.build_time is not None:
        timings["build"] = stats.build_time
    if stats.check_time is not None:
        timings["check"] = stats.check_time
    return timings


_METHOD_NAMES = {
    "intervaliter": "interval iteration (sound), epsilon 1e-10",
    "exact": "exact rational arithmetic",
}


def _precision(value: PrismValue, method: str = "default") -> str:
    """PRISM's note on the value, with the method that gave it."""
    note = value.note
    if method == "default":
        return note or "value iteration (PRISM's default, not sound)"
    return _METHOD_NAMES[method] + (f" ({note})" if note and note != "exact" else "")


def _initial_and_goal(labels: Mapping[str, set[int]], model: PrismModel) -> tuple[int, set[int]]:
    init = labels.get("init", set())
    if len(init) != 1:
        raise EngineError(f"expected one initial state, PRISM reports {len(init)}")
    if GOAL_LABEL not in labels:
        raise EngineError(f'model {model.name!r} has no label "{GOAL_LABEL}"')
    return next(iter(init)), set(labels[GOAL_LABEL])


def _moves(run: list[dict[str, int]], model: PrismModel) -> int:
    """Position changes along a run (the seed encoding interleaves `check` steps)."""
    if model.position is None:
        return max(len(run) - 1, 0)
    positions = [model.position(v) for v in run]
    return sum(1 for a, b in zip(positions, positions[1:], strict=False) if a != b)
