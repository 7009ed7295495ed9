"""Shared test set-up: hypothesis kept bounded, the `needs_prism` fixture, and the tiers.

`needs_prism` (used by every `prism`-marked test) gives the PRISM executable, or skips
with the reason when PRISM cannot run here. In CI (`CI=true`) with the shared PRISM build
present (`../shared/tools/prism/bin/prism`), a PRISM that does not run is a failure,
not a skip: CI must test against the real tool.

Tiers. Every test is `unit` or `slow`, assigned here at collection: `slow` when it starts
a simulator, a flight, a subprocess, a Dask cluster or PRISM, `unit` otherwise. `bash run
test-fast` runs `-m "not slow"`; `bash run test` runs both. `unit` is never written by
hand; `slow` may be (a test slow for another reason), but the rule below needs no help.

The rule is mechanical. A test is `slow` when it carries a `prism`, `airsim_legacy` or
`slow` marker, or when the code it reaches does one of the things in `STARTS`: calls
`Simulator(...)`, `run_mission(...)`, `Pilot(...)`, the `fly` command function,
`verifly.fly(...)`, `verifly.sweep(...)`, `cross_check(...)`, `PrismEngine(...)` or the
sweep's `connect` / `run_sweep`; uses
`subprocess`, `multiprocessing` or `distributed`; or calls the CLI's `main` and reaches
one of `CLI_WORDS` (`"fly"`, `"sim"`, `"sweep"`, `"prism"`, `"--cross-check"`) as a
string. A `main(["fly", ...])` that stops at bad input is `slow` too: the rule reads code,
not outcomes.

"The code it reaches" is read from the source (`ast`), not run: the test's own top-level
function or class (decorators and parametrize arguments included), every fixture it
requests (the whole closure) and the module's xunit `setup_*` functions, and from those,
transitively, every function or class defined under `tests/`, under `examples/` (the
shipped examples, loaded as modules by tests/test_examples.py) or in `verifly.testing`
(the package's test support) that they name: helpers in `*_helpers.py`, oracles, another
test module's functions, an example's `run`, `verifly.testing.worlds.fly_builtin`. Names are resolved in their
own module, imports inside functions included, so `from test_fault_link import fly as
fly_link` is followed and `import subprocess as sp` still counts as `subprocess`; type
annotations are not read. Strings in module-level constants the code names (say
`ARGV = ["fly", ...]`) count as reached. A test whose function is not in its module's
source (made by a library) is read as its whole module. The reason is kept on the
marker: `item.get_closest_marker("slow").kwargs["why"]`.

The guard makes the rule safe to get wrong in one direction only: while a `unit` test
runs, starting a process (`subprocess.Popen`, `os.system`, `os.posix_spawn`, `os.fork`, a
`multiprocessing` process) or a simulator (`verifly.sim.server.Simulator.start`) raises
`UnitTierLeak`, and a leak the code under test swallowed still fails the test at
teardown. A test that fails so needs a new entry in `STARTS` (or `CLI_WORDS`), not a
hand-written marker. One child is allowed: Storm's solver child
(`verifly.engines.storm.child`), forked in milliseconds from a forkserver that has stormpy
loaded. Every Storm solve with a time-out runs in one, so a unit tier without it would
hold no planning test.
"""

from __future__ import annotations

import ast
import gc
import importlib
import multiprocessing.process
import os
import shutil
import subprocess
import sys
import types
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "verifly",
    deadline=None,
    max_examples=int(os.environ.get("VERIFLY_HYPOTHESIS_EXAMPLES", "60")),
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
settings.load_profile("verifly")


