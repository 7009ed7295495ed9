"""Benchmark `verifly sweep`: missions per minute on Dask against a plain loop.

    python bench/bench_sweep.py [--seeds 60] [--repeats 3] [--workers 1,2]
                                [--noop 400] [--paced] [--json FILE]

Every case flies the same `wind` missions (seeds 0..N-1, `--gusts model`): whole
missions — plan with Storm, fly with the controller's synchronous twin in the un-paced
built-in simulator over loopback, report — through the one task function
(`verifly.sweep.task.run_task`):

* `sequential`: a plain `for` loop over the tasks in this process (one engine, no Dask);
* `dask-N`: `run_sweep` on an embedded LocalCluster of N worker processes (rows written
  to Parquet as in `verifly sweep`); the cluster's start and the workers' warm-up
  (imports, Storm) are timed apart from the sweep, which is what `missions/min` counts;
* Dask's overhead per task, two ways: `noop` trivial keyed tasks through the same
  submit / as_completed path on 1 worker (wall / tasks), and the 1-worker sweep's wall
  minus the sum of its tasks' own wall times, per task;
* with `--paced`, one mission as `verifly fly wind --sync` flies it today (paced at the
  scenario's clock speed 1), for scale.

Medians over `--repeats`; the target is >= 60 wind missions/min with 2 workers.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from verifly.scenarios import resolve
from verifly.sweep import build_spec, connect, run_sweep
from verifly.sweep.table import ResultTable
from verifly.sweep.task import run_task


def _noop(i: int) -> int:
    return i


def sequential(n: int) -> dict[str, Any]:
    tasks = build_spec(resolve("wind"), seeds=range(n)).tasks()
    run_task(tasks[0])  # load Storm first, as a worker's warm-up does
    t0 = time.perf_counter()
    rows = [run_task(t) for t in tasks]
    wall = time.perf_counter() - t0
    return {"wall": wall, "ok": sum(r["ok"] for r in rows), "task_wall": _task_wall(rows)}


def _task_wall(rows: list[dict[str, Any]]) -> float:
    return sum(float(r["task_wall"]) for r in rows)


def on_dask(n: int, workers: int, noop: int) -> dict[str, Any]:
    spec = build_spec(resolve("wind"), seeds=range(n))
    t0 = time.perf_counter()
    with connect(workers=workers) as client:
        start = time.perf_counter() - t0
        t1 = time.perf_counter()
        from verifly.sweep.runner import warm_worker

        client.run(warm_worker)
        warm = time.perf_counter() - t1
        with tempfile.TemporaryDirectory() as tmp:
            run = run_sweep(spec, client, Path(tmp), warm=False)
            rows = ResultTable(Path(tmp) / "results").read().to_pylist()
        out = {
            "start": start,
            "warm": warm,
            "wall": run.wall,
            "ok": sum(r["ok"] for r in rows),
            "rows": len(rows),
            "task_wall": _task_wall(rows),
        }
        if noop:
            from distributed import as_completed

            t2 = time.perf_counter()
            futs = [client.submit(_noop, i, key=f"bench-noop-{i}") for i in range(noop)]
            for f in as_completed(futs, loop=client.loop):
                f.result()
            out["noop_per_task"] = (time.perf_counter() - t2) / noop
    return out


def paced_reference() -> float:
    """Wall seconds of one `verifly fly wind --sync` mission as it flies today."""
    import subprocess

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "verifly.cli.main",
                "fly",
                "wind",
                "--sync",
                "--gust-seed",
                "0",
                "--json",
                "--out",
                tmp,
            ],  # fmt: skip
            check=False,
            capture_output=True,
            timeout=300,
        )
        return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=60, help="wind missions per case")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", default="1,2", help="worker counts, comma-separated")
    ap.add_argument("--noop", type=int, default=400, help="no-op tasks for Dask's overhead")
    ap.add_argument("--paced", action="store_true", help="also time one paced mission")
    ap.add_argument("--json", type=Path, help="write the results here")
    a = ap.parse_args()
    counts = [int(w) for w in a.workers.split(",")]
    runs: dict[str, list[dict[str, Any]]] = {"sequential": []}
    for w in counts:
        runs[f"dask-{w}"] = []
    for r in range(a.repeats):
        runs["sequential"].append(sequential(a.seeds))
        for w in counts:
            runs[f"dask-{w}"].append(on_dask(a.seeds, w, a.noop if w == 1 else 0))
        print(f"repeat {r + 1}/{a.repeats} done", file=sys.stderr, flush=True)
    n = a.seeds
    seq = statistics.median(60 * n / x["wall"] for x in runs["sequential"])
    table: dict[str, Any] = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cpus, Python {platform.python_version()}",
        "missions": n,
        "repeats": a.repeats,
        "cases": {},
    }
    print(f"{'case':<12} {'missions/min':>13} {'x sequential':>13} {'start s':>8} {'warm s':>7}")
    for name, xs in runs.items():
        rate = statistics.median(60 * n / x["wall"] for x in xs)
        case = {
            "missions_per_min": rate,
            "ratio_to_sequential": rate / seq,
            "wall_median": statistics.median(x["wall"] for x in xs),
            "ok_median": statistics.median(x["ok"] for x in xs),
        }
        if name != "sequential":
            case["cluster_start_median"] = statistics.median(x["start"] for x in xs)
            case["warm_median"] = statistics.median(x["warm"] for x in xs)
        if name == "dask-1":
            case["overhead_per_task_wall_minus_tasks"] = statistics.median(
                (x["wall"] - x["task_wall"]) / n for x in xs
            )
            case["noop_per_task"] = statistics.median(x["noop_per_task"] for x in xs)
        table["cases"][name] = case
        start = f"{case.get('cluster_start_median', 0):8.2f}" if name != "sequential" else " " * 8
        warm = f"{case.get('warm_median', 0):7.2f}" if name != "sequential" else " " * 7
        print(f"{name:<12} {rate:13.1f} {rate / seq:13.2f} {start} {warm}")
    if "dask-1" in table["cases"]:
        c = table["cases"]["dask-1"]
        print(
            f"Dask overhead per task: {1000 * c['noop_per_task']:.1f} ms (no-op tasks), "
            f"{1000 * c['overhead_per_task_wall_minus_tasks']:.1f} ms (1-worker sweep wall "
            "minus its tasks' own time)"
        )
    if a.paced:
        table["paced_fly_sync_wall"] = paced_reference()
        print(f"one paced `verifly fly wind --sync` mission: {table['paced_fly_sync_wall']:.1f} s")
    if a.json:
        a.json.write_text(json.dumps(table, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
