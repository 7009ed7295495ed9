"""City scale: start-up, kilometre worlds, the bundled city and meshes, beside targets.

    bash run bench --scale [--repeat N] [--quick]

Each row is timed in this run, beside the baseline it is held against where it has one
(`python -c "import numpy"` for start-up; the same route with every grid search in numpy
layers, `-numpy`, for the worlds the compiled search must not slow down). Whole commands
are timed as processes, alternating with their baseline; planning cases run in their own
process (`run.py --case`) for their own peak memory.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from harness import spawn_case, text_table  # noqa: E402

VENV_BIN = Path(sys.executable).parent
VERIFLY = str(VENV_BIN / "verifly")


def wall(cmd: list[str], cwd: Path) -> float:
    # As users run it: with the bytecode Python caches (this machine's shells turn it off).
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    t = time.perf_counter()
    subprocess.run(cmd, cwd=cwd, check=True, capture_output=True, timeout=300, env=env)
    return time.perf_counter() - t


def process(cmd: list[str], cwd: Path) -> tuple[float, float]:
    """Wall seconds and peak resident MB of one whole process (its own rusage)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)  # fmt: skip
    _, status, usage = os.wait4(proc.pid, 0)
    took = time.perf_counter() - t
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: exit {proc.returncode}")
    return took, usage.ru_maxrss / 1024


def city_rows(repeat: int, cwd: Path) -> list[dict[str, Any]]:
    """`verifly plan city` as a whole process, and a million triangles into grid boxes."""
    from verifly.scenarios import large_names

    if "city" not in large_names():
        return [{"case": "verifly plan city", "got": "no bundled city", "target": "<= 8 s",
                 "met": False}]  # fmt: skip
    runs = [process([VERIFLY, "plan", "city", "--out", str(cwd / f"city{i}")], cwd)
            for i in range(repeat)]  # fmt: skip
    t, mb = statistics.median(r[0] for r in runs), max(r[1] for r in runs)
    rows = [{"case": "verifly plan city (whole process)", "got": f"{t:.2f} s, {mb:.0f} MB",
             "target": "<= 8 s, <= 3 GB", "met": t <= 8 and mb <= 3072}]  # fmt: skip
    code = (
        f"import sys, time, numpy as np; sys.path.insert(0, {str(HERE)!r}); import bench_meshes as b; "
        "from verifly.meshes import cell_boxes; mesh = b.boxes(np.random.default_rng(0)); "
        "t = time.perf_counter(); boxes = cell_boxes(mesh, b.GRID); "
        "print(time.perf_counter() - t, len(mesh.faces), len(boxes))"
    )
    took = []
    for _ in range(repeat):
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              check=True, timeout=600)  # fmt: skip
        secs, faces, boxes = done.stdout.split()
        took.append(float(secs))
    t = statistics.median(took)
    rows.append({"case": f"{int(faces):,} triangles into the 10^8-point grid ({boxes} boxes)",
                 "got": f"{t:.2f} s", "target": "<= 10 s", "met": t <= 10})  # fmt: skip
    return rows


def paired(a: list[str], b: list[str], repeat: int, cwd: Path) -> tuple[float, float]:
    """Medians of `a` and `b`, run in turn (so both see the same load)."""
    wall(a, cwd), wall(b, cwd)  # warm the file cache and numba's on-disk cache
    ta, tb = [], []
    for _ in range(repeat):
        ta.append(wall(a, cwd))
        tb.append(wall(b, cwd))
    return statistics.median(ta), statistics.median(tb)


def startup_rows(repeat: int, cwd: Path) -> list[dict[str, Any]]:
    numpy = [sys.executable, "-c", "import numpy"]
    helped, base = paired([VERIFLY, "--help"], numpy, repeat, cwd)
    planned, _ = paired([VERIFLY, "plan", "demo", "--out", str(cwd / "plan")], numpy, repeat, cwd)
    return [
        {
            "case": "verifly --help",
            "got": f"{helped:.3f} s = {helped / base:.2f} x import numpy ({base:.3f} s)",
            "target": "<= 3 x import numpy",
            "met": helped <= 3 * base,
        },
        {
            "case": "verifly plan demo (whole process)",
            "got": f"{planned:.3f} s",
            "target": "<= 0.6 s",
            "met": planned <= 0.6,
        },
    ]


def world_rows(worlds: list[tuple[str, float | None, float | None]], repeat: int) -> list[dict]:
    """planner-explicit and the BFS baseline on each world, compiled and numpy."""
    from verifly.wavefront import COMPILED_FROM

    rows = []
    for spec, plan_s, bfs_s in worlds:
        w, d, h = (int(n) for n in spec.split(":")[0].split("x"))
        if (w + 2) * (d + 2) * (h + 2) < COMPILED_FROM:
            rows.append({"case": f"{spec} (all routes)", "target": "no slower than numpy",
                         "got": f"below {COMPILED_FROM:,} points: the numpy search, unchanged",
                         "met": True})  # fmt: skip
            continue
        got: dict[str, dict[str, Any]] = {}
        for method in ("planner-explicit", "planner-explicit-numpy", "bfs", "bfs-numpy"):
            print(f"... {spec} {method}", file=sys.stderr, flush=True)
            got[method] = spawn_case(HERE / "run.py", spec, method, repeat, 600.0, 1800.0)
        for route, target_s in (("planner-explicit", plan_s), ("bfs", bfs_s)):
            fast, slow = got[route], got[f"{route}-numpy"]
            if fast.get("status") != "ok" or slow.get("status") != "ok":
                rows.append({"case": f"{spec} {route}", "got": fast.get("status"),
                             "target": "", "met": False})  # fmt: skip
                continue
            t, mb, ref = fast["median_s"], fast["peak_mb"], slow["median_s"]
            if target_s is not None:
                target = f"<= {target_s:g} s" + (", <= 3 GB" if route != "bfs" else "")
                met = t <= target_s and (route == "bfs" or mb <= 3072)
            else:
                target, met = "no slower than numpy", t <= ref * 1.05
            rows.append({
                "case": f"{spec} {route}",
                "got": f"{t:.2f} s, {mb:.0f} MB (numpy {ref:.2f} s, {ref / t:.1f} x)",
                "target": target, "met": met,
            })  # fmt: skip
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="start-up and 200x200x50 only")
    ap.add_argument("--json", type=Path, default=HERE / "results" / "scale.json")
    ap.add_argument("--parts", default="startup,worlds,city", help="which rows (comma-separated)")
    args = ap.parse_args(argv)
    work = Path(os.environ.get("TMPDIR", "/tmp")) / f"verifly-bench-scale-{os.getpid()}"
    work.mkdir(parents=True, exist_ok=True)
    parts = set(args.parts.split(","))
    rows = startup_rows(max(5, args.repeat), work) if "startup" in parts else []
    worlds: list[tuple[str, float | None, float | None]] = [
        ("200x200x50", None, None),
        ("400x400x60", None, None),
    ]
    if not args.quick:
        worlds += [("600x600x80:boxes=200", None, None), ("1000x1000x100", 5.0, 1.5)]
    if "worlds" in parts:
        rows += world_rows(worlds, args.repeat)
    if "city" in parts and not args.quick:
        rows += city_rows(args.repeat, work)
    table = [["case", "measured (median)", "target", ""]]
    for r in rows:
        table.append([r["case"], str(r["got"]), r["target"], "met" if r["met"] else "NOT met"])
    print(text_table(table))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"rows": rows, "load_avg": os.getloadavg()}, indent=2))
    return 0 if all(r["met"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