@pytest.fixture(autouse=True)
def _no_gc_during_hypothesis(request: pytest.FixtureRequest) -> Iterator[None]:
    """Collect garbage before a hypothesis test and keep the cyclic GC off during it.

    Hypothesis parses each test's source (`inspect.getsource` -> `ast.parse`). On CPython
    3.11 a finalizer that the GC runs in the middle of that parse (say, of a client's
    pending tornado task left by an earlier simulator test) can trip "SystemError: AST
    constructor recursion depth mismatch" (python/cpython#106905). Seen once in a full run.
    """
    uses_hypothesis = getattr(request.function, "is_hypothesis_test", False) or (
        "stateful" in request.node.nodeid
    )
    if not uses_hypothesis:
        yield
        return
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


SHARED_PRISM = Path(__file__).resolve().parents[2] / "shared" / "tools" / "prism" / "bin" / "prism"


def _in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


@pytest.fixture(scope="session")
def prism_must_run() -> bool:
    """Whether PRISM has to run here: in CI, with the shared PRISM build present."""
    return _in_ci() and SHARED_PRISM.exists()


@pytest.fixture(scope="session")
def prism_exe() -> str:
    """The PRISM executable that runs here (``prism -version`` answered)."""
    from verifly.engines.prism.engine import PrismEngine

    exe = os.environ.get("VERIFLY_PRISM") or shutil.which("prism")
    ok, why = PrismEngine(exe).available() if exe else (False, "PRISM not on PATH")
    if ok:
        assert exe is not None
        return exe
    reason = f"PRISM cannot run here: {why}"
    if _in_ci() and SHARED_PRISM.exists():  # as prism_must_run
        pytest.fail(f"CI has PRISM at {SHARED_PRISM} but a prism test could not use it: {why}")
    pytest.skip(reason)


@pytest.fixture
def needs_prism(prism_exe: str) -> str:
    """For `prism`-marked tests: PRISM's path, or skip (fail in CI) saying why."""
    return prism_exe


TESTS = Path(__file__).resolve().parent
EXAMPLES = TESTS.parent / "examples"  # the shipped examples, which tests/test_examples.py runs

# What puts a test in the slow tier when the code it reaches names it: a module, or a
# `module.qualname` that counts when called (the trailing "()"). Prefixes match: the key
# "subprocess" takes in `subprocess.run`.
STARTS: dict[str, str] = {
    "verifly.sim.server.Simulator()": "a simulator",
    "verifly.controller.mission.run_mission()": "a flight",
    "verifly.controller.pilot.Pilot()": "a flight (the pilot, on any vehicle)",
    "verifly.cli.fly.fly()": "a flight",
    "verifly.api.fly()": "a flight",
    "verifly.api.sweep()": "a Dask cluster",
    "verifly.testing.worlds.fly_builtin()": "a flight",
    "verifly.sweep.runner.connect()": "a Dask cluster",
    "verifly.sweep.runner.run_sweep()": "a Dask cluster",
    "verifly.crosscheck.cross_check()": "PRISM (when it runs here)",
    "verifly.engines.prism.engine.PrismEngine()": "PRISM",
    "subprocess": "a subprocess",
    "multiprocessing": "a subprocess",
    "distributed": "a Dask cluster",
}
# The CLI's entry point, and the words that make a call of it slow when the code reaches
# them as strings (a subcommand or an option).
CLI_MAIN = "verifly.cli.main.main()"
CLI_WORDS: dict[str, str] = {
    "fly": "a flight",
    "sim": "a simulator",
    "sweep": "a Dask cluster",
    "prism": "PRISM",
    "--cross-check": "PRISM (when it runs here)",
}
SLOW_MARKERS = ("prism", "airsim_legacy", "slow")
XUNIT = ("setup_module", "teardown_module", "setup_function", "teardown_function")
# Fixtures that say nothing about what a test starts (the guard itself names subprocess).
NEUTRAL_FIXTURES = frozenset({"_unit_tier_guard"})


@dataclass(frozen=True)
class Unit:
    """One top-level function or class of a module under tests/, read (not run)."""

    where: str  # "module.py::name", for the reason
    starts: str | None  # what it starts by STARTS, itself
    calls_main: bool  # calls the CLI's `main`
    words: frozenset[str]  # the CLI_WORDS among the strings it reaches
    follows: tuple[Any, ...]  # the functions and classes under tests/ it names


