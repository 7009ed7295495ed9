"""Layers point down: each package imports none of the layers above it.

`cli` -> `api` -> `controller`, `sweep` -> `worldbuild` (with `discovery`, `simclient`),
`planning` -> `engines` -> `model` -> `world`, `scenario`; `sim` knows none of the
planner. World construction is shared by plan and fly, so it sits below the controller;
the API is the library's face, so it knows nothing of the command line that is one of
its clients. Read from the source with `ast`, every import counted: at module level,
inside functions, and under `if TYPE_CHECKING:` (a type-only import still draws the
arrow in a reader's head).
Within `engines`, the contract (`base.py`) imports no engine, and no engine package
(`storm`, `prism`) imports another.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import verifly

ROOT = Path(verifly.__file__).parent
# A layer is a package (its folder) or a module (`name.py`).
FORBIDDEN = {
    "model": ("engines", "planning", "controller", "cli", "sweep", "api", "worldbuild"),
    "engines": ("planning", "controller", "cli", "sweep", "api", "worldbuild"),
    "planning": ("controller", "cli", "sweep", "api", "worldbuild"),
    "sim": ("model", "engines", "planning", "controller", "cli", "sweep", "api", "worldbuild"),
    "worldbuild": ("controller", "cli", "sweep", "api"),
    "discovery": ("controller", "cli", "sweep", "api", "worldbuild"),
    "simclient": ("controller", "cli", "sweep", "api", "worldbuild"),
    "api": ("cli",),
}


def files_of(layer: str) -> list[Path]:
    """The source files of a layer: a package's every module, or the one module."""
    folder = ROOT / layer
    return sorted(folder.rglob("*.py")) if folder.is_dir() else [ROOT / f"{layer}.py"]


def imports_of(path: Path) -> list[tuple[int, str]]:
    """(line, dotted name) of every verifly module a file imports, anywhere in it."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.startswith("verifly")]
        elif (
            isinstance(node, ast.ImportFrom)
            and node.module
            and node.level == 0
            and node.module.startswith("verifly")
        ):
            out.append((node.lineno, node.module))
    return out


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_a_layer_imports_nothing_above_it(layer: str) -> None:
    above = tuple(f"verifly.{p}" for p in FORBIDDEN[layer])
    wrong = [
        f"{f.relative_to(ROOT)}:{line} imports {name}"
        for f in files_of(layer)
        for line, name in imports_of(f)
        if any(name == a or name.startswith(a + ".") for a in above)
    ]
    assert not wrong, "\n".join(wrong)


def test_every_layer_exists() -> None:
    """A layer renamed or moved away would pass the rule above by having no files."""
    assert all(f.is_file() for layer in FORBIDDEN for f in files_of(layer))
    assert all(files_of(layer) for layer in FORBIDDEN)


def test_the_rule_sees_a_type_only_import(tmp_path: Path) -> None:
    f = tmp_path / "m.py"
    f.write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
        "    from verifly.planning.front import plan\n"
        "def g():\n    import verifly.controller\n",
        encoding="utf-8",
    )
    assert [n for _, n in imports_of(f)] == ["verifly.planning.front", "verifly.controller"]


CONTRACT = ROOT / "engines" / "base.py"
ENGINE_PACKAGES = ("storm", "prism")


def test_the_engine_contract_names_no_concrete_engine() -> None:
    """engines/base.py is what every engine implements: it imports no engine package
    (nor anything else under engines/), type-only imports included."""
    wrong = [
        f"engines/base.py:{line} imports {name}"
        for line, name in imports_of(CONTRACT)
        if name == "verifly.engines" or name.startswith("verifly.engines.")
    ]
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize("engine", ENGINE_PACKAGES)
def test_an_engine_imports_no_other_engine(engine: str) -> None:
    others = tuple(f"verifly.engines.{e}" for e in ENGINE_PACKAGES if e != engine)
    wrong = [
        f"{f.relative_to(ROOT)}:{line} imports {name}"
        for f in sorted((ROOT / "engines" / engine).rglob("*.py"))
        for line, name in imports_of(f)
        if any(name == o or name.startswith(o + ".") for o in others)
    ]
    assert not wrong, "\n".join(wrong)
