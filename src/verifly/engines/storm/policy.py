"""Storm for policies: max probability of the goal, then fewest expected moves.

`StormEngine.solve` follows one run of the scheduler; a policy for an uncertain world
needs the scheduler everywhere the drone can end up, and a lexicographic objective,
which stormpy 2.0 has no query for (its multi-objective methods are Pareto/constraint
based). So this module does it in three Storm calls on the model Storm built from the
written `.pm` file:

1. `Pmax=? [ F "goal" ]` with the sound solver: the value `v(s)` in every state.
2. The max-prob sub-MDP: keep in each state the choices whose one-step value
   `sum_t P(s,a,t) v(t)` is at least `v(s) - tol`, `tol = max(tie, 4 * precision) * v(s)`,
   plus the choice Storm's Pmax scheduler took, so no state loses all its choices.
3. `R{"moves"}min=? [ F "stop" ]` on the sub-MDP (`stop` = goal, crash or `v = 0`),
   sound solver, with its scheduler: the fewest expected moves, where a run that
   crashes or gets stuck is counted up to that point.

Why `tie` (default 1e-6, relative) and not just the solver's precision: with drifts to
every side nothing is ever quite safe (a long enough run of drifts pushes the drone
into a corner of the grid), so the choices' probabilities differ by amounts of the
order of the whole residual risk, about 1e-7 .. 1e-6 on the bundled `wind` world.
Under a strict lexicographic order those differences are not ties, and the strictly
best policy circles (say between (1,7) and (2,7), moving along one axis so that it can
only drift along the other) and waits for a drift to carry it on: 73 expected moves,
the goal never reached if every move succeeds, to gain 1e-7. With `tie` such choices
count as equal and the policy flies straight (27 expected moves). Each state gives up
at most `tol`, so the policy's probability is at least
`pmax - tie * expected_moves` (minus the solver's precision); it is reported as
evaluated, not assumed. If that policy falls more than `promise` (`pmax_precision`,
default 2e-6) below Pmax, steps 2-3 run again with an absolute tie ten times smaller
each pass until it does not (`verifly.engines.storm.ties`; the explicit route does the
same). `tie=0` gives the strict order (genuine ties, equal within the solver's
precision, are always kept: `4 * precision` covers the error of `v` and of the one-step
values computed from it).

The resulting memoryless scheduler is then *evaluated* on its own induced Markov chain
(the sub-MDP with only its choices: `P=? [ F "goal" ]`, `R=? [ F "stop" ]`), so the probability and expected moves reported
are those of the policy returned, not of step 1's optimum.

Like `StormEngine.solve`, it runs in a killable child process by default.
"""

from __future__ import annotations

import json
import math
import os
import tarfile
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, NotRequired

import numpy as np

from verifly.engines.base import TextPolicy
from verifly.engines.runs import likeliest_run
from verifly.engines.storm.child import run_storm
from verifly.engines.storm.text import (
    parse_and_build,
    sound_environment,
    storm_message,
)
from verifly.engines.storm.ties import OBJECTIVE, PMAX_PRECISION, TiePass, attain, tie_schedule
from verifly.errors import EngineError
from verifly.model.prism_model import PrismModel

if TYPE_CHECKING:
    import stormpy  # no stubs: its objects are Any to mypy, named for the reader

GOAL, CRASH, STOP = "goal", "crash", "stop"


class _TextPass(TiePass):
    """One tie pass on Storm's own model (`_lexicographic`)."""

    smodel: stormpy.models.SparseMdp  # the sub-MDP of the kept choices
    sched: stormpy.models.Scheduler  # Storm's Rmin scheduler on it
    rvals: list[float]
    induced: stormpy.models.SparseMdp  # the sub-MDP with only the scheduler's choices
    sinit: int
    kept: NotRequired[int]  # choices kept (set by the pass)


REWARD = "moves"
POLICY_PRECISION = 1e-10
TIE_TOLERANCE = 1e-6


