"""The sweep's summary (JSON and text, from one dict) and its figure."""

from __future__ import annotations

import json
import math
from pathlib import Path

from verifly.jsondata import JsonObject
from verifly.sweep.runner import SweepRun
from verifly.sweep.spec import SweepSpec
from verifly.sweep.stats import ALPHA, LEVEL, VariantVerdict, judge, verdict_dict
from verifly.sweep.table import ResultTable, rows_of


def summarise(spec: SweepSpec, run: SweepRun, out: Path) -> JsonObject:
    """Judge every row of this sweep in the table (resumed ones included)."""
    keys = [t.key for t in spec.tasks()]
    rows = rows_of(ResultTable(out / "results").read(), keys)
    verdicts = judge(rows, spec.plan_only)
    refuted = [v for v in verdicts if v.refuted]
    walls = [r["task_wall"] for r in rows if r.get("task_wall") is not None]
    return {
        "scenario": spec.source,
        "mode": "plan" if spec.plan_only else f"fly/{spec.gusts}",
        "fault_drift_success": spec.drift_success,
        "seeds": [spec.seeds[0], spec.seeds[-1] + 1] if spec.seeds else [],
        "vary": list(spec.vary_keys),
        "tasks": run.total,
        "rows": len(rows),
        "ran_now": run.done,
        "resumed": run.skipped,
        "missing": run.total - len(rows),
        "lost": run.lost,
        "duplicates_dropped": run.duplicates,
        "interrupted": run.interrupted,
        "complete": len(rows) == run.total,
        "workers": run.workers,
        "scheduler": run.address,
        "wall_seconds": run.wall,
        "tasks_per_minute": 60.0 * run.done / run.wall if run.wall > 0 else None,
        "median_task_wall": sorted(walls)[len(walls) // 2] if walls else None,
        "alpha": ALPHA,
        "level": LEVEL,
        "refuted": bool(refuted),
        "verdict": (
            "guarantee refuted by simulation"
            if refuted
            else ("planned" if spec.plan_only else "flights agree with the guarantee")
        ),
        "variants": [verdict_dict(v) for v in verdicts],
        "results": str(out / "results"),
        "figure": str(out / "figure.png"),
    }


def _pct(x: float | None, digits: int = 4) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}g}"


def render_text(s: JsonObject) -> str:
    """The human summary, written from the same dict as summary.json."""
    head = f"verifly sweep {s['scenario']} ({s['mode']}): {s['rows']} of {s['tasks']} tasks"
    if s["resumed"]:
        head += f" ({s['resumed']} from before, {s['ran_now']} now)"
    if s["interrupted"]:
        head += (
            f"; INTERRUPTED after {s['ran_now']} ran: --resume finishes the other {s['missing']}"
        )
    elif s["missing"]:
        head += f"; {s['missing']} missing (lost: {len(s['lost'])}): --resume runs them"
    lines = [head]
    if s.get("fault_drift_success") is not None:
        lines.append(f"  fault: the flights' gusts succeed with {s['fault_drift_success']:g}")
    for v in s["variants"]:
        lo, hi = v["interval"]
        lines.append(f"  [{v['variant']}] n={v['n']}")
        if s["mode"] == "plan":
            lines.append(
                f"    certified probability {_pct(v['certified'], 8)}, expected moves "
                f"{_pct(v['expected_moves'])}"
            )
            continue
        lines.append(
            f"    success {v['successes']}/{v['n']} = {v['rate']:.4f}, 95% CI [{lo:.4f}, {hi:.4f}]"
            f"  vs certified {_pct(v['certified'], 8)}"
            + (f"  (p = {v['p_value']:.3g})" if v["p_value"] is not None else "")
        )
        if v["mean_moves"] is not None:
            mlo, mhi = v["moves_interval"]
            lines.append(
                f"    moves (to the goal or a crash) mean {v['mean_moves']:.2f}, 95% CI "
                f"[{mlo:.2f}, {mhi:.2f}]  vs expected {_pct(v['expected_moves'])}"
                + ("" if v["moves_agree"] is not False else "  (outside the interval)")
            )
        if v["failed_seeds"]:
            shown = ", ".join(str(x) for x in v["failed_seeds"][:20])
            more = " ..." if len(v["failed_seeds"]) > 20 else ""
            lines.append(f"    failed seeds: {shown}{more}  outcomes {v['outcomes']}")
        if v["refuted"]:
            lines.append(f"    REFUTED at alpha = {s['alpha']:g}")
    rate = s["tasks_per_minute"]
    lines.append(
        f"  {s['verdict']}; {s['workers']} worker(s), {s['wall_seconds']:.1f} s"
        + (f", {rate:.0f} tasks/min" if rate else "")
    )
    lines.append(f"  table {s['results']}, figure {s['figure']}")
    return "\n".join(lines)


