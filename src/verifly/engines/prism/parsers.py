"""Parsers for what PRISM writes: its log, and the files it exports.

Plain functions over text. Each is tested (`tests/test_prism_parsers.py`) on output the
real PRISM 4.10.2 wrote, captured under `tests/fixtures/prism/` by
`tests/fixtures/prism/regenerate.py`; formats as in the PRISM manual's pages on running
PRISM, strategies and explicit model files
(https://www.prismmodelchecker.org/manual/Appendices/ExplicitModelFiles).

* Log: `Result: 39.0 (exact floating point)`, `Result: Infinity`, `Result: 0.99 (+/- E
  estimated; ...)`, exact rationals `Result: N/D (exact) (~0.99)`, `States: N (K
  initial)`, `Variables: x y z`, `Warning: ...`, `Error: ...`.
* `.sta`: `# States`, the header `(x,y,z)`, then `i:(v1,...)` per state.
* `.lab`: `# Labels`, `0="init" 1="deadlock" 2="goal"`, then `i: l1 l2` per state.
* `.tra`: `# Transitions (MDP)`, `n c m`, then `i k j p [action]`.
* Strategies: action lists `(v1,...)=action`; dot files of the induced model
  (`type=dot,reach=true,states=true`): nodes `i [label="i\n(v1,...)"]`, edges
  `i -> j [label="p:action"]`.

Size: some 450 lines of one job, reading PRISM's text formats; each parser is short,
shares the value and tuple readers (`_parse_number`, `_parse_tuple`) with the others
and is tested on captured output, so they stay together rather than split by file type.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

from verifly.errors import EngineError

State = tuple[int, ...]
_TAIL_LINES = 25


def _parse_number(token: str) -> float:
    """A PRISM value: Java doubles (``1.0E-5``), ``Infinity``, ``NaN``, booleans."""
    t = token.strip().rstrip(".,")
    low = t.lower()
    if low == "true":
        return 1.0
    if low == "false":
        return 0.0
    if low in ("infinity", "+infinity", "inf"):
        return math.inf
    if low in ("-infinity", "-inf"):
        return -math.inf
    if low == "nan":
        return math.nan
    if "/" in t:  # exact mode prints rationals such as 5/2
        return float(Fraction(t))
    return float(t)


_RESULT_RE = re.compile(r"^Result:\s*(\S+)\s*(?:\((.*)\))?\s*$", re.MULTILINE)
_EXACT_NOTE_RE = re.compile(r"^exact\)\s*\((.*)$")


@dataclass(frozen=True)
class PrismValue:
    """One ``Result:`` line: the value and PRISM's note on its accuracy, if any."""

    value: float
    note: str = ""
    text: str = ""


def parse_results(text: str) -> list[PrismValue]:
    """Every ``Result:`` line in a PRISM log, in order (one per property checked)."""
    out = []
    for m in _RESULT_RE.finditer(text):
        try:
            value = _parse_number(m.group(1))
        except ValueError:
            continue
        note = (m.group(2) or "").strip()
        if _EXACT_NOTE_RE.match(note):
            note = "exact"  # `-exact`: "N/D (exact) (~0.99...)", the float in brackets
        out.append(PrismValue(value, note, m.group(1)))
    return out


def parse_result(text: str) -> float:
    """The value of the first property checked (``Result: VALUE [(note)]``).

    Handles ``Infinity``, ``NaN``, ``true``/``false`` (as 1.0/0.0) and notes such as
    ``(exact floating point)`` or ``(+/- 1.2E-6 estimated; rel err 1.0E-6)``.
    Raises `EngineError` when the log has no Result line.
    """
    results = parse_results(text)
    if not results:
        raise EngineError("PRISM printed no 'Result:' line:\n" + tail(text))
    return results[0].value


@dataclass
class PrismStats:
    """What PRISM's log says about the model it built and the time it took."""

    model_type: str = ""
    states: int = 0
    initial_states: int = 0
    transitions: int = 0
    choices: int | None = None
    build_time: float | None = None
    check_time: float | None = None
    warnings: list[str] = field(default_factory=list)
    variables: tuple[str, ...] = ()


