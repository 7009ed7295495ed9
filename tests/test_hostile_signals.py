"""Stop signals: SIGTERM and SIGHUP as Ctrl-C, repeated Ctrl-C, a
Ctrl-C during start-up or while the report is written, and Storm's child process.

Each test runs the real command in its own session, sends the signal when a line of
its progress says the moment has come (never at a wall-clock guess, except "during
start-up", which is any moment before the first line), and asserts the outcome: the
exit code, one line saying so, and the report folder complete.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from hostile_helpers import Spawned, children, running, scenario_file


def report(out: Path) -> tuple[dict, list[str]]:
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    kinds = [
        json.loads(line)["kind"]
        for line in (out / "events.jsonl").read_text(encoding="utf-8").splitlines()
    ]
    return summary, kinds


# demo_fly mid-flight: its one replan (the wall), or any step after the first. Segments
# make step lines few (one per straight run), so no fixed step number is waited for.
FLYING = r"\] (replan 1:|step [1-9]\d*/)"


def stop_lines(err: str) -> list[str]:
    """The command's own lines about how it ended (not the progress lines)."""
    return [
        ln
        for ln in err.splitlines()
        if ln.startswith("verifly ") and ("interrupted" in ln or "error" in ln)
    ]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=str)
def test_fly_stops_on_any_stop_signal_as_on_ctrl_c(tmp_path: Path, sig: int) -> None:
    out = tmp_path / "report"
    fly = Spawned("fly", "demo_fly", "--out", str(out))
    try:
        fly.wait_line(FLYING)
        fly.signal(sig)
        code, _stdout, err = fly.finish()
    finally:
        fly.kill()
    assert code == 130, err[-2000:]
    assert "Traceback" not in err
    name = signal.Signals(sig).name
    assert stop_lines(err) == [f"verifly fly: interrupted by {name}; the report is complete"]
    summary, kinds = report(out)
    assert summary["outcome"] == "interrupted" and summary["exit_code"] == 130
    # The vehicle was told to hover, then released, before the report was written.
    assert kinds.index("hovering") < kinds.index("released")
    assert (out / "figure.png").stat().st_size > 0
    assert (out / "telemetry.jsonl").stat().st_size > 0
    assert summary["files"]["figure"] == str(out / "figure.png")


def test_a_second_and_third_ctrl_c_do_not_cut_the_shutdown_short(tmp_path: Path) -> None:
    out = tmp_path / "report"
    fly = Spawned("fly", "demo_fly", "--out", str(out))
    try:
        fly.wait_line(FLYING)
        for _ in range(3):  # an impatient user, to the whole process group
            fly.signal(signal.SIGINT, group=True)
            time.sleep(0.05)
        code, _stdout, err = fly.finish()
    finally:
        fly.kill()
    assert code == 130, err[-2000:]
    assert "Traceback" not in err
    assert len(stop_lines(err)) == 1, err[-2000:]
    summary, kinds = report(out)
    assert summary["outcome"] == "interrupted"
    assert "released" in kinds and (out / "figure.png").exists()


def test_ctrl_c_while_the_report_is_written_still_writes_it(tmp_path: Path) -> None:
    out = tmp_path / "report"
    fly = Spawned("fly", "demo_fly", "--out", str(out))
    try:
        fly.wait_line(r"\] landed")  # the mission is over; the report comes next
        fly.signal(signal.SIGINT, group=True)
        code, _stdout, err = fly.finish()
    finally:
        fly.kill()
    assert code == 130, err[-2000:]
    assert "Traceback" not in err
    lines = stop_lines(err)
    assert len(lines) == 1 and "while finishing" in lines[0], err[-2000:]
    summary, _kinds = report(out)
    assert summary["outcome"] == "goal"  # what happened; the exit says it was interrupted
    assert (out / "figure.png").exists()


def test_ctrl_c_before_the_first_line_is_one_line(tmp_path: Path) -> None:
    out = tmp_path / "report"
    fly = Spawned("fly", "demo_fly", "--out", str(out))
    try:
        time.sleep(0.3)  # start-up: imports, parsing, the scenario; no line printed yet
        assert fly.proc.poll() is None and not fly.printed()
        fly.signal(signal.SIGINT, group=True)
        code, _stdout, err = fly.finish()
    finally:
        fly.kill()
    assert code == 130, err[-2000:]
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and "interrupted" in err, err[-2000:]
    if out.exists():  # the report folder was begun: it says why it ends there
        assert json.loads((out / "summary.json").read_text())["outcome"] == "interrupted"


def test_ctrl_c_while_connecting_and_planning_writes_the_summary(tmp_path: Path) -> None:
    out = tmp_path / "report"
    fly = Spawned("fly", "demo_fly", "--out", str(out))
    try:
        fly.wait_line(r"connected to 127\.0\.0\.1")  # before take-off
        fly.signal(signal.SIGINT, group=True)
        code, _stdout, err = fly.finish()
    finally:
        fly.kill()
    assert code == 130, err[-2000:]
    assert "Traceback" not in err and len(stop_lines(err)) == 1, err[-2000:]
    summary, _kinds = report(out)
    assert summary["outcome"] == "interrupted"