@cache
def _test_module(name: str) -> bool:
    """Whether the rule reads module `name`: tests/, examples/ and the package's test support."""
    if name == "verifly.testing" or name.startswith("verifly.testing."):
        return True
    file = getattr(sys.modules.get(name), "__file__", None)
    if file is None:
        return False
    path = Path(file).resolve()
    return path.is_relative_to(TESTS) or path.is_relative_to(EXAMPLES)


def _under_tests(obj: object) -> bool:
    module = getattr(obj, "__module__", None)
    return isinstance(module, str) and _test_module(module)


def _qualified(obj: object) -> str | None:
    if isinstance(obj, types.ModuleType):
        return obj.__name__
    module, qual = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
    return f"{module}.{qual}" if isinstance(module, str) and isinstance(qual, str) else None


def _what_starts(name: str) -> str | None:
    for key, what in STARTS.items():
        if name == key or (not key.endswith("()") and name.startswith(key + ".")):
            return f"{what}: {name.removesuffix('()')}"
    return None


def _strings_of(value: object, budget: int = 1000) -> set[str]:
    """The strings in a constant a test names (a str, or containers of them, bounded)."""
    out: set[str] = set()
    todo = [value]
    while todo and budget > 0:
        v = todo.pop()
        budget -= 1
        if isinstance(v, str):
            out.add(v)
        elif isinstance(v, list | tuple | set | frozenset | dict):
            todo += list(v)[:budget]
    return out


_MISSING = object()


def _resolve(node: ast.expr, ns: dict[str, Any]) -> Any:
    """What a name or dotted name means in module namespace `ns` (or _MISSING)."""
    if isinstance(node, ast.Name):
        return ns.get(node.id, _MISSING)
    if isinstance(node, ast.Attribute):
        base = _resolve(node.value, ns)
        if isinstance(base, types.ModuleType | type):
            return getattr(base, node.attr, _MISSING)
    return _MISSING


def _imported(module: str, name: str | None = None) -> Any:
    """`module` imported (its attribute `name`, if given), as the test would, or _MISSING."""
    try:
        mod = importlib.import_module(module)
    except Exception:  # a test's own import failing is the test's business, not the tier's
        return _MISSING
    return mod if name is None else getattr(mod, name, _MISSING)


def _bound_by(imp: ast.Import | ast.ImportFrom) -> Iterator[tuple[str, Any]]:
    """The names an import statement inside a function binds, and what to."""
    if isinstance(imp, ast.ImportFrom):
        if imp.module and not imp.level:
            for alias in imp.names:
                yield alias.asname or alias.name, _imported(imp.module, alias.name)
        return
    for alias in imp.names:
        if alias.asname:
            yield alias.asname, _imported(alias.name)
        elif _imported(alias.name) is not _MISSING:
            top = alias.name.partition(".")[0]
            yield top, _imported(top)


def _walk(node: ast.AST) -> Iterator[ast.AST]:
    """`ast.walk` without type annotations: naming a type starts nothing."""
    todo = [node]
    while todo:
        sub = todo.pop()
        yield sub
        for field, value in ast.iter_fields(sub):
            if field in ("annotation", "returns"):
                continue
            for child in value if isinstance(value, list) else [value]:
                if isinstance(child, ast.AST):
                    todo.append(child)


