"""What a command imports: only what it uses. `verifly --help` loads none of verifly's
libraries; `verifly check` neither Storm nor the sweep and figure stack (it reads the
scene through the AirSim client's types, so that stays); `plan` adds Storm alone. Read
from `sys.modules` in a fresh interpreter, after the command ran."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

HEAVY = {
    "stormpy",
    "dask",
    "distributed",
    "scipy",
    "matplotlib",
    "pyarrow",
    "pandas",
    "cosysairsim",
    "msgpackrpc",
    "tornado",
}

PROBE = """
import json, sys
from verifly.cli.main import main
try:
    code = main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
sys.stdout.flush()
print(json.dumps({"code": code, "modules": sorted({m.split(".")[0] for m in sys.modules})}),
      file=sys.stderr)
"""


def loaded(cwd: Path, *argv: str) -> tuple[int, set[str]]:
    done = subprocess.run(
        [sys.executable, "-c", PROBE, *argv],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
    )
    report = json.loads(done.stderr.strip().splitlines()[-1])
    return report["code"], set(report["modules"])


RPC = {"cosysairsim", "msgpackrpc", "tornado"}


@pytest.mark.parametrize(
    ("argv", "allowed"),
    [
        (("--help",), set()),
        (("plan", "--help"), set()),
        (("check", "demo"), RPC),
        (("plan", "demo", "--json"), RPC | {"stormpy"}),
    ],
)
def test_a_command_loads_only_what_it_uses(
    argv: tuple[str, ...], allowed: set[str], tmp_path: Path
) -> None:
    code, modules = loaded(tmp_path, *argv)  # plan writes its run folder under ./runs
    assert code == 0
    assert modules & HEAVY <= allowed, sorted(modules & HEAVY - allowed)
