"""A PRISM program assembled from parts.

Every model verifly writes is a `Program` put together from small parts (the drone's
movement, the obstacles, the goal, the move reward, and later battery, cost areas,
other drones, wind). Each part has one job and returns a `Fragment`: the constants,
formulas, modules, guard conjuncts, labels, reward items and properties it adds.
`assemble` merges fragments, refusing clashing names, and `Program.render` prints
PRISM-language text that PRISM 4.x and Storm both accept.

Guard conjuncts are how a part restricts actions it does not own, e.g. "a move may only
enter a free point": `Fragment.guards` maps an action to expressions that are conjoined
to the guard of every command with that action in the *first* module (in assembly order)
that has the action; conjuncts for actions no module has constrain nothing and are
dropped. Under PRISM's synchronous composition, conjoining to one module's commands is
the same as conjoining to all of them, so this adds no semantics beyond PRISM's own,
and parts that add their own synchronising modules (a battery module on `[north]`, say)
keep working.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol

from verifly.model.names import check_ident


@dataclass(frozen=True)
class Variable:
    """A bounded integer module variable; PRISM requires the initial value in range."""

    name: str
    lo: int
    hi: int
    init: int

    def __post_init__(self) -> None:
        check_ident(self.name)
        if not self.lo <= self.init <= self.hi:
            raise ValueError(
                f"initial value {self.init} of {self.name} outside its range [{self.lo}..{self.hi}]"
            )

    def render(self) -> str:
        """The declaration; a one-value range is widened by one (see below)."""
        # PRISM refuses `[0..0]` ("Invalid range"). Widening to `[0..1]` is sound: the
        # model's updates keep the variable in its range (PRISM checks that on every
        # reachable state), so the extra value is never reached and no state is added.
        hi = self.hi if self.hi > self.lo else self.lo + 1
        return f"{self.name} : [{self.lo}..{hi}] init {self.init};"


@dataclass(frozen=True)
class Command:
    """`[action] guard -> update;` (one deterministic update; `true` for none)."""

    action: str
    guard: str
    update: str = "true"

    def __post_init__(self) -> None:
        # Every command is labelled: PRISM strategies and Storm choice labels name actions.
        check_ident(self.action)


@dataclass(frozen=True)
class Module:
    name: str
    variables: tuple[Variable, ...] = ()
    commands: tuple[Command, ...] = ()

    def __post_init__(self) -> None:
        check_ident(self.name)


@dataclass(frozen=True)
class RewardItem:
    """One item of a reward structure: `[action] guard : value;` (action None: state reward)."""

    structure: str
    action: str | None
    guard: str
    value: str


@dataclass(frozen=True)
class Fragment:
    """What one part adds to a program."""

    comment: str = ""
    constants: tuple[tuple[str, int], ...] = ()
    formulas: tuple[tuple[str, str], ...] = ()
    modules: tuple[Module, ...] = ()
    guards: tuple[tuple[str, str], ...] = ()
    labels: tuple[tuple[str, str], ...] = ()
    rewards: tuple[RewardItem, ...] = ()
    properties: tuple[str, ...] = ()


class Part(Protocol):
    """Anything that contributes a fragment to a program."""

    def fragment(self) -> Fragment: ...


@dataclass(frozen=True)
class Program:
    """An MDP in the PRISM language, plus the properties asked of it."""

    fragments: tuple[Fragment, ...]
    header: tuple[str, ...] = ()
    model_type: str = "mdp"

    @property
    def modules(self) -> list[Module]:
        return [m for f in self.fragments for m in f.modules]

    @property
    def variables(self) -> list[Variable]:
        return [v for m in self.modules for v in m.variables]

    @property
    def actions(self) -> list[str]:
        """Actions of all commands, in order of first appearance."""
        seen: dict[str, None] = {}
        for m in self.modules:
            for c in m.commands:
                seen.setdefault(c.action, None)
        return list(seen)

    @property
    def properties(self) -> list[str]:
        return [p for f in self.fragments for p in f.properties]

    @property
    def labels(self) -> list[str]:
        return [name for f in self.fragments for name, _ in f.labels]

    def _guards(self) -> dict[tuple[int, int], str]:
        """Guard text per (module, command) index, with the guard conjuncts applied."""
        conj: dict[str, list[str]] = {}
        for f in self.fragments:
            for action, expr in f.guards:
                conj.setdefault(action, []).append(expr)
        owner: dict[str, int] = {}
        for mi, m in enumerate(self.modules):
            for c in m.commands:
                owner.setdefault(c.action, mi)
        out: dict[tuple[int, int], str] = {}
        for mi, m in enumerate(self.modules):
            for ci, c in enumerate(m.commands):
                extra = conj.get(c.action, []) if owner[c.action] == mi else []
                out[mi, ci] = " & ".join([c.guard, *extra])
        return out

    def render(self) -> str:
        """PRISM-language text: declarations (constants, formulas) first, then modules,
        labels and rewards; each block under its part's comment."""
        lines: list[str] = [f"// {h}" if h else "//" for h in self.header]
        lines.append(self.model_type)
        guards = self._guards()

        def comment(f: Fragment) -> list[str]:
            return [f"// {c}" for c in f.comment.splitlines()]

        for f in self.fragments:
            if f.constants or f.formulas:
                lines.append("")
                lines.extend(comment(f) if not f.modules else [])
                lines.extend(f"const int {name} = {value};" for name, value in f.constants)
                lines.extend(f"formula {name} = {expr};" for name, expr in f.formulas)
        mi = 0
        for f in self.fragments:
            for m in f.modules:
                lines.append("")
                lines.extend(comment(f) if m is f.modules[0] else [])
                lines.append(f"module {m.name}")
                lines.extend(f"  {v.render()}" for v in m.variables)
                for ci, c in enumerate(m.commands):
                    lines.append(f"  [{c.action}] {guards[mi, ci]} -> {c.update};")
                lines.append("endmodule")
                mi += 1
        labels = [(n, e) for f in self.fragments for n, e in f.labels]
        if labels:
            lines.append("")
            lines.extend(f'label "{name}" = {expr};' for name, expr in labels)
        rewards: dict[str, list[RewardItem]] = {}
        for f in self.fragments:
            for r in f.rewards:
                rewards.setdefault(r.structure, []).append(r)
        for name, items in rewards.items():
            lines.append("")
            lines.append(f'rewards "{name}"')
            for r in items:
                act = f"[{r.action}] " if r.action is not None else ""
                lines.append(f"  {act}{r.guard} : {r.value};")
            lines.append("endrewards")
        return "\n".join(lines) + "\n"


def assemble(parts: Iterable[Part | Fragment], *, header: Sequence[str] = ()) -> Program:
    """Merge the parts' fragments into one program; names must not clash."""
    fragments = tuple(p if isinstance(p, Fragment) else p.fragment() for p in parts)
    seen: dict[str, str] = {}

    def claim(kind: str, name: str) -> None:
        check_ident(name)
        if name in seen:
            raise ValueError(f"{kind} {name!r} clashes with a {seen[name]} of the same name")
        seen[name] = kind

    labels: set[str] = set()
    for f in fragments:
        for name, _ in f.constants:
            claim("constant", name)
        for name, _ in f.formulas:
            claim("formula", name)
        for m in f.modules:
            claim("module", m.name)
            for v in m.variables:
                claim("variable", v.name)
        for name, _ in f.labels:
            if name in labels:
                raise ValueError(f"label {name!r} defined twice")
            labels.add(name)
    return Program(fragments, header=tuple(header))
