"""Hostile files: devices, FIFOs, huge files, BOMs, unwritable --out.

Each case drives the real `verifly` command in a subprocess with a time-out; where the
old behaviour was to read without end, the child also gets an address-space limit, so
a regression fails in seconds instead of exhausting the machine.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hostile_helpers import ENV, VERIFLY, assert_one_line, cli, demo_text, scenario_file

GiB = 1024**3

# Run argv[2:] with a time-out of argv[1] s; print its exit code and peak RSS (KiB).
MEASURE = """
import os, subprocess, sys, threading
p = subprocess.Popen(sys.argv[2:], stdout=subprocess.DEVNULL)
timer = threading.Timer(float(sys.argv[1]), p.kill)
timer.start()
_pid, status, usage = os.wait4(p.pid, 0)
timer.cancel()
print(os.waitstatus_to_exitcode(status), usage.ru_maxrss)
"""


def with_objects_file(path: Path, objects_file: str) -> Path:
    """The demo world with its obstacles from `objects_file` instead of inline."""
    text = demo_text().split("[[objects]]")[0]
    return scenario_file(path, f"objects_file = {json.dumps(objects_file)}\n{text}")


def test_dev_zero_as_the_scenario_is_refused(tmp_path: Path) -> None:
    r = cli("check", "/dev/zero", memory=2 * GiB, timeout=60)
    assert_one_line(r, 2, "/dev/zero", "not a regular file")


def test_dev_zero_as_objects_file_is_refused(tmp_path: Path) -> None:
    sc = with_objects_file(tmp_path / "zero.toml", "/dev/zero")
    r = cli("check", str(sc), memory=2 * GiB, timeout=60)
    assert_one_line(r, 2, "objects_file", "/dev/zero", "not a regular file")


def test_a_gigabyte_object_file_is_refused_without_reading_it(tmp_path: Path) -> None:
    big = tmp_path / "big.txt"
    with open(big, "wb") as f:  # sparse: 1 GiB on paper, nothing on disk
        f.truncate(GiB)
    sc = with_objects_file(tmp_path / "big.toml", str(big))
    # Measured by a small parent: a child forked from this (large) test process would
    # carry the test process's resident size in its ru_maxrss across the exec.
    r = subprocess.run(
        [sys.executable, "-c", MEASURE, "60", *VERIFLY, "check", str(sc)],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=90,
    )
    code, maxrss_kib = (int(v) for v in r.stdout.split())
    err = r.stderr
    assert code == 2, err
    # ru_maxrss is in KiB: the whole process (Python, numpy, pydantic) stays far below
    # the file's size; reading it whole took 2.1 GB.
    assert maxrss_kib < 400 * 1024, maxrss_kib
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "objects_file" in err and "MiB" in err


def test_a_fifo_as_the_scenario_is_refused_not_waited_on(tmp_path: Path) -> None:
    fifo = tmp_path / "scenario.toml"
    os.mkfifo(fifo)
    r = cli("check", str(fifo), timeout=60)  # nobody ever writes to it
    assert_one_line(r, 2, str(fifo), "FIFO", "not a regular file")


def test_a_fifo_as_objects_file_is_refused(tmp_path: Path) -> None:
    fifo = tmp_path / "objects.txt"
    os.mkfifo(fifo)
    sc = with_objects_file(tmp_path / "fifo.toml", str(fifo))
    r = cli("check", str(sc), timeout=60)
    assert_one_line(r, 2, "objects_file", "FIFO")


def test_a_scenario_with_a_utf8_bom_is_read(tmp_path: Path) -> None:
    sc = tmp_path / "bom.toml"
    sc.write_bytes(b"\xef\xbb\xbf" + demo_text().encode("utf-8"))
    r = cli("check", str(sc), "--json", timeout=60)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["start"] == [40, 51, 2] and summary["goal"] == [70, 42, 2]


def test_an_object_file_with_a_bom_is_read(tmp_path: Path) -> None:
    objects = tmp_path / "objects.txt"
    objects.write_bytes(b"\xef\xbb\xbf2400, 500, -100, 3800, 3000, 1100\n")
    sc = with_objects_file(tmp_path / "bom.toml", str(objects))
    r = cli("check", str(sc), "--json", timeout=60)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["objects"] == 1


# -- --out and --write-objects where nothing can be written ----------------------------


@pytest.fixture()
def immutable(tmp_path: Path):  # type: ignore[no-untyped-def]
    """A folder even root cannot write in (`chattr +i`): permission bits do not stop root."""
    d = tmp_path / "locked"
    d.mkdir()
    r = subprocess.run(["chattr", "+i", str(d)], capture_output=True, timeout=10)
    if r.returncode != 0:
        pytest.skip(f"chattr +i not supported here: {r.stderr.decode().strip()}")
    try:
        yield d
    finally:
        subprocess.run(["chattr", "-i", str(d)], capture_output=True, timeout=10)


def a_file(tmp_path: Path) -> Path:
    f = tmp_path / "a-file"
    f.write_text("mine\n", encoding="utf-8")
    return f


COMMANDS = {
    "plan": ["plan", "demo", "--out"],
    "fly": ["fly", "demo_fly", "--out"],
    "sim": ["sim", "demo", "--port", "0", "--out"],
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_out_under_a_file_is_bad_input(tmp_path: Path, command: str) -> None:
    f = a_file(tmp_path)
    r = cli(*COMMANDS[command], str(f / "run"), timeout=90)
    assert_one_line(r, 2, "--out", "which is a file")
    assert f.read_text(encoding="utf-8") == "mine\n"


@pytest.mark.parametrize("command", ["plan", "fly"])
def test_out_that_is_a_file_is_bad_input(tmp_path: Path, command: str) -> None:
    f = a_file(tmp_path)
    r = cli(*COMMANDS[command], str(f), timeout=90)
    assert_one_line(r, 2, "--out", "is a file")
    assert f.read_text(encoding="utf-8") == "mine\n"


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_out_in_a_folder_nobody_may_write_is_bad_input(immutable: Path, command: str) -> None:
    r = cli(*COMMANDS[command], str(immutable / "run"), timeout=90)
    assert_one_line(r, 2, "--out", "cannot write")
    assert not any(immutable.iterdir())


def test_fly_checks_write_objects_before_flying(tmp_path: Path) -> None:
    f = a_file(tmp_path)
    out = tmp_path / "report"
    r = cli("fly", "demo_fly", "--out", str(out), "--write-objects", str(f / "o.txt"))
    assert_one_line(r, 2, "--write-objects", "which is a file")
    assert not out.exists()  # nothing flown, no report begun


def test_fly_write_objects_in_an_unwritable_folder(immutable: Path, tmp_path: Path) -> None:
    out = tmp_path / "report"
    r = cli("fly", "demo_fly", "--out", str(out), "--write-objects", str(immutable / "o.txt"))
    assert_one_line(r, 2, "--write-objects", "cannot write")
    assert not out.exists()


def test_fly_write_objects_never_replaces_a_file(tmp_path: Path) -> None:
    f = a_file(tmp_path)
    r = cli("fly", "demo_fly", "--out", str(tmp_path / "report"), "--write-objects", str(f))
    assert_one_line(r, 2, "--write-objects", "refusing to overwrite")
    assert f.read_text(encoding="utf-8") == "mine\n"
