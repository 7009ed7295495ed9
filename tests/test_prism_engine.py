"""The PRISM command-line engine.

The parsers are tested on PRISM's own output in `test_prism_parsers.py`, the bundled
scenarios in `test_prism_scenarios.py`. Here: the engine end to end against the real
PRISM (marked `prism`) on small models whose answers are known by hand. The subprocess
machinery (missing executable, time-out, killing the child) is tested with real
executables that are not PRISM, which is honest for that machinery and nothing more.
"""

from __future__ import annotations

import math
import os
import stat
import time
from pathlib import Path

import pytest

from verifly.engines.prism.engine import (
    PrismEngine,
    resolve_executable,
)
from verifly.errors import EngineError, EngineTimeout, EngineUnavailable
from verifly.model.prism_model import PrismModel

# -- the executable ----------------------------------------------------------------------


def _script(path: Path, body: str) -> Path:
    path.write_text("#!/bin/sh\n" + body, encoding="utf-8")
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return path


CORRIDOR = PrismModel(
    name="corridor",
    text="""mdp

module corridor
  x : [0..5] init 0;
  [east] x<5 -> (x'=x+1);
  [west] x>0 -> (x'=x-1);
endmodule

label "goal" = x=5;

rewards "moves"
  [east] true : 1;
  [west] true : 1;
endrewards
""",
    objective='Rmin=? [ F "goal" ]',
    variables=("x",),
)


def test_missing_executable_is_unavailable_with_a_clear_message(tmp_path: Path) -> None:
    engine = PrismEngine(str(tmp_path / "no-such-prism"))
    ok, why = engine.available()
    assert not ok and "no-such-prism" in why and "not found" in why
    with pytest.raises(EngineUnavailable, match="not found"):
        engine.solve(CORRIDOR, workdir=tmp_path / "run", timeout=5)


