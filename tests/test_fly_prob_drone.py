"""End to end: the probabilistic other drone (`prob_drone`) flown by the controller.

The traffic loop flies "patrol" as the scenario's seeded Markov chain on the mission's
clock; the pilot follows the policy keyed by the progress it observes. Over a fixed
set of seeds, success (goal reached, never within the safety distance of patrol) is
computed here from both vehicles' trajectories in the simulator's `trajectory.jsonl`,
not taken from the controller, and compared with the guaranteed probability.
`pytest -s` prints the figures.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from verifly.controller import MissionOptions, MissionResult, client_factory, run_mission
from verifly.engines.resolve import make_engine
from verifly.scenario import Scenario, load_scenario
from verifly.scenarios import resolve
from verifly.sim import Scene, Simulator, read_trajectory
from verifly.world import unreal_to_ned

pytestmark = pytest.mark.timeout(120)

CLOCK = 10.0
SEEDS = range(5)


def fly(sc: Scenario, out: Path, seed: int) -> MissionResult:
    with Simulator(Scene.from_scenario(sc), port=0, clock_speed=CLOCK, out_dir=out) as sim:
        opts = MissionOptions(clock_speed=CLOCK, trajectory_from_sim=True, traffic_seed=seed)
        return run_mission(
            sc,
            client_factory=client_factory("127.0.0.1", sim.port),
            engine=make_engine("storm"),
            out_dir=out,
            options=opts,
        )


def closest_approach(sc: Scenario, out: Path) -> tuple[float, float, Any]:
    """(Chebyshev grid distance, metres, time) of the closest approach, both at rest.

    Samples of both vehicles at (about) the same simulated time, each in world NED
    (patrol's own frame starts at its route's first point), in grid units.
    """
    other = next(d for d in sc.other_drones if d.mode == "probabilistic")
    traj = read_trajectory(out / "trajectory.jsonl")
    ours, theirs = traj["SimpleFlight"], traj[other.name]
    offset = unreal_to_ned(sc.grid.point(tuple(other.grid_path[0])), sc.start)
    alpha = sc.grid.alpha / 100.0  # metres between grid points
    best = (math.inf, math.inf, None)
    j = 0
    for s in ours:
        while j + 1 < len(theirs) and abs(theirs[j + 1].ns - s.ns) <= abs(theirs[j].ns - s.ns):  # type: ignore[operator]
            j += 1
        o = tuple(a + b for a, b in zip(theirs[j].pos, offset, strict=True))
        cheb = max(abs(a - b) for a, b in zip(s.pos, o, strict=True)) / alpha
        metres = math.dist(s.pos, o)
        if (cheb, metres) < best[:2]:
            best = (cheb, metres, s.t)
    return best


def test_prob_drone_policy_over_seeds(tmp_path: Path) -> None:
    sc = load_scenario(resolve("prob_drone"))
    other = next(d for d in sc.other_drones if d.mode == "probabilistic")
    rows = []
    for seed in SEEDS:
        out = tmp_path / f"seed{seed}"
        r = fly(sc, out, seed)
        cheb, metres, when = closest_approach(sc, out)
        # Safe: never within the safety distance (grid points, Chebyshev) of patrol; half
        # a grid point of slack for where the samples catch a drone between points.
        safe = cheb > other.safety_distance + 0.5
        rows.append((seed, r.outcome, r.steps, r.waits, r.off_policy, round(cheb, 2), safe))
        p = r.probability
    print("\nprob_drone (seed, outcome, moves, waits, off-policy, closest Chebyshev, safe):")
    for row in rows:
        print("  ", row)
    n = len(rows)
    ok = sum(1 for r in rows if r[1] == "goal" and r[6])
    print(f"  success {ok}/{n} = {ok / n:.2f} vs guaranteed {p:.4f}")
    assert 0.5 < p <= 1  # waiting for patrol makes it 1 here
    # Failures allowed: the smallest k with P(more than k failures) < 1% at probability p.
    allowed = next(
        k
        for k in range(n + 1)
        if sum(math.comb(n, j) * (1 - p) ** j * p ** (n - j) for j in range(k + 1, n + 1)) < 0.01
    )
    assert n - ok <= allowed
    # The controller's verdict agrees with the trajectories'.
    assert all((r[1] == "goal") == r[6] for r in rows if r[1] in ("goal", "collision"))
    # The policy reacted to patrol: it waited somewhere, and followed the policy throughout.
    assert any(r[3] > 0 for r in rows) and all(r[4] == 0 for r in rows)
