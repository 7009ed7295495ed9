"""A small wind world the explicit route used to time out on (random world 506).

8 x 9 x 4 points, wind 0.975 perpendicular, drone radius 80 cm on a 100 cm grid: most of
the space is open, so a drone steered back after every drift leaves it (crash, or the
goal) only through several drifts in a row. Interval iteration's upper bound, iterated
down from 1, follows the policy that stays longest (about 1e9 moves) and took 180 to
230 s for `Pmax`, over the scenario's 60 s time-out; the text route's solver (Storm's
topological solver, optimistic value iteration per SCC, soundness forced) took 0.4 s.
The explicit route now uses that solver too (`topological_environment`). Here it must
answer, through the planning front door and within the scenario's time-out, the same
Pmax as the text route, with the certificate's promise kept.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from verifly import planning
from verifly.engines.storm.engine import StormEngine
from verifly.planning import Mission
from verifly.scenario import load_scenario
from verifly.worldbuild import world_for

WORLD_506 = """\
name = "safety_wind_506"
description = "a random world probing the box-to-grid rule at the box's faces"
safety_margin = 23.9
box_safety_scaling = 1.149
discretization_factor = 100.0
x_0 = -40.0
y_0 = 260.0
z_0 = 0.0
x_max = 784.291889821638
y_max = 1181.2380949405192
z_max = 447.2439111776457
start_x = -40.0
start_y = 1060.0
start_z = 0.0
goal_x = 660.0
goal_y = 260.0
goal_z = 0.0

[[objects]]
name = "TemplateCube_face_1"
min = [353.6, 1198.0, -43.6]
max = [1130.0, 1376.4, 129.9]

[[objects]]
name = "TemplateCube_pair_2"
min = [407.6, 319.3, 188.6]
max = [463.8, 458.2, 294.5]

[[objects]]
name = "TemplateCube_pair_3"
min = [463.8, 319.3, 188.6]
max = [520.1, 458.2, 294.5]

[sim]
clock_speed = 20.0
drone_radius = 80.0

[fly]
velocity = 5.0
poll_interval = 0.2
step_duration = 1.0
merging_distance = 74.6

[planning]
timeout = 60

[wind]
success = 0.975
drift = "perpendicular"
"""


def test_explicit_route_answers_world_506_with_the_text_routes_pmax(tmp_path: Path) -> None:
    path = tmp_path / "w506.toml"
    path.write_text(WORLD_506, encoding="utf-8")
    sc = load_scenario(path)
    world = world_for(sc, out_dir=tmp_path)
    assert world.shape == (8, 9, 4)

    def plan(encoding: str) -> planning.Plan:
        return planning.plan(world, Mission.from_scenario(sc), StormEngine(), encoding=encoding,
                             workdir=tmp_path / encoding, timeout=sc.planning.timeout)  # fmt: skip

    explicit, text = plan("explicit"), plan("lean")
    assert explicit.encoding == "explicit" and text.encoding == "wind"
    assert explicit.reachable and text.reachable
    assert explicit.pmax == pytest.approx(text.pmax, abs=2e-6)
    d = explicit.to_dict()
    assert "soundness forced" in d["precision"]
    assert 0.0 <= d["pmax_shortfall"] <= d["pmax_precision"]
    assert d["pmax_shortfall"] == pytest.approx(max(0.0, d["pmax"] - d["probability"]), abs=1e-12)
    assert explicit.probability == pytest.approx(text.probability, abs=2e-6)
