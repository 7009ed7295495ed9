"""The types a user sees stay trustworthy: few `Any`, a fully annotated public face.

`mypy` itself runs in `bash run types` (and CI); these tests hold the two things that
can drift without it failing: the number of `Any` in src/verifly (kept for the I/O edges:
JSON, msgpack, TOML, subprocess output, stormpy objects without stubs) and the
`--strict` section of pyproject.toml that the public modules are checked under.
"""

from __future__ import annotations

import ast
import inspect
import tomllib
import types
from pathlib import Path

import pytest

import verifly

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "verifly"

# The ceiling for `any_count()`. Lower it when an `Any` goes; never raise it to let one in.
ANY_LIMIT = 60

# What `mypy --strict` turns on, as per-module flags. `strict = true` in an override is
# accepted by mypy 2.5 but then applies to every module, so pyproject.toml lists these.
STRICT_FLAGS = {
    "disallow_any_generics": True,
    "disallow_subclassing_any": True,
    "disallow_untyped_calls": True,
    "disallow_untyped_defs": True,
    "disallow_incomplete_defs": True,
    "check_untyped_defs": True,
    "disallow_untyped_decorators": True,
    "warn_unused_ignores": True,
    "warn_return_any": True,
    "implicit_reexport": False,
    "strict_equality": True,
    "extra_checks": True,
}

# `verifly/__init__.py`'s modules and the ones its public signatures hand a user.
PUBLIC_MODULES = {
    "verifly",
    "verifly.api",
    "verifly.errors",
    "verifly.scenario",
    "verifly.planning.result",
    "verifly.controller.result",
    # The types those signatures hand a user: Event, MissionState, CrossCheck, SweepRun,
    # JsonObject, the options' checks, the world's Index3 / Vec3 / World.
    "verifly.controller.state",
    "verifly.crosscheck",
    "verifly.jsondata",
    "verifly.options",
    "verifly.scenarios",
    "verifly.sweep.runner",
    "verifly.world",
}


def _is_any(node: ast.AST) -> bool:
    if isinstance(node, ast.Name):
        return node.id == "Any"
    return isinstance(node, ast.Attribute) and node.attr == "Any"


def any_count(source: str) -> int:
    """Every `Any` (a name or `typing.Any`) in the code, string annotations included.

    Aliases (`X = dict[str, Any]`), casts and TypeVar bounds count, not only annotations,
    so an `Any` cannot hide behind a name; `from typing import Any` is not a `Name` node.
    """
    count = 0
    for node in ast.walk(ast.parse(source)):
        if _is_any(node):
            count += 1
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            try:
                inner = ast.parse(node.value, mode="eval")
            except SyntaxError:
                continue
            count += sum(_is_any(n) for n in ast.walk(inner))
    return count


def test_any_count_rule() -> None:
    src = (
        "from typing import Any\nimport typing\n"
        "x: dict[str, Any] = {}\ny: 'list[Any]'\nZ = typing.Any\n"
        "def f(a: Any, *b: Any) -> 'Any': ...\ns = 'Any is a word, not a name here'\n"
    )
    assert any_count(src) == 6


def test_any_stays_below_the_limit() -> None:
    per_file = {
        str(p.relative_to(SRC)): any_count(p.read_text(encoding="utf-8"))
        for p in sorted(SRC.rglob("*.py"))
    }
    total = sum(per_file.values())
    worst = sorted(per_file.items(), key=lambda kv: -kv[1])[:5]
    assert total < ANY_LIMIT, f"{total} Any in src/verifly (limit {ANY_LIMIT}); most: {worst}"


def _overrides() -> list[dict[str, object]]:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    overrides: list[dict[str, object]] = config["tool"]["mypy"]["overrides"]
    return overrides


def test_public_modules_are_checked_strictly() -> None:
    overrides = _overrides()
    assert not any("strict" in o for o in overrides), "per-module `strict` leaks to all modules"
    strict = [o for o in overrides if "disallow_untyped_defs" in o]
    assert len(strict) == 1
    modules = strict[0]["module"]
    assert isinstance(modules, list)
    assert set(modules) >= PUBLIC_MODULES
    assert {k: v for k, v in strict[0].items() if k != "module"} == STRICT_FLAGS


def _public_callables() -> list[tuple[str, object]]:
    found: list[tuple[str, object]] = []
    for name in verifly.__all__:
        obj = getattr(verifly, name)
        if isinstance(obj, types.FunctionType):
            found.append((name, obj))
        elif isinstance(obj, type) and obj.__module__.startswith("verifly"):
            for attr, member in vars(obj).items():
                if attr.startswith("_") and attr != "__init__":
                    continue
                if isinstance(member, property):
                    member = member.fget
                elif isinstance(member, (staticmethod, classmethod)):
                    member = member.__func__
                if isinstance(member, types.FunctionType):
                    found.append((f"{name}.{attr}", member))
    return found


PUBLIC = _public_callables()


@pytest.mark.parametrize(("name", "func"), PUBLIC, ids=[name for name, _ in PUBLIC])
def test_public_signatures_are_annotated(name: str, func: object) -> None:
    assert callable(func)
    sig = inspect.signature(func)
    params = [p for p in sig.parameters.values() if p.name not in ("self", "cls")]
    missing = [p.name for p in params if p.annotation is inspect.Parameter.empty]
    assert not missing, f"{name}: parameters without a type: {missing}"
    if name.rsplit(".", 1)[-1] != "__init__":
        assert sig.return_annotation is not inspect.Signature.empty, f"{name}: no return type"


def test_every_public_name_is_reached() -> None:
    names = {n.split(".")[0] for n, _ in PUBLIC}
    assert {"load", "plan", "fly", "sweep", "check", "Plan", "MissionResult"} <= names