def _one_step_values(
    model: stormpy.models.SparseMdp, v: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(row-group starts, `sum_t P(row, t) v(t)` for every row) of Storm's matrix.

    stormpy has no bulk accessor for a sparse matrix, and reading it entry by entry
    through pybind11 took 6 us an entry; the model's UMB export is its CSR arrays, read
    here with numpy (about 0.05 us an entry, export included).
    """
    import stormpy.io as sio

    opts = sio.UmbExportOptions()
    opts.compression = type(opts.compression).NO_COMPRESSION
    fd, name = tempfile.mkstemp(prefix="verifly-policy-", suffix=".umb", dir=_scratch())
    os.close(fd)
    try:
        sio.export_to_umb(model, name, options=opts)
        with tarfile.open(name) as tar:

            def array(member: str, dtype: type[np.generic]) -> np.ndarray:
                f = tar.extractfile(member)
                assert f is not None
                return np.frombuffer(f.read(), dtype=dtype)

            group = array("state-to-choices.bin", np.uint64).astype(np.int64)
            rows = array("choice-to-branches.bin", np.uint64).astype(np.int64)
            target = array("branch-to-target.bin", np.uint64).astype(np.int64)
            prob = array("branch-to-probability.bin", np.float64)
    finally:
        os.unlink(name)
    n_rows = rows.size - 1
    if group.size != model.nr_states + 1 or n_rows != model.nr_choices:
        raise EngineError("Storm's UMB export does not match its model")
    row_of = np.repeat(np.arange(n_rows), np.diff(rows))
    q = np.bincount(row_of, weights=prob * v[target], minlength=n_rows)
    return group, q


def _scratch() -> str | None:
    return "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None


def _valuation(model: stormpy.models.SparseMdp, state: int) -> dict[str, int]:
    raw = json.loads(str(model.state_valuations.to_json(state)))
    return {k: int(v) for k, v in raw.items()}


@dataclass(frozen=True)
class _MaxProbRows:
    """Step 2's inputs, per row of Storm's matrix, shared by every tie pass."""

    counts: np.ndarray  # choices per state
    row_state: np.ndarray  # the state each row belongs to
    row_value: np.ndarray  # v(s) of that state
    one_step: np.ndarray  # sum_t P(row, t) v(t)
    pmax_rows: np.ndarray  # the rows Storm's Pmax scheduler chose


@contextmanager
def _timed(timings: dict[str, float], name: str) -> Iterator[None]:
    t0 = time.perf_counter()
    yield
    timings[name] = time.perf_counter() - t0


@dataclass(frozen=True)
class PolicySettings:
    """How Storm solves a policy: its solver's precision, the tie tolerance the tie
    passes start from, and the promise (pmax - the policy's probability at most this)."""

    precision: float = POLICY_PRECISION
    tie: float = TIE_TOLERANCE
    promise: float = PMAX_PRECISION


def solve_policy_file(
    model_path: str, settings: PolicySettings, progress: Any = None
) -> TextPolicy:
    """The lexicographic policy of a PRISM file (see the module doc)."""
    import stormpy

    precision, tie, promise = settings.precision, settings.tie, settings.promise

    def phase(name: str) -> None:
        if progress is not None:
            progress(name)

    timings: dict[str, float] = {}
    _, props, model = parse_and_build(
        model_path,
        f'Pmax=? [ F "{GOAL}" ]; R{{"{REWARD}"}}min=? [ F "{GOAL}" ]',
        (GOAL, CRASH),
        timings,
        phase,
        all_labels=True,
    )
    phase("check")
    with _timed(timings, "check"):
        env, desc = sound_environment(precision)
        v, pmax_sched = _check_pmax(model, props[0], env)
        init = int(model.initial_states[0])
    phase("sub-MDP")
    with _timed(timings, "sub_mdp"):
        goal = model.labeling.get_states(GOAL)
        crash = model.labeling.get_states(CRASH)
        values = np.asarray(v, dtype=np.float64)
        rows = _max_prob_rows(model, values, pmax_sched)
        everything = stormpy.datastructures.BitVector(model.nr_states, True)
    phase("expected moves")
    with _timed(timings, "expected_moves"):

        def one_pass(tol: np.ndarray) -> _TextPass:
            # Single-choice and v = 0 states keep everything; elsewhere the near-optimal rows.
            keep_rows = (rows.counts[rows.row_state] == 1) | (rows.row_value == 0.0)
            keep_rows |= rows.one_step >= rows.row_value - tol[rows.row_state]
            keep_rows |= rows.pmax_rows
            out = _lexicographic(model, keep_rows, everything, goal, crash, v, init, env)
            out["kept"] = int(keep_rows.sum())
            return out

        passes = tie_schedule(values, tie, 4.0 * precision)
        chosen = attain(passes, one_pass, float(v[init]), promise)
        smodel, sinit = chosen["smodel"], chosen["sinit"]
        moves = _policy_moves(chosen["induced"], sinit, env)
    phase("policy")
    with _timed(timings, "policy"):
        policy, succ = _walk_policy(smodel, chosen["sched"], sinit)
        sgoal = smodel.labeling.get_states(GOAL)
        run = _likeliest_run(succ, sinit, sgoal, smodel.labeling.get_states(CRASH))
    return TextPolicy(
        pmax=float(v[init]),
        probability=float(chosen["probability"]),
        expected_moves=float(moves) if math.isfinite(moves) else math.inf,
        rmin=float(chosen["rvals"][sinit]),
        policy=policy,
        run=[_valuation(smodel, s) for s in run],
        run_reaches_goal=bool(sgoal.get(run[-1])),
        states=int(model.nr_states),
        transitions=int(model.nr_transitions),
        choices=int(model.nr_choices),
        kept_choices=int(chosen["kept"]),
        timings=timings,
        precision=desc,
        tie=chosen["tie"],
        tie_kind=chosen["tie_kind"],
        pmax_precision=float(promise),
        objective=OBJECTIVE,
    )


def _check_pmax(
    model: stormpy.models.SparseMdp, prop: stormpy.logic.Property, env: stormpy.Environment
) -> tuple[list[float], stormpy.models.Scheduler]:
    """Step 1: `Pmax=? [ F "goal" ]` in every state, and Storm's scheduler for it."""
    import stormpy

    try:
        pres = stormpy.model_checking(model, prop, extract_scheduler=True, environment=env)
    except RuntimeError as exc:
        raise EngineError(f"Storm could not check Pmax: {storm_message(exc)}") from None
    return list(pres.get_value_vector()), pres.get_scheduler()


def _max_prob_rows(
    model: stormpy.models.SparseMdp, values: np.ndarray, pmax_sched: stormpy.models.Scheduler
) -> _MaxProbRows:
    """Step 2's per-row data: one-step values against v, and Storm's own Pmax rows."""
    group, one_step = _one_step_values(model, values)
    counts = np.diff(group)
    row_state = np.repeat(np.arange(model.nr_states), counts)
    # Storm's own Pmax choice is always kept, so no state loses all of them.
    pmax_rows = np.zeros(model.nr_choices, dtype=bool)
    for st in np.flatnonzero((counts > 1) & (values != 0.0)).tolist():
        pmax_rows[group[st] + pmax_sched.get_choice(st).get_deterministic_choice()] = True
    return _MaxProbRows(counts, row_state, values[row_state], one_step, pmax_rows)


def _policy_moves(induced: stormpy.models.SparseMdp, sinit: int, env: stormpy.Environment) -> float:
    """The chosen policy's own expected moves to `stop`, on its induced chain."""
    import stormpy

    ev_r = stormpy.parse_properties(f'R{{"{REWARD}"}}max=? [ F "{STOP}" ]')[0]
    try:
        r_pol = stormpy.model_checking(induced, ev_r, environment=env).get_value_vector()
    except RuntimeError as exc:
        raise EngineError(f"Storm could not evaluate the policy: {storm_message(exc)}") from None
    return float(r_pol[sinit])


def _walk_policy(
    smodel: stormpy.models.SparseMdp, sched: stormpy.models.Scheduler, sinit: int
) -> tuple[list[tuple[dict[str, int], str]], dict[int, list[tuple[float, int]]]]:
    """(valuation, action) in every state the policy reaches, and each one's successors.

    The whole reachable policy, not one run: it is what the controller follows.
    """
    smatrix = smodel.transition_matrix
    clab = smodel.choice_labeling
    stop = smodel.labeling.get_states(STOP)
    policy: list[tuple[dict[str, int], str]] = []
    succ: dict[int, list[tuple[float, int]]] = {}
    seen, todo = {sinit}, [sinit]
    while todo:
        s = todo.pop()
        if stop.get(s):
            continue
        row = smatrix.get_row_group_start(s) + sched.get_choice(s).get_deterministic_choice()
        labels_of = clab.get_labels_of_choice(row)
        action = next(iter(labels_of)) if labels_of else ""
        policy.append((_valuation(smodel, s), action))
        succ[s] = [(e.value, e.column) for e in smatrix.get_row(row)]
        for _, t in succ[s]:
            if t not in seen:
                seen.add(t)
                todo.append(t)
    return policy, succ


def _likeliest_run(
    succ: dict[int, list[tuple[float, int]]],
    sinit: int,
    sgoal: stormpy.datastructures.BitVector,
    scrash: stormpy.datastructures.BitVector,
) -> list[int]:
    """The likeliest run to the goal under the policy (Dijkstra on -log p).

    For wind it is every move succeeding, unless the policy counts on a drift somewhere;
    with no run to the goal it is just the initial state.
    """
    run = likeliest_run(
        sinit,
        lambda s: ((t, p) for p, t in succ.get(s, ()) if not scrash.get(t)),
        lambda s: bool(sgoal.get(s)),
    )
    return run or [sinit]


def _lexicographic(
    model: stormpy.models.SparseMdp,
    keep_rows: np.ndarray,
    everything: stormpy.datastructures.BitVector,
    goal: stormpy.datastructures.BitVector,
    crash: stormpy.datastructures.BitVector,
    v: list[float],
    init: int,
    env: Any,
) -> _TextPass:
    """One tie pass (`engines.storm.ties`): the sub-MDP of `keep_rows`, Storm's Rmin scheduler
    on it, and that policy's own probability of the goal (sound, on its induced chain)."""
    import stormpy

    keep = stormpy.datastructures.BitVector(model.nr_choices, np.flatnonzero(keep_rows).tolist())
    sub_opts = stormpy.transformations.SubsystemBuilderOptions()
    sub_opts.build_action_mapping = True
    sub_opts.build_state_mapping = True
    sub = stormpy.transformations.build_submodel(
        model, everything, keep, keep_unreachable_states=True, options=sub_opts
    )
    smodel = sub.model
    new_to_old = list(sub.new_to_old_state_index_mapping)
    smodel.labeling.add_label(STOP)
    for n, o in enumerate(new_to_old):
        if goal.get(o) or crash.get(o) or v[o] == 0.0:
            smodel.labeling.add_label_to_state(STOP, n)
    rprop = stormpy.parse_properties(f'R{{"{REWARD}"}}min=? [ F "{STOP}" ]')[0]
    try:
        rres = stormpy.model_checking(smodel, rprop, extract_scheduler=True, environment=env)
    except RuntimeError as exc:
        raise EngineError(f"Storm could not check Rmin: {storm_message(exc)}") from None
    rvals = list(rres.get_value_vector())
    sched = rres.get_scheduler()
    sinit = new_to_old.index(init)
    # Evaluate the policy as the sub-MDP with only its choices, so the min-max solver's
    # sound precision applies (the DTMC solver would run at Storm's default 1e-6).
    chosen = stormpy.datastructures.BitVector(smodel.nr_choices, False)
    smatrix = smodel.transition_matrix
    for s in range(smodel.nr_states):
        row = smatrix.get_row_group_start(s) + sched.get_choice(s).get_deterministic_choice()
        chosen.set(row, True)
    induced = stormpy.transformations.build_submodel(
        smodel, everything, chosen, keep_unreachable_states=True
    ).model
    ev_p = stormpy.parse_properties(f'Pmax=? [ F "{GOAL}" ]')[0]
    try:
        p_pol = stormpy.model_checking(induced, ev_p, environment=env).get_value_vector()
    except RuntimeError as exc:
        raise EngineError(f"Storm could not evaluate the policy: {storm_message(exc)}") from None
    return dict(smodel=smodel, sched=sched, rvals=rvals, induced=induced, sinit=sinit,
                rmin=float(rvals[sinit]), probability=float(p_pol[sinit]))  # fmt: skip


def solve_policy_text(
    model: PrismModel,
    settings: PolicySettings,
    *,
    workdir: Path,
    timeout: float,
    isolate: bool = True,
) -> TextPolicy:
    """Write the model and compute its policy (see the module doc)."""
    model_path, _ = model.write(Path(workdir))
    t0 = time.perf_counter()
    out = run_storm(
        solve_policy_file, str(model_path), settings, isolate=isolate, on=str(model_path),
        timeout=timeout,
    )  # fmt: skip
    total = time.perf_counter() - t0
    return replace(out, timings={**out.timings, "total": total})