def _read(node: ast.AST, module: types.ModuleType, where: str) -> Unit:
    """`node` read in `module`'s namespace, plus the imports inside it."""
    ns = dict(vars(module))
    refs: list[tuple[ast.expr, bool]] = []
    strings: set[str] = set()
    for sub in _walk(node):
        if isinstance(sub, ast.Constant) and isinstance(sub.value, str):
            strings.add(sub.value)
        elif isinstance(sub, ast.Import | ast.ImportFrom):
            ns.update((k, v) for k, v in _bound_by(sub) if v is not _MISSING)
        elif isinstance(sub, ast.Call):
            refs.append((sub.func, True))
        elif isinstance(sub, ast.Name | ast.Attribute):
            refs.append((sub, False))
    starts: str | None = None
    calls_main = False
    follows: list[Any] = []
    for ref, called in refs:
        obj = _resolve(ref, ns)
        if obj is _MISSING:
            continue
        name = _qualified(obj)
        if name is not None:
            name += "()" if called else ""
            starts = starts or _what_starts(name)
            calls_main = calls_main or name == CLI_MAIN
        if called:
            continue
        if isinstance(obj, types.FunctionType | type):
            if _under_tests(obj):
                follows.append(obj)
        elif not isinstance(obj, types.ModuleType):
            strings |= _strings_of(obj)  # a module-level constant, say ARGV = ["fly", ...]
    words = frozenset(strings & CLI_WORDS.keys())
    return Unit(where, starts, calls_main, words, tuple(dict.fromkeys(follows)))


@cache
def _module_ast(file: str) -> ast.Module:
    return ast.parse(Path(file).read_text(encoding="utf-8"), filename=file)


def _unit_of(obj: Any) -> Unit | None:
    """The top-level function or class under tests/ that defines `obj`, read."""
    return _unit_named(obj.__module__, getattr(obj, "__qualname__", "").split(".")[0])


@cache
def _unit_named(module_name: str, top: str) -> Unit | None:
    module = sys.modules.get(module_name)
    file = getattr(module, "__file__", None)
    if module is None or file is None:
        return None
    defs = ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef
    for node in _module_ast(file).body:
        if isinstance(node, defs) and node.name == top:
            return _read(node, module, f"{Path(file).name}::{top}")
    return None


@cache
def _module_unit(module: types.ModuleType) -> Unit:
    file = module.__file__
    assert file is not None
    return _read(_module_ast(file), module, Path(file).name)


@cache
def _reach(root: Unit) -> tuple[str | None, bool, frozenset[str]]:
    """What the code reachable from `root` starts (the chain to it, or None), whether it
    calls the CLI's `main`, and the CLI words it reaches."""
    seen: set[str] = set()
    calls_main = False
    words: set[str] = set()
    stack = [(root, root.where)]
    while stack:
        unit, chain = stack.pop()
        if unit.where in seen:
            continue
        seen.add(unit.where)
        if unit.starts is not None:
            return f"{chain} starts {unit.starts}", True, frozenset()
        calls_main |= unit.calls_main
        words |= unit.words
        for obj in unit.follows:
            nxt = _unit_of(obj)
            if nxt is not None:
                stack.append((nxt, f"{chain} -> {nxt.where}"))
    return None, calls_main, frozenset(words)


def _fixture_funcs(item: pytest.Item) -> Iterator[Callable[..., Any]]:
    info = getattr(item, "_fixtureinfo", None)
    defs = getattr(info, "name2fixturedefs", {})
    for name in getattr(item, "fixturenames", ()):
        if name in NEUTRAL_FIXTURES or not defs.get(name):
            continue
        func = defs[name][-1].func
        if _under_tests(func):
            yield func


