"""Hostile flags: ports, hosts, addresses, clock speeds, limits.

Each bad value is exit 2 with one line naming the flag, from the real command in a
subprocess; the flags a scenario file can also set are checked by the file's own type
(`verifly.options`), which the last tests compare value by value.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
from pathlib import Path

import pytest

from hostile_helpers import ENV, VERIFLY, assert_one_line, cli, demo_text, scenario_file
from verifly.scenario import ScenarioError, scenario_from_dict

GiB = 1024**3

BAD_FLAGS = [
    (["sim", "demo", "--port", "99999"], "--port"),
    (["sim", "demo", "--port", "-1"], "--port"),
    (["sim", "demo", "--port", "http"], "--port"),
    (["sim", "demo", "--host", "::1"], "IPv6"),
    (["sim", "demo", "--host", "[::1]"], "IPv6"),
    (["sim", "demo", "--host", ""], "--host"),
    (["sim", "demo", "--port", "0", "--clock-speed", "inf"], "--clock-speed"),
    (["sim", "demo", "--port", "0", "--clock-speed", "1e9"], "--clock-speed"),
    (["sim", "demo", "--port", "0", "--clock-speed", "nan"], "--clock-speed"),
    (["fly", "demo_fly", "--clock-speed", "inf"], "--clock-speed"),
    (["fly", "demo_fly", "--clock-speed", "1e9"], "--clock-speed"),
    (["fly", "demo_fly", "--clock-speed", "0"], "--clock-speed"),
    # sweep's --clock-speed is the same flag, checked the same way (it took any float).
    (["sweep", "wind", "--seeds", "0:1", "--clock-speed", "-1"], "--clock-speed"),
    (["sweep", "wind", "--seeds", "0:1", "--clock-speed", "inf"], "--clock-speed"),
    (["fly", "demo_fly", "--airsim", ""], "--airsim"),
    (["fly", "demo_fly", "--airsim", "[::1]:1"], "IPv6"),
    (["fly", "demo_fly", "--airsim", "::1"], "IPv6"),
    (["fly", "demo_fly", "--airsim", "127.0.0.1:99999"], "--airsim"),
    (["fly", "demo_fly", "--airsim", "127.0.0.1:0"], "--airsim"),
    (["fly", "demo_fly", "--airsim", "127.0.0.1:-1"], "--airsim"),
    (["fly", "demo_fly", "--airsim", "127.0.0.1:port"], "--airsim"),
    (["fly", "demo_fly", "--hold-timeout", "nan"], "--hold-timeout"),
    (["fly", "demo_fly", "--hold-timeout", "-1"], "--hold-timeout"),
    (["fly", "demo_fly", "--hold-timeout", "inf"], "--hold-timeout"),
    (["check", "demo", "--max-states", "-1"], "--max-states"),
    (["check", "demo", "--max-states", "0"], "--max-states"),
]


@pytest.mark.parametrize(("args", "needle"), BAD_FLAGS, ids=lambda a: " ".join(a) or "''")
def test_bad_flag_is_exit_2_with_one_line(tmp_path: Path, args: list[str], needle: str) -> None:
    # Bounded: the old code served or flew on many of these until killed.
    r = (
        cli(*args, "--out", str(tmp_path / "out"), timeout=60)
        if args[0] != "check"
        else cli(*args, timeout=60)
    )
    assert_one_line(r, 2, needle)
    assert not (tmp_path / "out").exists()  # refused before anything started


def test_ipv6_refusal_says_what_to_use_instead() -> None:
    r = cli("sim", "demo", "--host", "::1", timeout=60)
    line = assert_one_line(r, 2, "--host")
    assert "IPv4" in line and "127.0.0.1" in line


def test_physics_step_too_fine_is_rejected(tmp_path: Path) -> None:
    sc = scenario_file(tmp_path / "fine.toml", demo_text() + "\n[sim]\nphysics_step = 1e-6\n")
    r = cli("check", str(sc), timeout=60)
    assert_one_line(r, 2, "sim.physics_step", "greater than or equal to 0.001")
    r = cli("sim", str(sc), "--port", "0", "--out", str(tmp_path / "out"), timeout=60)
    assert_one_line(r, 2, "sim.physics_step")


def test_flag_and_file_accept_the_same_clock_speeds() -> None:
    """One validation: each value is accepted by both or rejected by both."""
    from verifly import options

    base = {
        "discretization_factor": 100,
        **{k: 0 for k in ("x_0", "y_0", "z_0", "start_z", "goal_z")},
        "x_max": 500,
        "y_max": 500,
        "z_max": 200,
        "start_x": 100,
        "start_y": 100,
        "goal_x": 400,
        "goal_y": 400,
    }
    for value in (0.0, -1.0, 1e-9, 0.5, 10_000.0, 10_000.5, 1e9, math.inf, math.nan):
        try:
            scenario_from_dict({**base, "sim": {"clock_speed": value}})
            file_ok = True
        except ScenarioError:
            file_ok = False
        try:
            options.clock_speed(repr(value))
            flag_ok = True
        except Exception:
            flag_ok = False
        assert file_ok == flag_ok, value
        assert flag_ok == (0 < value <= 10_000), value


# -- a grid too big for memory ---------------------------------------------------------


def huge_grid(path: Path) -> Path:
    """1000 x 1000 x 1000 grid points (10^9), planning.max_states raised to allow it."""
    text = (
        "discretization_factor = 100\n"
        "x_0 = 0\ny_0 = 0\nz_0 = 0\nx_max = 100000\ny_max = 100000\nz_max = 100000\n"
        "start_x = 100\nstart_y = 100\nstart_z = 100\n"
        "goal_x = 90000\ngoal_y = 90000\ngoal_z = 100\n"
        "[planning]\nmax_states = 2_000_000_000\n"
    )
    return scenario_file(path, text)


def test_max_states_raised_on_a_billion_points_plan_says_the_memory(tmp_path: Path) -> None:
    sc = huge_grid(tmp_path / "huge.toml")
    # 3 GiB of address space: the old code died in the wavefront with a MemoryError.
    r = cli("plan", str(sc), "--out", str(tmp_path / "run"), memory=3 * GiB, timeout=120)
    line = assert_one_line(r, 2, "1,000,000,000 points", "memory")
    assert "GB" in line
    assert not (tmp_path / "run").exists()  # refused before any folder or array


def test_max_states_flag_on_a_billion_points_check_says_the_memory(tmp_path: Path) -> None:
    sc = huge_grid(tmp_path / "huge.toml")
    r = cli("check", str(sc), "--max-states", "2000000000", memory=3 * GiB, timeout=120)
    assert_one_line(r, 2, "memory", "GB")


# -- output into a closed pipe ---------------------------------------------------------


@pytest.mark.parametrize("args", [["check", "demo"], ["check", "demo", "--json"]])
def test_output_into_a_closed_pipe_is_a_quiet_exit(args: list[str]) -> None:
    read, write = os.pipe()
    os.close(read)  # the reader is gone before verifly writes a byte (`... | true`)
    try:
        r = subprocess.run(
            [*VERIFLY, *args], stdout=write, stderr=subprocess.PIPE, env=ENV, timeout=60
        )
    finally:
        os.close(write)
    assert r.stderr.decode() == ""  # no BrokenPipeError traceback, no complaint at exit
    assert r.returncode == 141  # what a shell reports for a tool ended by SIGPIPE


def test_check_json_still_prints_to_an_open_pipe() -> None:
    r = cli("check", "demo", "--json", timeout=60)
    assert r.returncode == 0 and json.loads(r.stdout)["grid"] == [76, 53, 29]