# -- plan and Storm's child process --------------------------------------------------


def slow_plan(path: Path) -> Path:
    """432,000 states in the lean text encoding: several seconds in Storm's child."""
    return scenario_file(
        path,
        "discretization_factor = 100\n"
        "x_0 = 0\ny_0 = 0\nz_0 = 0\nx_max = 12000\ny_max = 12000\nz_max = 3000\n"
        "start_x = 100\nstart_y = 100\nstart_z = 100\n"
        "goal_x = 11800\ngoal_y = 11800\ngoal_z = 2800\n"
        '[planning]\nengine = "storm"\nencoding = "lean"\n',
    )


def cpu_ticks(pid: int) -> int:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0
    return int(fields[11]) + int(fields[12])  # utime + stime


def storm_worker(plan: Spawned, timeout: float = 120) -> tuple[int, list[int]]:
    """Wait until Storm's worker (a child of the forkserver child) is into its work, past
    multiprocessing's start-up: 0.3 s of its own CPU time. Returns (worker, all kids)."""
    deadline = time.monotonic() + timeout
    tick = os.sysconf("SC_CLK_TCK")
    while time.monotonic() < deadline:
        assert plan.proc.poll() is None, plan.lines[-10:]
        kids = children(plan.proc.pid)
        direct = set(children_of(plan.proc.pid))
        deeper = [k for k in kids if k not in direct]
        if deeper and cpu_ticks(deeper[0]) >= 0.3 * tick:
            return deeper[0], kids
        time.sleep(0.02)
    raise AssertionError("Storm's worker never started")


def cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def children_of(pid: int) -> list[int]:
    out = []
    for k in children(pid):
        try:
            stat = Path(f"/proc/{k}/stat").read_text()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
            out.append(k)
    return out


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT], ids=str)
def test_plan_on_a_stop_signal_ends_storm_at_once(tmp_path: Path, sig: int) -> None:
    plan = Spawned("plan", str(slow_plan(tmp_path / "slow.toml")), "--out", str(tmp_path / "r"))
    try:
        worker, kids = storm_worker(plan)
        plan.signal(sig)
        code, _stdout, err = plan.finish()
        # At the parent's exit the worker is already ended: it was killed and joined.
        assert not running(worker), "Storm's worker outlived the plan command"
    finally:
        plan.kill()
    assert code == 130, err[-2000:]
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err[-2000:]
    assert "interrupted" in err
    # The forkserver and resource tracker follow when their pipe from the parent closes.
    deadline = time.monotonic() + 30
    while any(running(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [k for k in kids if running(k)]


def test_ctrl_c_inside_the_storm_child_is_an_interrupt_not_a_storm_failure(
    tmp_path: Path,
) -> None:
    plan = Spawned("plan", str(slow_plan(tmp_path / "slow.toml")), "--out", str(tmp_path / "r"))
    try:
        worker, _kids = storm_worker(plan)
        os.kill(worker, signal.SIGINT)  # only the child: KeyboardInterrupt inside it
        code, _stdout, err = plan.finish()
    finally:
        plan.kill()
    assert code == 130, err[-2000:]
    assert "Storm failed" not in err and "Traceback" not in err
    assert err.strip().splitlines() == ["verifly plan: interrupted"]


def test_ctrl_c_to_the_whole_group_during_plan(tmp_path: Path) -> None:
    plan = Spawned("plan", str(slow_plan(tmp_path / "slow.toml")), "--out", str(tmp_path / "r"))
    try:
        worker, _kids = storm_worker(plan)
        plan.signal(signal.SIGINT, group=True)  # what a terminal's Ctrl-C does
        code, _stdout, err = plan.finish()
        assert not running(worker)
    finally:
        plan.kill()
    assert code == 130, err[-2000:]
    assert err.strip().splitlines() == ["verifly plan: interrupted"]


def test_ctrl_c_while_storms_processes_start_is_one_line(tmp_path: Path) -> None:
    """A terminal's Ctrl-C reaches the forkserver too, maybe while it still imports."""
    plan = Spawned("plan", str(slow_plan(tmp_path / "slow.toml")), "--out", str(tmp_path / "r"))
    try:
        deadline = time.monotonic() + 120
        # The forkserver is importing (its preload of stormpy takes a while of CPU time):
        # past the interpreter's start, where SIGINT would still end it silently.
        tick = os.sysconf("SC_CLK_TCK")
        while not any(
            b"forkserver" in cmdline(k) and cpu_ticks(k) >= 0.05 * tick
            for k in children_of(plan.proc.pid)
        ):
            assert plan.proc.poll() is None and time.monotonic() < deadline, plan.lines
            time.sleep(0.002)
        plan.signal(signal.SIGINT, group=True)
        code, _stdout, err = plan.finish()
    finally:
        plan.kill()
    assert code == 130, err[-2000:]
    assert err.strip().splitlines() == ["verifly plan: interrupted"], err[-3000:]
