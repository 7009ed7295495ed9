"""`verifly sweep` on a real LocalCluster (2 worker processes over loopback).

The flights are real missions (controller, simulator, cosysairsim client, Storm), so the
oracles are independent of the sweep code: the certified probability of the corridor
world is success^4 by hand (tests/data/sweep_corridor.toml), and which seeds reach the
goal follows from the gust source's protocol (`testing.gusts.Gusts`: one
`random.Random(seed).random()` per move, drift when it is >= success; in the corridor
every drift ends in a wall), recomputed here without any verifly code.
"""

from __future__ import annotations

import json
import math
import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from verifly.cli.main import main
from verifly.errors import ExitCode, InputError
from verifly.sweep import ResultTable, build_spec, connect, parse_seeds, run_sweep
from verifly.sweep.stats import clopper_pearson, shortfall_p_value

# One worker runs the module: its module fixture is expensive to build twice.
pytestmark = pytest.mark.xdist_group("sweep_cluster")

CORRIDOR = Path(__file__).parent / "data" / "sweep_corridor.toml"
SUCCESS = 0.9  # the corridor's wind.success
RISKY_MOVES = 4


def reaches_goal(seed: int, success: float = SUCCESS) -> bool:
    """Oracle: the first four gust draws of this seed are all below `success`."""
    rng = random.Random(seed)
    return all(rng.random() < success for _ in range(RISKY_MOVES))


@pytest.fixture(scope="module")
def client():
    with connect(workers=2) as c:
        yield c


# Lockstep flights with model gusts hover only while the controller thinks and while the
# drone brakes to rest after each move: at 25x that idle time passes 25 times faster.
PACE = ["--clock-speed", "25"]


def _sweep(client, args: list[str], capsys) -> tuple[int, str]:
    code = main(["sweep", *args, "--scheduler", client.scheduler.address])
    return code, capsys.readouterr().err


def test_wind_flights_agree_with_the_guarantee(client, tmp_path: Path, capsys) -> None:
    out = tmp_path / "wind"
    code, err = _sweep(client, ["wind", "--seeds", "0:20", *PACE, "--out", str(out)], capsys)
    summary = json.loads((out / "summary.json").read_text())
    assert code == ExitCode.OK, err
    assert summary["rows"] == 20 and summary["complete"] and not summary["refuted"]
    (v,) = summary["variants"]
    assert v["n"] == 20
    # Whatever the rate, the verdict is the test's own exact binomial tail.
    k = v["successes"]
    tail = sum(math.comb(20, i) * v["certified"] ** i * (1 - v["certified"]) ** (20 - i)
               for i in range(k + 1))  # fmt: skip
    assert v["p_value"] == pytest.approx(tail, rel=1e-9, abs=1e-300)
    assert tail >= 0.01
    rows = pq.read_table(out / "results").to_pylist()
    assert sorted(r["seed"] for r in rows) == list(range(20))
    assert all(r["mode"] == "fly/model" and r["engine"] == "storm" for r in rows)
    # Seeded gusts: the flights differ from seed to seed, and drift as often as the model.
    drifts = sum(r["drifts"] for r in rows)
    moves = sum(r["moves"] for r in rows)
    assert len({r["moves"] for r in rows}) > 1
    assert 0.1 < drifts / moves < 0.35  # 1 - wind.success = 0.2
    assert (out / "figure.png").stat().st_size > 10_000


def test_corridor_flights_match_the_gust_oracle(client, tmp_path: Path, capsys) -> None:
    out = tmp_path / "corridor"
    code, err = _sweep(client, [str(CORRIDOR), "--seeds", "0:20", *PACE, "--out", str(out)], capsys)
    assert code == ExitCode.OK, err
    rows = {r["seed"]: r for r in pq.read_table(out / "results").to_pylist()}
    assert {s: r["ok"] for s, r in rows.items()} == {s: reaches_goal(s) for s in range(20)}
    assert all(r["outcome"] in ("goal", "collision") for r in rows.values())
    assert all(r["probability"] == pytest.approx(SUCCESS**4, rel=1e-6) for r in rows.values())


def test_a_wrong_model_is_refuted(client, tmp_path: Path, capsys) -> None:
    out = tmp_path / "wrong"
    args = [
        str(CORRIDOR),
        "--seeds",
        "0:20",
        *PACE,
        "--out",
        str(out),
        "--fault-drift-success",
        "0.5",
    ]
    code, err = _sweep(client, args, capsys)
    assert code == ExitCode.REFUTED == 7
    failed = sorted(s for s in range(20) if not reaches_goal(s, 0.5))
    assert f"guarantee refuted by simulation; failed seeds: {', '.join(map(str, failed))}" in err
    summary = json.loads((out / "summary.json").read_text())
    (v,) = summary["variants"]
    assert v["refuted"] and v["failed_seeds"] == failed
    assert v["interval"][1] < SUCCESS**4  # the whole interval lies below the certificate