def parse_stats(text: str) -> PrismStats:
    """States, transitions, choices, timings and warnings from a PRISM log."""
    stats = PrismStats()
    if m := re.search(r"^Type:\s+(\S+)", text, re.MULTILINE):
        stats.model_type = m.group(1)
    if m := re.search(r"^States:\s+(\d+)(?:\s+\((\d+) initial\))?", text, re.MULTILINE):
        stats.states = int(m.group(1))
        stats.initial_states = int(m.group(2)) if m.group(2) else 0
    if m := re.search(r"^Transitions:\s+(\d+)", text, re.MULTILINE):
        stats.transitions = int(m.group(1))
    if m := re.search(r"^Choices:\s+(\d+)", text, re.MULTILINE):
        stats.choices = int(m.group(1))
    build = re.findall(r"^Time for model construction:\s*([\d.Ee+-]+) seconds?", text, re.M)
    if build:
        stats.build_time = sum(float(b) for b in build)
    check = re.findall(r"^Time for model checking:\s*([\d.Ee+-]+) seconds?", text, re.M)
    if check:
        stats.check_time = sum(float(c) for c in check)
    if m := re.search(r"^Variables:\s+(.+?)\s*$", text, re.MULTILINE):
        stats.variables = tuple(m.group(1).split())
    stats.warnings = parse_warnings(text)
    return stats


def parse_warnings(text: str) -> list[str]:
    """``Warning: ...`` lines, each once, in order (deadlocks fixed, overlapping guards)."""
    seen: dict[str, None] = {}
    for m in re.finditer(r"^Warning:\s*(.+?)\s*$", text, re.MULTILINE):
        seen.setdefault(m.group(1), None)
    return list(seen)


def parse_errors(text: str) -> list[str]:
    """PRISM's ``Error: ...`` messages, each with the lines that continue it.

    PRISM prints one ``Error:`` line per failure, sometimes followed (without a blank
    line) by more detail; both are kept.
    """
    errors: list[str] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i].strip()
        if line.startswith("Error:"):
            msg = [line[len("Error:") :].strip()]
            j = i + 1
            while j < len(lines) and lines[j].strip() and not _is_log_header(lines[j]):
                msg.append(lines[j].strip())
                j += 1
            errors.append(" ".join(m for m in msg if m))
            i = j
        else:
            i += 1
    return errors


def _is_log_header(line: str) -> bool:
    return bool(re.match(r"^(Error|Warning|Result|Time for|Model checking|-{5,})", line.strip()))


_TUPLE_RE = re.compile(r"^\(([^()]*)\)")


def _parse_tuple(inner: str, where: str) -> State:
    if not inner.strip():
        return ()
    values = []
    for token in inner.split(","):
        t = token.strip()
        if t == "true":
            values.append(1)
        elif t == "false":
            values.append(0)
        else:
            try:
                values.append(int(t))
            except ValueError:
                raise EngineError(f"{where}: {t!r} is not an integer or boolean value") from None
    return tuple(values)


_STRAT_LINE_RE = re.compile(r"^(?:\(([^()]*)\)|(\d+))\s*[=:]\s*(\S*)\s*$")
STRATEGY_HEADER = "Exporting strategy as actions below:"
_UNDEFINED_CHOICES = {"", "?", "*", "-"}


def parse_strategy(text: str, variables: Sequence[str] | None = None) -> dict[State, str]:
    """A memoryless strategy exported as an action list, keyed by state tuple.

    Accepts PRISM's stdout (lines after ``Exporting strategy as actions below:``) or a
    file written with ``-exportstrat FILE:type=actions``. Lines are ``(v1,...,vn)=action``
    (seen with PRISM 4.10) or ``(v1,...,vn):action`` (the manual's example); tuples are in
    the model's variable order. States with no defined choice (``?``, ``*``, ``-``) are
    left out. If `variables` is given every tuple must have that many values.
    Index-keyed lines (``12:east``, from ``states=false``) are keyed ``(12,)`` only when
    `variables` is None.
    """
    lines = text.splitlines()
    start = 0
    for i, line in enumerate(lines):
        if line.strip().startswith(STRATEGY_HEADER):
            start = i + 1
            break
    strategy: dict[State, str] = {}
    begun = False
    for line in lines[start:]:
        s = line.strip()
        if not s:
            if begun and start:
                break
            continue
        m = _STRAT_LINE_RE.match(s)
        if m is None:
            if begun and start:
                break  # end of the strategy block inside a log
            continue
        begun = True
        tuple_text, index_text, action = m.groups()
        if action in _UNDEFINED_CHOICES:
            continue
        if tuple_text is not None:
            state = _parse_tuple(tuple_text, "strategy")
        else:
            if variables is not None:
                raise EngineError(
                    "the strategy lists state indices, not variable values; export it with "
                    "-exportstrat FILE:type=actions,states=true"
                )
            state = (int(index_text),)
        if variables is not None and len(state) != len(variables):
            raise EngineError(
                f"strategy state {state} has {len(state)} values but the model has "
                f"{len(variables)} variables ({', '.join(variables)})"
            )
        strategy[state] = action
    return strategy