def slow_because(item: pytest.Item) -> str | None:
    """Why `item` belongs to the slow tier (see the module doc), or None for the unit tier.

    `main` and a CLI word count together wherever each is reached: `main` in a helper and
    "fly" in the test that calls it make the test slow.
    """
    for marker in SLOW_MARKERS:
        if item.get_closest_marker(marker):
            return f"marked {marker}"
    module = getattr(item, "module", None)
    if module is None or getattr(item, "function", None) is None:
        return "not a Python test function"
    # By the name it has in the source: a wrapper's qualname (hypothesis's `accept.<locals>`)
    # is not.
    cls = getattr(item, "cls", None)
    own = _unit_named(module.__name__, cls.__name__ if cls else getattr(item, "originalname", ""))
    roots: list[Unit | None] = [own if own is not None else _module_unit(module)]
    roots += [_unit_of(f) for f in _fixture_funcs(item)]
    roots += [_unit_of(getattr(module, n)) for n in XUNIT if callable(getattr(module, n, None))]
    calls_main = False
    params = getattr(getattr(item, "callspec", None), "params", {})
    words = _strings_of(list(params.values())) & CLI_WORDS.keys()
    for root in roots:
        if root is None:
            continue
        why, main, more = _reach(root)
        if why is not None:
            return why
        calls_main |= main
        words |= more
    if calls_main and words:
        word = min(words)
        return f"{item.name} calls verifly.cli.main.main and reaches {word!r}: {CLI_WORDS[word]}"
    return None


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Every `prism`-marked test gets `needs_prism`, so none can run without PRISM; every
    test gets its tier, `slow` (with the reason) or `unit` (see the module doc)."""
    for item in items:
        if item.get_closest_marker("prism") and "needs_prism" not in getattr(
            item, "fixturenames", ()
        ):
            item.fixturenames.append("needs_prism")  # type: ignore[attr-defined]
    for item in items:
        why = slow_because(item)
        if why is None:
            item.add_marker(pytest.mark.unit)
        elif not item.get_closest_marker("slow"):
            item.add_marker(pytest.mark.slow(why=why))


class UnitTierLeak(BaseException):
    """A `unit`-tier test started a process or a simulator (BaseException: code under
    test that catches Exception cannot hide it)."""


def _storm_child(process: multiprocessing.process.BaseProcess) -> bool:
    target = getattr(process, "_target", None)
    return getattr(target, "__module__", None) == "verifly.engines.storm.child"


@pytest.fixture(autouse=True)
def _unit_tier_guard(
    request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch
) -> Iterator[None]:
    """In a `unit` test, starting a process or a simulator fails the test (module doc)."""
    if request.node.get_closest_marker("slow") is not None:
        yield
        return
    from verifly.sim.server import Simulator

    leaks: list[str] = []

    def refuse(what: str) -> Callable[..., Any]:
        def refused(*args: Any, **kwargs: Any) -> Any:
            leaks.append(what)
            raise UnitTierLeak(
                f"{request.node.nodeid} is in the unit tier but started {what}: add what it"
                " calls to STARTS (or CLI_WORDS) in tests/conftest.py"
            )

        return refused

    process_start = multiprocessing.process.BaseProcess.start

    def start(self: multiprocessing.process.BaseProcess) -> None:
        if not _storm_child(self):
            refuse(f"a multiprocessing process ({self.name})")()
        process_start(self)

    monkeypatch.setattr(subprocess.Popen, "_execute_child", refuse("a subprocess"))
    for name in ("system", "posix_spawn", "posix_spawnp", "fork"):
        monkeypatch.setattr(os, name, refuse(f"a process (os.{name})"))
    monkeypatch.setattr(multiprocessing.process.BaseProcess, "start", start)
    monkeypatch.setattr(Simulator, "start", refuse("a simulator (Simulator.start)"))
    yield
    if leaks and not request.node.stash.get(_CALL_FAILED, False):
        pytest.fail(f"unit-tier test started {leaks[0]} (and swallowed the UnitTierLeak)")


_CALL_FAILED = pytest.StashKey[bool]()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Any:
    """Keep whether the call failed, so the guard reports a leak once, not twice."""
    report = yield
    if report.when == "call":
        item.stash[_CALL_FAILED] = report.failed
    return report


def pytest_collection_finish(session: pytest.Session) -> None:
    """Freeze what collection left alive out of the cyclic GC's reach.

    The imported modules and hypothesis's strategies live for the whole session; frozen
    (`gc.freeze`), they are not walked again by each full collection, the one before
    every hypothesis test (`_no_gc_during_hypothesis`) or the interpreter's own: with
    every test module imported, a full collection took 0.17 s, each.
    """
    gc.collect()
    gc.freeze()