def test_plan_only_varies_the_wind(client, tmp_path: Path, capsys) -> None:
    out = tmp_path / "plans"
    args = [str(CORRIDOR), "--plan-only", "--vary", "wind.success=0.8,0.95", "--seeds", "0:2"]
    code, err = _sweep(client, [*args, "--out", str(out)], capsys)
    assert code == ExitCode.OK, err
    summary = json.loads((out / "summary.json").read_text())
    got = {v["variant"]: (v["n"], v["certified"]) for v in summary["variants"]}
    assert set(got) == {"wind.success=0.8", "wind.success=0.95"}
    for name, (n, certified) in got.items():
        s = float(name.split("=")[1])
        assert n == 2 and certified == pytest.approx(s**4, rel=1e-6)


def test_a_killed_worker_loses_and_duplicates_nothing(client, tmp_path: Path) -> None:
    spec = build_spec(CORRIDOR, seeds=range(24))
    killed: dict[str, object] = {}

    def kill_one(_row, _run) -> None:
        if killed:
            return
        for addr, keys in client.processing().items():
            if keys:
                pid = client.run(os.getpid, workers=[addr])[addr]
                os.kill(pid, signal.SIGKILL)
                killed.update(addr=addr, keys=set(keys))
                return

    run = run_sweep(spec, client, tmp_path, on_row=kill_one)
    assert killed, "no worker had a task to kill"
    rows = ResultTable(tmp_path / "results").read().to_pylist()
    keys = [r["key"] for r in rows]
    assert sorted(keys) == sorted(t.key for t in spec.tasks())  # all there, once each
    assert run.lost == [] and run.done == 24
    rerun = [r for r in rows if r["key"] in killed["keys"]]
    assert rerun and any(r["worker"] != killed["addr"] for r in rerun)
    assert {r["seed"]: r["ok"] for r in rows} == {s: reaches_goal(s) for s in range(24)}


def test_interrupt_then_resume(client, tmp_path: Path, capsys) -> None:
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "verifly.cli.main", "sweep", str(CORRIDOR), "--seeds", "0:60", *PACE,
           "--scheduler", client.scheduler.address, "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + 120
        while not list((out / "results").glob("part-*.parquet")) and proc.poll() is None:
            assert time.monotonic() < end, "no rows within 120 s"
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == ExitCode.INTERRUPTED, err
    assert "interrupted" in err and "--resume" in err
    before = pq.read_table(out / "results").to_pylist()  # a valid table
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and summary["rows"] == len(before)
    assert 0 < len(before) < 60

    code = main(["sweep", str(CORRIDOR), "--seeds", "0:60", *PACE, "--out", str(out), "--resume",
                 "--scheduler", client.scheduler.address])  # fmt: skip
    assert code == ExitCode.OK, capsys.readouterr().err
    after = pq.read_table(out / "results").to_pylist()
    assert sorted(r["seed"] for r in after) == list(range(60))
    old = {r["key"]: r for r in before}
    assert all(old[r["key"]] == r for r in after if r["key"] in old)  # kept, not rerun
    final = json.loads((out / "summary.json").read_text())
    assert final["resumed"] == len(before) and final["ran_now"] == 60 - len(before)
    assert {r["seed"]: r["ok"] for r in after} == {s: reaches_goal(s) for s in range(60)}


