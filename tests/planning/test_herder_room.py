"""The herder's room in the planner: the track check, the lattice's turns, and plans on generated layouts."""
from __future__ import annotations

import numpy as np
import pytest

from herd import layouts
from planning import herder_room
from planning.errors import PlanningError
from planning.grid import Obstacle
from planning.herder_room import HerderRoom
from planning.planner import plan_scenario


def _herder_track_brute_force(plan, samples: int = 6000, standoffs: int = 9) -> float:
    """The herder's closest pass to a sheet, from the curve's points alone (tangents by differences)."""
    points = plan.curve.points(np.linspace(0.0, 1.0, samples))
    step = np.gradient(points, axis=0)
    unit = step / np.linalg.norm(step, axis=1, keepdims=True)
    room = plan.options.herder.room
    r = np.linspace(room.standoff_min_m, room.standoff_max_m, standoffs)
    herder = points[:, None, :] - r[None, :, None] * unit[:, None, :]
    sheets = np.array([[o.x_m, o.y_m] for o in plan.obstacles])
    return float(np.linalg.norm(herder[:, :, None, :] - sheets[None, None], axis=3).min())


def test_the_track_check_takes_tangents_of_any_length():
    """A curve's d/du is metres per unit parameter, not a unit vector: the check normalises it (it did
    not, and put the herder metres behind the target, so it failed good curves and passed bad ones)."""
    room = HerderRoom(0.95, 0.44, 0.9)
    sheet = [Obstacle(1.0, 0.0, name="sheet")]
    points = np.array([[1.0, 1.5], [1.0, 2.0]])
    unit = np.array([[0.0, 1.0], [0.0, 1.0]])
    d_unit = herder_room.herder_track_clearance(points, unit, sheet, room)
    d_long = herder_room.herder_track_clearance(points, 7.5 * unit, sheet, room)
    assert d_long == d_unit
    assert d_unit[0] == pytest.approx(1.5 - 0.9)  # the herder 0.9 m behind the first point


@pytest.mark.parametrize("family", ["standard", "hard"])
def test_plans_on_generated_layouts_keep_the_room_they_claim(family):
    """Every plan keeps its herder room by an independent check (one that cannot is refused), and its
    lattice path turns at most 45 degrees a step (the herder swings through every heading between)."""
    checked = 0
    for scenario in layouts.generate_many(family, range(200, 212)):
        try:
            plan = plan_scenario(scenario)
        except PlanningError as exc:
            assert exc.code == "no_herder_room"
            continue
        steps = np.diff(plan.node_cells, axis=0)
        headings = np.arctan2(steps[:, 0], steps[:, 1])
        turns = np.abs((np.diff(headings) + np.pi) % (2 * np.pi) - np.pi)
        assert turns.max(initial=0.0) <= np.pi / 4 + 1e-9, scenario.name
        checked += 1
        keep_out = plan.options.herder.room.keep_out_m
        assert _herder_track_brute_force(plan) >= keep_out - 0.02, scenario.name
    assert checked >= 4


def test_the_mission_keeps_the_extra_room_its_plan_found():
    """The keep-out filter of the model mission (as of the live one) grows by the plan's extra room: no
    herding setpoint comes closer to a sheet than the disturbance radius plus that extra."""
    from herd.model_mission import fly_model_mission

    for scenario in layouts.generate_many("standard", range(200, 230)):
        try:
            plan = plan_scenario(scenario)
        except PlanningError:
            continue
        if plan.options.herder.extra_room_m >= 0.1:
            break
    else:
        pytest.fail("no generated layout in 200:230 left room for more than the minimum")
    radius = plan.herder_keep_out_radius_m(scenario.herder.disturbance_radius_m)
    assert radius == pytest.approx(scenario.herder.disturbance_radius_m + plan.options.herder.extra_room_m)
    # A sheet put 0.8 m beside the path's middle (after planning): the herder's nominal place behind the
    # target passes inside its keep-out, so the filter, with its radius, decides where the setpoints go.
    mid = plan.trajectory.state(plan.trajectory.duration_s / 2)
    normal = np.array([-mid.tangent[0][1], mid.tangent[0][0]])
    beside = mid.position_m[0] + 0.8 * normal
    sheets = [o.model_copy(update={"x_m": float(beside[0]), "y_m": float(beside[1])}) if i == 0 else o
              for i, o in enumerate(scenario.obstacles)]
    moved = scenario.model_copy(update={"obstacles": sheets})
    result = fly_model_mission(moved, plan, seed=0, physics="nominal")
    herding = result.phase == "herding"
    closest = np.linalg.norm(result.setpoint_xy[herding] - beside, axis=1).min()
    assert radius + 0.05 - 1e-6 <= closest < radius + 0.2  # ControllerGains.keep_out_tracking_m; it is the rim
