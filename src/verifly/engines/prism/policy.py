"""PRISM for policies: max probability of the goal, then fewest expected moves.

The same lexicographic policy as `verifly.engines.storm.policy` (read its docstring for
why a tie tolerance), with PRISM doing both model-checking steps:

1. `Pmax=? [ F "goal" ]` by PRISM's sound interval iteration (`-intervaliter -epsilon
   1e-10`, explicit engine), exporting the value of every state (`-exportvector`) with
   the model's states, labels and transitions from the same run (one numbering).
2. verifly keeps in each state the choices whose one-step value is within
   `tol = max(tie, 4 * 1e-10) * v(s)` of `v(s)` (Storm's rule), and writes that sub-MDP
   as PRISM explicit files: `.tra` with the actions, `.trew` with 1 per rewarded move,
   `.lab` with `"stop"` (goal, crash, or v = 0; made absorbing).
3. PRISM imports the sub-MDP (`-importtrans/-importstates/-importlabels
   -importtransrewards`) and computes `Rmin=? [ F "stop" ]` with its strategy
   (`-exportstrat F:type=indices`).

The strategy's probability of the goal and its expected moves are then solved on its
induced chain (numpy), so the figures reported are those of the policy returned.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from verifly.engines.base import PolicyData
from verifly.engines.prism.parsers import (
    InducedChain,
    TraFile,
    parse_labels_file,
    parse_results,
    parse_states_file,
    parse_stats,
    parse_strategy_indices,
    parse_tra,
    read_export,
)
from verifly.engines.prism.strategy import chain_values, likeliest_run
from verifly.errors import EngineError, EngineTimeout
from verifly.model.prism_model import PrismModel

TIE = 1e-6  # as storm.policy.TIE_TOLERANCE
EPSILON = 1e-10
Runner = Callable[[list[str], str, float], str]  # (args, log name, timeout) -> PRISM's log


def rewarded_actions(text: str, structure: str = "moves") -> set[str]:
    """The actions the reward structure pays 1 for (`[a] true : 1;` items)."""
    m = re.search(rf'rewards\s+"{structure}"(.*?)endrewards', text, re.S)
    if m is None:
        raise EngineError(f'the model has no rewards "{structure}"')
    items = re.findall(r"\[(\w+)\]\s*([^:]+?)\s*:\s*([^;]+);", m.group(1))
    if any(g.strip() != "true" or v.strip() != "1" for _, g, v in items):
        raise EngineError(f'rewards "{structure}": only "[a] true : 1" items are supported')
    return {a for a, _, _ in items}


def solve_policy(model: PrismModel, workdir: Path, timeout: float, prism: Runner) -> PolicyData:
    """The lexicographic policy through PRISM (see the module doc); plain data out."""
    t0 = time.monotonic()
    n = model.name

    def left() -> float:
        rest = timeout - (time.monotonic() - t0)
        if rest <= 1:
            raise EngineTimeout(f"PRISM: no time left for the policy (model {workdir / n}.pm)")
        return rest

    log = prism([f"{n}.pm", f"{n}.props", "-prop", "1", "-explicit", "-intervaliter",
                 "-epsilon", str(EPSILON), "-exportvector", f"{n}.vec",
                 "-exporttrans", f"{n}.tra", "-exportstates", f"{n}.sta",
                 "-exportlabels", f"{n}.lab"], "prism-pmax.log", left())  # fmt: skip
    values = parse_results(log)
    if not values:
        raise EngineError(f"PRISM printed no 'Result:' line (model {workdir / n}.pm)")
    stats = parse_stats(log)
    names, states = parse_states_file(read_export(workdir / f"{n}.sta"))
    labels = parse_labels_file(read_export(workdir / f"{n}.lab"))
    tra = parse_tra(read_export(workdir / f"{n}.tra"))
    v = np.array([float(x) for x in read_export(workdir / f"{n}.vec").split()])
    if len(v) != len(states):
        raise EngineError(f"{n}.vec has {len(v)} values for {len(states)} states")
    inits = labels.get("init", set())
    if len(inits) != 1:
        raise EngineError(f"expected one initial state, PRISM reports {len(inits)} ({n}.lab)")
    [init] = inits
    goal, crash = labels.get("goal", set()), labels.get("crash", set())
    stop = goal | crash | set(np.flatnonzero(v == 0.0).tolist())
    paid = rewarded_actions(model.text)
    sub, kept = _sub_mdp(tra, v, stop)
    _write_sub(workdir, n, sub, len(states), init, stop, paid)
    log2 = prism(["-importtrans", f"{n}.sub.tra", "-importstates", f"{n}.sta",
                  "-importlabels", f"{n}.sub.lab", "-importtransrewards", f"{n}.sub.trew",
                  "-mdp", "-pf", 'Rmin=? [ F "stop" ]',
                  "-exportstrat", f"{n}.sub.idx:type=indices"], "prism-moves.log", left())  # fmt: skip
    choice = parse_strategy_indices(read_export(workdir / f"{n}.sub.idx"))
    chain = _induced(sub, choice, states, stop)
    s0 = states[init]
    goal_states = {states[i] for i in goal}
    crash_states = {states[i] for i in crash}
    prob, moves = chain_values(chain, s0, goal_states, {states[i] for i in stop})
    reached = _reached(chain, s0)
    policy = [
        (dict(zip(names, states[s], strict=True)), sub[s][choice[s]][0])
        for s in sorted(choice)
        if s not in stop and s in reached
    ]
    path = likeliest_run(chain, s0, goal_states, avoid=crash_states)
    rmin = parse_results(log2)
    return {
        "pmax": values[0].value,
        "probability": prob,
        "expected_moves": moves,
        "rmin": rmin[0].value if rmin else None,
        "policy": policy,
        "run": [dict(zip(names, p, strict=True)) for p in path],
        "run_reaches_goal": bool(path) and path[-1] in goal_states,
        "states": stats.states or len(states),
        "transitions": tra.transitions,
        "choices": tra.choices,
        "kept_choices": kept,
        "timings": {"total": time.monotonic() - t0},
        "precision": (
            f"PRISM interval iteration ({values[0].note}); fewest moves by PRISM on the "
            f"max-probability sub-MDP (tie {TIE:g})"
        ),
        "tie": TIE,
    }


Row = tuple[str, list[tuple[int, float]]]  # action, successors


def _sub_mdp(tra: TraFile, v: np.ndarray, stop: set[int]) -> tuple[dict[int, list[Row]], int]:
    """Each state's near-optimal choices (stop states: one absorbing `halt` loop)."""
    sub: dict[int, list[Row]] = {}
    kept = 0
    tol_factor = max(TIE, 4.0 * EPSILON)
    for s in range(tra.states):
        if s in stop:
            sub[s] = [("halt", [(s, 1.0)])]
            continue
        rows = [(c.action or "", list(c.successors)) for c in tra.choices_of(s)]
        if not rows:
            sub[s] = [("halt", [(s, 1.0)])]
            continue
        q = [sum(p * v[t] for t, p in succ) for _, succ in rows]
        best = max(q)
        keep = [r for r, qq in zip(rows, q, strict=True) if qq >= v[s] - tol_factor * v[s]]
        sub[s] = keep or [rows[q.index(best)]]
        kept += len(sub[s])
    return sub, kept