@pytest.mark.parametrize(
    ("vary", "named"),
    [
        ("wind.sucess=0.5", "--vary wind.sucess: no such scenario key (did you mean 'wind.success'?)"),
        ("wind.success=0.8,1.5", "wind.success=1.5"),
        ("safety_margin=0,-5", "safety_margin=-5"),
        ("wind=0.5", "--vary wind=0.5"),
    ],
)  # fmt: skip
def test_bad_vary_fails_before_anything_starts(
    tmp_path: Path, capsys, vary: str, named: str
) -> None:
    out = tmp_path / "never"
    # An unreachable scheduler would be exit 5: exit 2 shows no connection was tried.
    code = main(["sweep", "wind", "--vary", vary, "--out", str(out),
                 "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "1"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == ExitCode.BAD_INPUT
    assert named in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_unreachable_scheduler_is_exit_5(tmp_path: Path, capsys) -> None:
    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code = main(["sweep", "wind", "--seeds", "0:2", "--out", str(tmp_path / "o"),
                 "--scheduler", f"tcp://127.0.0.1:{port}", "--connect-timeout", "2"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == ExitCode.SIMULATOR == 5
    assert len(err.strip().splitlines()) == 1 and f"127.0.0.1:{port}" in err


def test_exact_statistics_against_first_principles() -> None:
    def tail(k: int, n: int, p: float) -> float:
        return sum(math.comb(n, i) * p**i * (1 - p) ** (n - i) for i in range(k + 1))

    def bisect(f, lo: float = 0.0, hi: float = 1.0) -> float:
        for _ in range(200):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if f(mid) else (lo, mid)
        return (lo + hi) / 2

    for k, n in ((0, 10), (3, 10), (13, 20), (20, 20), (57, 60)):
        lo, hi = clopper_pearson(k, n)
        # lower: P(X >= k | lo) = 2.5 %; upper: P(X <= k | hi) = 2.5 %
        want_lo = 0.0 if k == 0 else bisect(lambda p, k=k, n=n: 1 - tail(k - 1, n, p) < 0.025)
        want_hi = 1.0 if k == n else bisect(lambda p, k=k, n=n: tail(k, n, p) > 0.025)
        assert lo == pytest.approx(want_lo, abs=1e-9) and hi == pytest.approx(want_hi, abs=1e-9)
        assert shortfall_p_value(k, n, 0.7) == pytest.approx(tail(k, n, 0.7), rel=1e-9)


def test_table_keeps_one_row_per_key(tmp_path: Path) -> None:
    t = ResultTable(tmp_path, batch=1)
    row = {"key": "k1", "seed": 1, "variant": "-", "params": "{}", "ok": True, "outcome": "goal"}
    assert t.add(row) and not t.add(dict(row, ok=False))
    assert ResultTable(tmp_path).read().to_pylist()[0]["ok"] is True
    assert not ResultTable(tmp_path).add(row)  # a later run sees the key too


@pytest.mark.parametrize("text", ["5:2", "a:b", "-1:3", "3:3"])
def test_bad_seeds(text: str) -> None:
    with pytest.raises(InputError, match="--seeds"):
        parse_seeds(text)


def test_physics_gusts_are_seeded_and_the_lockstep_is_exact(client, tmp_path: Path, capsys) -> None:
    out = tmp_path / "physics"
    # Gusts of 1 m/s: the tracking allowance (60 cm) still fits the 1 m corridor; at
    # 2 m/s it does not (test_obstacle_rule::test_gusts_grow_the_margin).
    args = [str(CORRIDOR), "--gusts", "physics", "--vary", "sim.wind.gust=0,1", "--seeds", "0:4"]
    code, err = _sweep(client, [*args, "--out", str(out)], capsys)
    assert code == ExitCode.OK, err
    rows = pq.read_table(out / "results").to_pylist()
    calm = [r for r in rows if r["variant"] == "sim.wind.gust=0"]
    gusty = [r for r in rows if r["variant"] == "sim.wind.gust=1"]
    assert len(calm) == len(gusty) == 4
    assert all(r["mode"] == "fly/physics" and r["drifts"] is None for r in rows)
    # No wind: every seed flies the same moves the same way (the commands are flown
    # un-paced, step by step; only the hovers between them, at the clock speed, carry the
    # controller's think time into sim_time).
    assert len({(r["outcome"], r["moves"], r["min_clearance_m"]) for r in calm}) == 1
    # The seed is the wind field's: the gusty flights differ from the calm one and among
    # themselves (two seeds may still come within 0.1 mm at their closest approach).
    calm_clearance = calm[0]["min_clearance_m"]
    assert all(r["min_clearance_m"] != calm_clearance for r in gusty)
    assert len({r["min_clearance_m"] for r in gusty}) >= 3


def test_a_scenario_with_events_flies_paced(client, tmp_path: Path, capsys) -> None:
    """[[events]] cannot be flown in lockstep (a wall may appear mid-move): such a
    scenario flies threaded and paced, and its scripted change is seen by the flights."""
    text = CORRIDOR.read_text() + (
        '\n[[events]]\nat = 0.2\naction = "spawn"\nname = "TemplateCube_Rounded_far"\n'
        "min = [0, 250, -50]\nmax = [50, 300, 50]\n"
    )
    scenario = tmp_path / "events.toml"
    scenario.write_text(text)
    out = tmp_path / "events"
    args = [str(scenario), "--seeds", "0:3", "--clock-speed", "10", "--keep-flights"]
    code, err = _sweep(client, [*args, "--out", str(out)], capsys)
    rows = pq.read_table(out / "results").to_pylist()
    assert {r["seed"]: r["ok"] for r in rows} == {s: reaches_goal(s) for s in range(3)}, err
    assert code == ExitCode.OK
    for r in rows:
        events = [json.loads(line) for line in (out / "flights" / r["key"] / "events.jsonl").open()]
        assert any(e["kind"] == "world" and e["name"].endswith("far") for e in events)
