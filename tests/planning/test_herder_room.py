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


def test_a_turn_needs_room_at_its_corner_for_the_halfway_direction():
    """The compiled search's contract: a turn's corner cell must allow the direction halfway between the
    two headings (a smooth curve points there); with no cell allowing it, only a straight path exists."""
    cost = np.ones((20, 24))
    allowed = np.ones((8, 20, 24), dtype=bool)
    room = HerderRoom(0.95, 0.44, 0.9)
    no_turns = np.zeros_like(allowed)
    cells, headings, _, _ = herder_room.search(cost, allowed, no_turns, (2, 2), (2, 15), room)  # one row: straight
    assert set(headings.tolist()) == {0}
    with pytest.raises(PlanningError, match="no path keeps the herder"):
        herder_room.search(cost, allowed, no_turns, (2, 2), (12, 15), room)  # needs a turn
    only_column_9 = no_turns.copy()
    only_column_9[:, :, 9] = True
    cells, headings, _, _ = herder_room.search(cost, allowed, only_column_9, (2, 2), (12, 19), room)
    corners = [tuple(cells[j]) for j in range(len(cells) - 1) if headings[j + 1] != headings[j]]
    assert corners and all(column == 9 for _, column in corners), corners


def test_the_halfway_directions_are_stamped_like_the_headings():
    """``turning[a]`` is the room for the direction 22.5 degrees past heading ``a``, against brute force."""
    scenario = layouts.generate("standard", 7)
    plan_grid = plan_scenario(scenario).grid
    sheets = [Obstacle(o.x_m, o.y_m, o.radius_m, o.name) for o in scenario.obstacles]
    room = HerderRoom(0.95, 0.44, 0.9)
    allowed, turning = herder_room.allowed_headings(plan_grid, sheets, room)
    rng = np.random.default_rng(3)
    rows, cols = rng.integers(0, plan_grid.n_rows, 400), rng.integers(0, plan_grid.n_cols, 400)
    centres = np.array([[o.x_m, o.y_m] for o in sheets])
    slack_m = 0.25 * plan_grid.resolution_m
    for masks, offset_deg in ((allowed, 0.0), (turning, 22.5)):
        for a in range(8):
            angle = np.deg2rad(45.0 * a + offset_deg)
            u = np.array([np.cos(angle), np.sin(angle)])
            for r, c in zip(rows, cols, strict=True):
                target = np.array([plan_grid.x_m[c], plan_grid.y_m[r]])
                herder = target - np.linspace(room.standoff_min_m, room.standoff_max_m, 200)[:, None] * u
                closest = np.linalg.norm(herder[:, None, :] - centres[None], axis=2).min()
                if abs(closest - room.keep_out_m - slack_m) > 0.01:  # clear of the rim's sampling
                    assert masks[a, r, c] == (closest >= room.keep_out_m + slack_m), (a, offset_deg, r, c)


def test_the_exact_ends_fade_in_so_the_first_and_last_moves_keep_their_headings():
    """Only the end nodes were moved to the exact start and goal: at 0.1 m cells the curve's first tangent
    turned up to 25 degrees, and the herder waiting behind the target swung towards a sheet."""
    scenario = layouts.generate("standard", 7)  # its start lies 0.05 and 0.04 m off its cell's centre
    plan = plan_scenario(scenario)
    nodes, cells = plan.nodes_xy, plan.node_cells
    assert np.allclose(nodes[0], plan.start_xy) and np.allclose(nodes[-1], plan.goal_xy)
    res = plan.grid.resolution_m
    centres = plan.grid.centres_of(cells)
    assert np.all(np.abs(nodes - centres) <= res / 2 + 1e-9)  # every node inside its own cell
    for ends in (slice(0, 10), slice(-11, -1)):
        moves = np.diff(centres, axis=0)[ends]
        steps = np.diff(nodes, axis=0)[ends]
        cos = (moves * steps).sum(axis=1) / np.linalg.norm(moves, axis=1) / np.linalg.norm(steps, axis=1)
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 5.0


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
