"""Generated names never collide with PRISM's keywords.

Two checks: every identifier in every model verifly writes for the bundled scenarios
(both encodings, mission, wind and other-drone models) is outside `RESERVED`; and
`PRISM_KEYWORDS` is the list the installed PRISM itself reports
(`parser.PrismParser.getListOfKeywords()`, through `jshell` on PRISM's jar).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from verifly.crosscheck import scenario_model
from verifly.model import build_model
from verifly.model.names import PRISM_KEYWORDS, RESERVED, check_ident
from verifly.model.program import Module, Variable
from verifly.scenario import load_scenario
from verifly.scenarios import bundled_names, resolve
from verifly.world import World

_DECLARED = re.compile(
    r"^\s*(?:module\s+(\w+)|const\s+int\s+(\w+)|formula\s+(\w+)|(\w+)\s*:\s*\[|\s*\[(\w+)\])",
    re.MULTILINE,
)


def identifiers(text: str) -> set[str]:
    """Modules, constants, formulas, variables and actions declared in PRISM text."""
    return {g for m in _DECLARED.finditer(text) for g in m.groups() if g}


def models() -> list[tuple[str, str]]:
    out = []
    for name in bundled_names():
        sc = load_scenario(resolve(name))
        out.append((name, scenario_model(sc).text))
        if name == "demo":
            out.append(("demo seed", build_model(World.from_scenario(sc), encoding="seed").text))
    return out


@pytest.mark.parametrize(("name", "text"), models(), ids=[n for n, _ in models()])
def test_no_generated_name_is_reserved(name: str, text: str) -> None:
    names = identifiers(text)
    assert {"x", "y", "z"} <= names or {"x_pos", "y_pos", "z_pos"} <= names
    assert not names & RESERVED, f"{name}: {sorted(names & RESERVED)}"


def test_the_builder_refuses_a_keyword() -> None:
    for word in ("clock", "rate", "init", "min", "max", "Pmax", "floor"):
        with pytest.raises(ValueError, match="keyword"):
            check_ident(word)
        with pytest.raises(ValueError, match="keyword"):
            Module(word)
        with pytest.raises(ValueError, match="keyword"):
            Variable(word, 0, 1, 0)
    assert check_ident("timer") == "timer"


@pytest.mark.prism
def test_keyword_list_is_prisms_own(needs_prism: str, tmp_path: Path) -> None:
    jar = Path(os.path.realpath(needs_prism)).parent.parent / "lib" / "prism.jar"
    jshell = shutil.which("jshell")
    if not jar.exists() or jshell is None:
        pytest.skip(f"need PRISM's jar ({jar}) and jshell to ask PRISM for its keywords")
    script = tmp_path / "kw.jsh"
    script.write_text(
        'System.out.println("KEYWORDS " + String.join(" ", '
        "parser.PrismParser.getListOfKeywords()));\n/exit\n"
    )
    run = subprocess.run([jshell, "--class-path", str(jar), "-q", str(script)],
                         capture_output=True, text=True, timeout=120,
                         env=dict(os.environ, JAVA_TOOL_OPTIONS="-Djava.util.prefs.userRoot="
                                  + str(tmp_path)))  # fmt: skip
    line = next(ln for ln in run.stdout.splitlines() if ln.startswith("KEYWORDS "))
    assert set(line.split()[1:]) == PRISM_KEYWORDS