def test_not_on_path_message_names_the_ways_out(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("VERIFLY_PRISM", raising=False)
    monkeypatch.setenv("PATH", "/nonexistent")
    engine = PrismEngine()
    ok, why = engine.available()
    assert not ok and "PRISM not on PATH" in why and "VERIFLY_PRISM" in why


def test_found_but_not_prism_is_unavailable(tmp_path: Path) -> None:
    fake = _script(tmp_path / "prism", "echo 'java: command not found' >&2\nexit 127\n")
    ok, why = PrismEngine(str(fake)).available()
    assert not ok and "java: command not found" in why


def test_timeout_kills_the_child_process_group(tmp_path: Path) -> None:
    """A real long-running executable stands in for a slow PRISM run.

    This tests the subprocess machinery honestly (time-out, process-group kill, the
    error raised), not PRISM: the script starts a grandchild `sleep` as PRISM's launcher
    starts a JVM, and both must be gone afterwards. No wall-clock bound: had the engine
    waited for the script, the 600 s sleep would outlast the test's own time-out.
    """
    pidfile = tmp_path / "child.pid"
    slow = _script(tmp_path / "slow-prism", f"sleep 600 &\necho $! > {pidfile}\nwait\n")
    engine = PrismEngine(str(slow), java_max_mem=None)
    with pytest.raises(EngineTimeout, match="within 1 s"):
        engine.solve(CORRIDOR, workdir=tmp_path / "run", timeout=1.0)
    child = int(pidfile.read_text())
    for _ in range(50):
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        pytest.fail(f"child {child} still alive after the time-out")


def test_resolve_executable_prefers_the_argument(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    exe = _script(tmp_path / "my-prism", "exit 0\n")
    monkeypatch.setenv("VERIFLY_PRISM", "/nonexistent/prism")
    assert resolve_executable(str(exe)) == str(exe)
    assert resolve_executable() is None


# -- end to end against a real PRISM ------------------------------------------------------


def _grid_model() -> PrismModel:
    # 3 x 3 grid, (1,1) blocked, from (0,0) to (2,2): 4 moves, around the block
    return PrismModel(
        name="grid",
        text="""mdp

formula blocked = (x=1 & y=1);

module drone
  x : [0..2] init 0;
  y : [0..2] init 0;
  [east]  x<2 & !(x+1=1 & y=1) -> (x'=x+1);
  [west]  x>0 & !(x-1=1 & y=1) -> (x'=x-1);
  [north] y<2 & !(x=1 & y+1=1) -> (y'=y+1);
  [south] y>0 & !(x=1 & y-1=1) -> (y'=y-1);
endmodule

label "goal" = x=2 & y=2;

rewards "moves"
  [east] true : 1;
  [west] true : 1;
  [north] true : 1;
  [south] true : 1;
endrewards
""",
        objective='Rmin=? [ F "goal" ]',
        variables=("x", "y"),
    )


@pytest.mark.prism
def test_prism_runs(needs_prism: str) -> None:
    ok, why = PrismEngine(needs_prism).available()
    assert ok, why


@pytest.mark.prism
def test_prism_corridor(needs_prism: str, tmp_path: Path) -> None:
    result = PrismEngine(needs_prism).solve(CORRIDOR, workdir=tmp_path, timeout=120)
    assert result.value == pytest.approx(5.0)
    assert [v["x"] for v in result.run] == [0, 1, 2, 3, 4, 5]
    assert result.states == 6


@pytest.mark.prism
def test_prism_grid_goes_around_the_block(needs_prism: str, tmp_path: Path) -> None:
    result = PrismEngine(needs_prism).solve(_grid_model(), workdir=tmp_path, timeout=120)
    assert result.value == pytest.approx(4.0)
    cells = [(v["x"], v["y"]) for v in result.run]
    assert cells[0] == (0, 0) and cells[-1] == (2, 2) and len(cells) == 5
    assert (1, 1) not in cells
    assert all(
        abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 for a, b in zip(cells, cells[1:], strict=False)
    )
    assert result.states == 8


@pytest.mark.prism
def test_prism_witness_mode(needs_prism: str, tmp_path: Path) -> None:
    result = PrismEngine(needs_prism, mode="witness").solve(CORRIDOR, workdir=tmp_path, timeout=120)
    assert [v["x"] for v in result.run][0] == 0 and result.run[-1]["x"] == 5
    assert math.isfinite(result.value)


@pytest.mark.prism
def test_prism_reports_out_of_range_initial_value(needs_prism: str, tmp_path: Path) -> None:
    bad = PrismModel(
        name="bad",
        text="mdp\nmodule m\n  x : [0..3] init 5;\n  [a] true -> (x'=x);\nendmodule\n"
        'label "goal" = x=3;\n',
        objective='Pmax=? [ F "goal" ]',
        variables=("x",),
    )
    with pytest.raises(EngineError, match="out of range"):
        PrismEngine(needs_prism).solve(bad, workdir=tmp_path, timeout=120)


def test_command_line() -> None:
    # The strategy as the induced chain of the states it reaches, with valuations
    # (PrismCL's -exportstrat options type=dot, reach=true, states=true), and PRISM's
    # own time-out a little before verifly's.
    engine = PrismEngine("/bin/true")
    cmd = engine.command(CORRIDOR, Path("/tmp/w"), timeout=100)
    assert cmd[:8] == [
        "/bin/true", "-javamaxmem", "4g", "-javaparams", "-XX:+ExitOnOutOfMemoryError",
        "-timeout", "89", "corridor.pm",
    ]  # fmt: skip
    assert cmd[cmd.index("-exportstrat") + 1] == (
        "corridor.strat.dot:type=dot,reach=true,states=true"
    )
    assert "-exportstates" in cmd and "-exportlabels" in cmd and "-exporttrans" not in cmd


def test_cli_without_prism_is_one_line_exit_4(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from verifly.cli.main import main

    monkeypatch.delenv("VERIFLY_PRISM", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))
    code = main(["plan", "demo", "--engine", "prism", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert code == 4 and len(err.splitlines()) == 1 and "PRISM not on PATH" in err