def write_summary(s: JsonObject, out: Path) -> None:
    (out / "summary.json").write_text(json.dumps(s, indent=2) + "\n", encoding="utf-8")
    (out / "summary.txt").write_text(render_text(s) + "\n", encoding="utf-8")


def draw(spec: SweepSpec, s: JsonObject, out: Path) -> Path:
    """Success rate vs certified probability per variant; moves against expected."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [t.key for t in spec.tasks()]
    rows = rows_of(ResultTable(out / "results").read(), keys)
    verdicts = [VariantVerdict(**_restore(v)) for v in s["variants"]]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.8))
    xs = range(len(verdicts))
    for i, v in zip(xs, verdicts, strict=True):
        if spec.plan_only:
            break
        lo, hi = v.interval
        ax1.errorbar(
            [i], [v.rate], yerr=[[v.rate - lo], [hi - v.rate]], fmt="o", color="tab:blue",
            capsize=5, label="flown: rate, 95% CI" if i == 0 else None,
        )  # fmt: skip
    cert = [v.certified for v in verdicts]
    ax1.plot(list(xs), [c if c is not None else math.nan for c in cert], "D", color="tab:red",
             label="certified probability")  # fmt: skip
    names = [v.variant if v.variant != "-" else Path(spec.source).stem for v in verdicts]
    ax1.set_xticks(list(xs), names, rotation=20 if len(names) > 1 else 0, ha="right")
    ax1.set_xlim(-0.5, len(verdicts) - 0.5)
    ax1.set_ylim(-0.02, 1.02)
    ax1.set_ylabel("probability of reaching the goal")
    ax1.set_title("success rate vs certificate")
    ax1.legend(loc="lower left")
    moves_by: dict[str, list[int]] = {}
    for r in rows:
        if r.get("moves") is not None and r["outcome"] in ("goal", "collision"):
            crash = 1 if r["outcome"] == "collision" else 0  # the model counts that move
            moves_by.setdefault(r["variant"], []).append(r["moves"] + (r.get("waits") or 0) + crash)
    for v in verdicts:
        data = moves_by.get(v.variant, [])
        if data:
            lo, hi = min(data), max(data)
            edges = [b - 0.5 for b in range(lo, hi + 2)]  # one bar per whole number of moves
            label = f"{v.variant if v.variant != '-' else 'flights'} (n={len(data)})"
            ax2.hist(data, bins=edges, alpha=0.5, label=label)
        if v.expected_moves is not None and math.isfinite(v.expected_moves):
            ax2.axvline(v.expected_moves, linestyle="--", color="black")
    ax2.set_xlabel("moves to the goal or a crash; dashed: expected moves of the plan")
    ax2.set_ylabel("flights")
    ax2.set_title("moves flown vs expected")
    if moves_by:
        ax2.legend()
    fig.suptitle(f"verifly sweep {Path(spec.source).stem}: {s['verdict']} ({s['rows']} tasks)")
    fig.tight_layout()
    path = out / "figure.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _restore(d: JsonObject) -> JsonObject:
    d = dict(d)
    d["interval"] = tuple(d["interval"])
    d["moves_interval"] = tuple(d["moves_interval"]) if d["moves_interval"] else None
    return d