def _write_sub(folder: Path, n: str, sub: dict[int, list[Row]], states: int, init: int,
               stop: set[int], paid: set[str]) -> None:  # fmt: skip
    choices = sum(len(r) for r in sub.values())
    trans = sum(len(succ) for rows in sub.values() for _, succ in rows)
    tra = [f"{states} {choices} {trans}"]
    trew = [
        f"{states} {choices} {sum(len(succ) for rows in sub.values() for a, succ in rows if a in paid)}"
    ]  # noqa: E501
    for s in range(states):
        for k, (action, succ) in enumerate(sub[s]):
            for t, p in succ:
                tra.append(f"{s} {k} {t} {p!r} {action}")
                if action in paid:
                    trew.append(f"{s} {k} {t} 1")
    (folder / f"{n}.sub.tra").write_text("\n".join(tra) + "\n", encoding="utf-8")
    (folder / f"{n}.sub.trew").write_text("\n".join(trew) + "\n", encoding="utf-8")
    lab = ['0="init" 1="stop"'] + [
        f"{s}: " + " ".join(x for x, on in (("0", s == init), ("1", s in stop)) if on)
        for s in range(states)
        if s == init or s in stop
    ]
    (folder / f"{n}.sub.lab").write_text("\n".join(lab) + "\n", encoding="utf-8")


def _induced(sub: dict[int, list[Row]], choice: dict[int, int], states: list, stop: set[int]
             ) -> InducedChain:  # fmt: skip
    edges: dict[int, list[tuple[int, float, str]]] = {}
    for s, rows in sub.items():
        if s in stop:
            edges[s] = [(s, 1.0, "")]
            continue
        action, succ = rows[choice.get(s, 0)]
        edges[s] = [(t, p, action) for t, p in succ]
    return InducedChain({i: tuple(v) for i, v in enumerate(states)}, edges)


def _reached(chain: InducedChain, s0: tuple) -> set[int]:
    start = chain.index_of()[s0]
    seen, todo = {start}, [start]
    for s in todo:
        for t, p, _ in chain.edges.get(s, []):
            if p > 0 and t not in seen:
                seen.add(t)
                todo.append(t)
    return seen
