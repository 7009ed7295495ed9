"""Fly a mission in the built-in simulator and watch its events through a hook.

    python examples/fly_with_hook.py

`on_event` is called with every event as the mission records it (the same events as the
report's events.jsonl): here it prints the plan, each step and the stop, and
counts the kinds. A hook that raises ends the mission; this one only watches.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import verifly
from verifly.controller.state import Event, MissionState


class Watch:
    """The hook: a line for the events worth a line, a count of every kind."""

    def __init__(self) -> None:
        self.kinds: Counter[str] = Counter()

    def __call__(self, event: Event, state: MissionState) -> None:
        self.kinds[event.kind] += 1
        d = event.data
        if event.kind == "plan":
            print(f"plan: {d['length']} moves, {d['states']:,} states in {d['engine']}")
        elif event.kind == "step":  # one per straight segment flown
            print(f"step {d['index']}/{d['of']} at {tuple(d['point'])}")
        elif event.kind == "stop":
            print(f"stop: {d['reason']}")


def run(
    out: Path | None = None, scenario: str = "demo", clock_speed: float = 50.0
) -> verifly.MissionResult:
    watch = Watch()
    result = verifly.fly(scenario, clock_speed=clock_speed, out=out, on_event=watch)
    print(f"{result.outcome} (exit {result.exit_code}) after {result.steps} moves")
    print(f"events: {dict(watch.kinds)}")
    summary = result.summary  # the report's summary.json
    print(f"report in {result.report_dir}: {summary['mission_time_s']:.1f} s simulated")
    return result


def main() -> None:
    run()


if __name__ == "__main__":
    main()