WITNESS_HEADER = "Counterexample/witness"


def parse_witness(text: str) -> list[State]:
    """The path PRISM prints after ``Counterexample/witness...``: one tuple per line.

    Lines may carry a step number or an action before or after the tuple (as PRISM's path
    printer does with some options); only the tuple is read. Returns [] if there is none.
    """
    lines = text.splitlines()
    start = next(
        (i + 1 for i, line in enumerate(lines) if line.strip().startswith(WITNESS_HEADER)), None
    )
    if start is None:
        return []
    path: list[State] = []
    for line in lines[start:]:
        s = line.strip()
        if not s:
            if path:
                break
            continue
        m = re.search(r"\(([^()]*)\)", s)
        if m is None or not re.fullmatch(r"[\s\w:\[\]=>.-]*", s[: m.start()]):
            break
        path.append(_parse_tuple(m.group(1), "counterexample/witness"))
    return path


def parse_states_file(text: str) -> tuple[tuple[str, ...], list[State]]:
    """A ``.sta`` file: the variable names (header) and the valuation of each state index."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    if not lines or not (m := _TUPLE_RE.match(lines[0])):
        raise EngineError("states file has no '(v1,...,vn)' header line")
    names = tuple(v.strip() for v in m.group(1).split(",") if v.strip())
    states: list[State] = []
    for n, line in enumerate(lines[1:], start=2):
        idx_text, _, rest = line.partition(":")
        tm = _TUPLE_RE.match(rest.strip())
        if not idx_text.strip().isdigit() or tm is None:
            raise EngineError(f"states file line {n}: expected 'i:(x1,...,xn)', got {line!r}")
        idx = int(idx_text)
        if idx != len(states):
            raise EngineError(f"states file line {n}: state {idx} out of order")
        state = _parse_tuple(tm.group(1), f"states file line {n}")
        if len(state) != len(names):
            raise EngineError(f"states file line {n}: {len(state)} values for {len(names)} vars")
        states.append(state)
    return names, states


@dataclass(frozen=True)
class Choice:
    """One nondeterministic choice of a state: its index, action and distribution."""

    index: int
    action: str | None
    successors: tuple[tuple[int, float], ...]

    def likeliest(self) -> int:
        """The most probable successor (the first listed, on ties)."""
        return max(self.successors, key=lambda t: t[1])[0]


@dataclass
class TraFile:
    """A parsed ``.tra`` file. DTMCs are read as MDPs with one choice (index 0) per state."""

    states: int
    choices: int
    transitions: int
    rows: dict[int, list[Choice]]

    def choices_of(self, state: int) -> list[Choice]:
        return self.rows.get(state, [])


def parse_tra(text: str) -> TraFile:
    """A ``.tra`` file: ``n c m`` then ``i k j x [a]`` (MDP), or ``n m`` then ``i j x [a]``."""
    lines = iter(text.splitlines())
    header: list[str] = []
    for line in lines:
        s = line.strip()
        if s and not s.startswith("#"):
            header = s.split()
            break
    if len(header) not in (2, 3) or not all(h.isdigit() for h in header):
        raise EngineError(f"transitions file: bad header {' '.join(header)!r}")
    nondet = len(header) == 3
    n_states = int(header[0])
    n_trans = int(header[-1])
    rows: dict[int, dict[int, tuple[str | None, list[tuple[int, float]]]]] = {}
    for n, line in enumerate(lines, start=2):
        parts = line.split()
        if not parts:
            continue
        try:
            if nondet:
                src, k, dst, prob = int(parts[0]), int(parts[1]), int(parts[2]), float(parts[3])
                action = parts[4] if len(parts) > 4 else None
            else:
                src, dst, prob = int(parts[0]), int(parts[1]), float(parts[2])
                k, action = 0, (parts[3] if len(parts) > 3 else None)
        except (ValueError, IndexError):
            raise EngineError(f"transitions file line {n}: cannot read {line.strip()!r}") from None
        slot = rows.setdefault(src, {}).setdefault(k, (action, []))
        slot[1].append((dst, prob))
    out = {
        s: [Choice(k, a, tuple(succ)) for k, (a, succ) in sorted(ch.items())]
        for s, ch in rows.items()
    }
    n_choices = int(header[1]) if nondet else sum(len(c) for c in out.values())
    return TraFile(n_states, n_choices, n_trans, out)


def parse_labels_file(text: str) -> dict[str, set[int]]:
    """A ``.lab`` file: label name → the state indices that satisfy it."""
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    if not lines:
        return {}
    names = dict((int(i), n) for i, n in re.findall(r'(\d+)="([^"]*)"', lines[0]))
    out: dict[str, set[int]] = {name: set() for name in names.values()}
    for line in lines[1:]:
        state_text, _, rest = line.partition(":")
        state = int(state_text)
        for idx in rest.split():
            out.setdefault(names.get(int(idx), idx), set()).add(state)
    return out


def tail(text: str, n: int = _TAIL_LINES) -> str:
    lines = [ln for ln in text.rstrip().splitlines()]
    return "\n".join(lines[-n:]) if lines else "(no output)"


@dataclass
class InducedChain:
    """A strategy's induced model from a dot export: each state's valuation and edges."""

    states: dict[int, State]
    edges: dict[int, list[tuple[int, float, str]]]  # (successor, probability, action)

    def index_of(self) -> dict[State, int]:
        return {v: i for i, v in self.states.items()}


_DOT_NODE_RE = re.compile(r'^(\d+)\s*\[label="\d+\\n\(([^()]*)\)"\];$')
_DOT_EDGE_RE = re.compile(r'^(\d+)\s*->\s*(\d+)\s*\[label="([^":]+)(?::([^"]*))?"\];$')


def parse_strategy_dot(text: str) -> InducedChain:
    """`-exportstrat F.dot:type=dot,reach=true,states=true`: nodes with valuations, edges
    `i -> j [label="p:action"]` (a self-loop PRISM added for a deadlock has no action)."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if not lines or not lines[0].startswith("digraph"):
        raise EngineError("strategy dot file: no 'digraph' header")
    states: dict[int, State] = {}
    edges: dict[int, list[tuple[int, float, str]]] = {}
    for n, line in enumerate(lines[1:], start=2):
        if line in ("}",) or line.startswith("node "):
            continue
        if m := _DOT_NODE_RE.match(line):
            states[int(m.group(1))] = _parse_tuple(m.group(2), f"strategy dot line {n}")
        elif m := _DOT_EDGE_RE.match(line):
            try:
                prob = float(Fraction(m.group(3)))
            except (ValueError, ZeroDivisionError):
                raise EngineError(
                    f"strategy dot line {n}: bad probability {m.group(3)!r}"
                ) from None
            edges.setdefault(int(m.group(1)), []).append((int(m.group(2)), prob, m.group(4) or ""))
        else:
            raise EngineError(f"strategy dot line {n}: cannot read {line!r}")
    missing = {j for es in edges.values() for j, _, _ in es} - states.keys()
    if missing:
        raise EngineError(f"strategy dot file: edges to undeclared states {sorted(missing)[:5]}")
    return InducedChain(states, edges)


def parse_strategy_indices(text: str) -> dict[int, int]:
    """`-exportstrat F:type=indices`: `i=k` per state, the strategy's choice index `k` in
    state `i` (explicit engine numbering, as in the `.tra` of the same run). States
    without a choice (`-1`, `?`) are left out."""
    out: dict[int, int] = {}
    for n, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        left, sep, right = s.partition("=")
        if not sep or not left.strip().isdigit():
            raise EngineError(f"strategy indices line {n}: expected 'i=k', got {s!r}")
        try:
            k = int(right)
        except ValueError:
            continue
        if k >= 0:
            out[int(left)] = k
    return out


def read_export(path: Path) -> str:
    """A file PRISM was asked to export; `EngineError` naming it if PRISM did not write it."""
    try:
        return path.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise EngineError(f"PRISM did not write {path.name} in {path.parent}") from None
