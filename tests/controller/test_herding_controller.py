"""The herding controller on its own: geometry, standoff, guards, reach estimate, stuck and approach.

No simulator: a straight plan along +y (east) and synthetic observations, so every expectation
follows from the control law of ``docs/controller.md``.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gcs.controller import (
    ControllerGains,
    HerdingController,
    keep_clear,
    push_direction,
    reach_update,
    standoff_for_speed,
)
from planning.curves import bezier
from planning.trajectory import Trajectory

DT_S = 0.02  # the live service's 50 Hz
START = np.array([1.0, 1.0])
EAST = np.array([0.0, 1.0])
PLAN_SPEED_M_S = 0.4


def straight_plan() -> Trajectory:
    """4 m east in 10 s (0.4 m/s), from (1, 1) to (1, 5)."""
    return Trajectory(bezier(np.array([START, START + 4.0 * EAST])), 10.0)


def controller(**gains) -> HerdingController:
    return HerdingController(straight_plan(), flight_height_m=1.0, gains=replace(ControllerGains(), **gains))


def on_plan(t_s: float) -> np.ndarray:
    return START + PLAN_SPEED_M_S * min(t_s, 10.0) * EAST


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


# -- geometry ---------------------------------------------------------------------


def test_herder_stands_behind_the_target_opposite_the_direction_it_must_move():
    ctl = controller()
    g = ctl.gains
    target = on_plan(2.0)
    _, cmd = ctl.update(ctl.initial_state(), 2.0, target, PLAN_SPEED_M_S * EAST, target - 0.6 * EAST)
    # On the plan: straight behind, at the standoff whose steady push is the plan's speed.
    assert cmd.standoff_m == pytest.approx(g.push_reach_m - PLAN_SPEED_M_S / g.push_slope_1_s)
    assert cmd.desired_herder_xy == pytest.approx(target - cmd.standoff_m * EAST)
    assert cmd.along_error_m == pytest.approx(0.0, abs=2e-3) and cmd.cross_error_m == pytest.approx(0.0, abs=1e-9)
    assert cmd.position_ned[2] == -1.0  # at the herding height, NED


def test_a_target_off_the_path_is_pushed_back_towards_it():
    ctl = controller()
    for side in (+1.0, -1.0):
        target = on_plan(2.0) + side * np.array([0.2, 0.0])  # 0.2 m north / south of the path
        _, cmd = ctl.update(ctl.initial_state(), 2.0, target, PLAN_SPEED_M_S * EAST, target - 0.6 * EAST)
        push = unit(target - cmd.desired_herder_xy)  # the jet pushes the target away from the herder
        assert push @ EAST > 0.9  # still forward along the path ...
        assert side * push[0] < -0.05  # ... and back towards it
        assert side * (cmd.desired_herder_xy[0] - target[0]) > 0.0  # the herder is further out than the target


def test_push_direction_is_the_tangent_on_the_path_and_bounded_off_it():
    g = ControllerGains()
    assert push_direction(EAST, 0.4, 0.0, g) == pytest.approx(EAST)
    far_off = push_direction(EAST, 0.4, 5.0, g)
    assert np.linalg.norm(far_off) == pytest.approx(1.0)
    assert np.arccos(far_off @ EAST) == pytest.approx(g.max_push_angle_rad)


def test_the_setpoint_converges_behind_a_target_that_follows_the_plan():
    """Closed loop on paper: the target moves exactly as planned and the herder flies exactly its setpoint."""
    ctl = controller()
    state = ctl.initial_state()
    herder = on_plan(0.0) - 0.85 * EAST
    for k in range(int(4.0 / DT_S)):
        t = k * DT_S
        state, cmd = ctl.update(state, t, on_plan(t), PLAN_SPEED_M_S * EAST, herder)
        herder = cmd.position_ned[:2]
    assert herder == pytest.approx(on_plan(t) - cmd.standoff_m * EAST, abs=0.01)
    assert cmd.velocity_ned[:2] == pytest.approx(PLAN_SPEED_M_S * EAST, abs=0.02)


# -- standoff ---------------------------------------------------------------------


def test_standoff_shrinks_when_more_speed_is_needed():
    g = ControllerGains()
    speeds = [0.0, 0.2, 0.4, 0.6, 0.8]
    standoffs = [standoff_for_speed(s, g.push_reach_m, g) for s in speeds]
    assert all(a > b for a, b in zip(standoffs, standoffs[1:], strict=False))
    assert standoff_for_speed(5.0, g.push_reach_m, g) == g.min_standoff_m  # never into the pinning zone
    assert standoff_for_speed(-1.0, 2.0, g) == g.max_standoff_m


def test_a_lagging_target_gets_the_herder_closer_and_a_leading_one_further():
    ctl = controller()
    t = 5.0
    standoff = {}
    for lag_m in (-0.1, 0.0, 0.1):
        target = on_plan(t) - lag_m * EAST
        _, cmd = ctl.update(ctl.initial_state(), t, target, PLAN_SPEED_M_S * EAST, target - 0.6 * EAST)
        standoff[lag_m] = cmd.standoff_m
        assert cmd.along_error_m == pytest.approx(lag_m, abs=2e-3)
    assert standoff[0.1] < standoff[0.0] < standoff[-0.1]
    # The physical slope carries the rest: r changes by k_along / k per metre of lag.
    g = ctl.gains
    assert standoff[0.0] - standoff[0.1] == pytest.approx(0.1 * g.k_along_1_s / g.push_slope_1_s, rel=0.05)


def test_a_pinned_target_makes_the_herder_back_off_to_the_breakaway_distance():
    ctl = controller()
    g = ctl.gains
    target = on_plan(0.0)  # at rest, 1.2 m behind the plan at t = 3 s, after it had slid once
    state = ctl.initial_state()._replace(velocity_xy=(0.0, 0.0), started=True)
    _, close = ctl.update(state, 3.0, target, np.zeros(2), target - 0.35 * EAST)
    _, fine = ctl.update(state, 3.0, target, np.zeros(2), target - 0.46 * EAST)
    assert close.standoff_m == g.breakaway_standoff_m
    assert fine.standoff_m == g.min_standoff_m


def test_a_target_that_has_not_broken_free_yet_is_not_charged_at():
    ctl = controller()
    g = ctl.gains
    target = on_plan(0.0)  # still where it lay, the plan 0.4 m ahead
    _, waiting = ctl.update(ctl.initial_state(), 1.0, target, np.zeros(2), target - 0.85 * EAST)
    assert waiting.standoff_m == g.breakaway_standoff_m
    slid = ctl.initial_state()._replace(started=True)
    _, going = ctl.update(slid, 1.0, target, np.zeros(2), target - 0.85 * EAST)
    assert going.standoff_m < g.breakaway_standoff_m


def test_the_herder_does_not_rush_at_a_target_that_has_not_broken_free():
    ctl = controller()
    g = ctl.gains
    state = ctl.initial_state()
    target = on_plan(0.0)
    herder = target - 0.85 * EAST
    for k in range(int(1.5 / DT_S)):
        state, cmd = ctl.update(state, k * DT_S, target, np.zeros(2), herder)
        herder = cmd.position_ned[:2]
        assert state.reference_velocity_xy @ EAST <= g.start_closing_speed_m_s + 1e-9
    assert np.linalg.norm(target - herder) == pytest.approx(g.breakaway_standoff_m, abs=0.02)


# -- guards -----------------------------------------------------------------------


def test_keep_clear_moves_a_point_to_the_rim_of_an_obstacle_disk():
    obstacle = np.array([1.0, 2.0])
    inside = obstacle + np.array([0.3, 0.4])  # 0.5 m away
    moved = keep_clear(inside, [obstacle], 0.8)
    assert np.linalg.norm(moved - obstacle) == pytest.approx(0.8)
    assert unit(moved - obstacle) == pytest.approx(unit(inside - obstacle))  # radially outwards
    outside = obstacle + np.array([0.9, 0.0])
    assert keep_clear(outside, [obstacle], 0.8) == pytest.approx(outside)
    two = [obstacle, obstacle + np.array([1.0, 0.0])]
    assert min(np.linalg.norm(keep_clear(obstacle + np.array([0.5, 0.1]), two, 0.8) - o) for o in two) >= 0.8 - 1e-9


def test_the_herder_setpoint_keeps_out_of_an_untargeted_sheet():
    ctl = controller()
    target = on_plan(2.0)
    sheet = target - 0.6 * EAST + np.array([0.3, 0.0])  # right next to where the herder wants to be
    _, cmd = ctl.update(ctl.initial_state(), 2.0, target, PLAN_SPEED_M_S * EAST, target - 0.6 * EAST, [sheet])
    assert np.linalg.norm(cmd.desired_herder_xy - sheet) == pytest.approx(ctl.keep_out_m + ctl.gains.keep_out_margin_m)


def test_herder_speed_acceleration_and_target_speed_are_limited():
    ctl = controller()
    g = ctl.gains
    state = ctl.initial_state()._replace(started=True)  # no start-up cap on closing in
    herder = on_plan(0.0) + np.array([2.5, -2.5])  # far from where it should be
    target = on_plan(0.0)  # and the target lags more and more
    previous, previous_velocity, fastest = None, np.zeros(2), 0.0
    for k in range(int(3.0 / DT_S)):
        state, cmd = ctl.update(state, k * DT_S, target, np.zeros(2), herder)
        assert np.linalg.norm(cmd.velocity_ned[:2]) <= g.max_herder_speed_m_s + 1e-9
        assert np.linalg.norm(state.reference_velocity_xy) <= g.max_herder_speed_m_s + 1e-9
        assert cmd.target_speed_cmd_m_s <= g.max_target_speed_m_s + 1e-9
        if previous is not None:
            step = np.linalg.norm(cmd.position_ned[:2] - previous.position_ned[:2])
            assert step <= g.max_herder_speed_m_s * DT_S + 1e-9
            dv = np.linalg.norm(np.subtract(state.reference_velocity_xy, previous_velocity))
            assert dv <= g.max_herder_acc_m_s2 * DT_S + 1e-9
        previous, previous_velocity = cmd, state.reference_velocity_xy
        fastest = max(fastest, float(np.linalg.norm(state.reference_velocity_xy)))
    assert fastest == pytest.approx(g.max_herder_speed_m_s)  # the limit was reached, not just respected


# -- reach estimate ---------------------------------------------------------------


def estimate_reach(true_reach_m: float, standoff_m: float, seconds: float = 12.0) -> tuple[float, float]:
    """Feed the controller a sheet that obeys s = k (R_true - r) with the herder held ``standoff_m`` behind."""
    ctl = controller()
    speed = ctl.gains.push_slope_1_s * (true_reach_m - standoff_m)
    state = ctl.initial_state()
    for k in range(int(seconds / DT_S)):
        t = k * DT_S
        target = START + speed * t * EAST
        state, cmd = ctl.update(state, t, target, speed * EAST, target - standoff_m * EAST)
    return cmd.push_reach_m, cmd.push_gain


def test_reach_estimate_converges_up_for_a_strong_sheet():
    reach, gain = estimate_reach(0.82, 0.62)
    assert reach == pytest.approx(0.82, abs=0.01)
    assert gain > 1.5


def test_reach_estimate_converges_down_for_a_weak_sheet():
    reach, gain = estimate_reach(0.60, 0.50)
    assert reach == pytest.approx(0.60, abs=0.01)
    assert gain < 0.5


def test_reach_estimate_learns_nothing_from_a_sheet_at_rest_or_out_of_reach():
    ctl = controller()
    state = ctl.initial_state()
    target = on_plan(0.0)
    for k in range(100):
        state, cmd = ctl.update(state, k * DT_S, target, np.zeros(2), target - 0.48 * EAST)
    assert cmd.push_reach_m == ctl.gains.push_reach_m
    g = ctl.gains
    assert reach_update(0.7, 0.6, 10.0, 1.0, g) == g.max_push_reach_m  # bounded
    assert reach_update(0.7, 0.45, -10.0, 1.0, g) == g.min_push_reach_m


# -- stuck ------------------------------------------------------------------------


def test_a_target_that_never_moves_is_reported_stuck_after_stuck_s():
    ctl = controller()
    state = ctl.initial_state()
    target = on_plan(0.0)
    flags = []
    for k in range(int((ctl.gains.stuck_s + 1.0) / DT_S)):
        state, cmd = ctl.update(state, k * DT_S, target, np.zeros(2), target - 0.48 * EAST)
        flags.append((k * DT_S, cmd.stuck))
    assert not any(stuck for t, stuck in flags if t < ctl.gains.stuck_s - 1e-9)
    assert all(stuck for t, stuck in flags if t >= ctl.gains.stuck_s + 1e-9)


def test_a_moving_target_or_one_resting_at_the_goal_is_not_stuck():
    ctl = controller()
    state = ctl.initial_state()
    for k in range(int(8.0 / DT_S)):
        t = k * DT_S
        state, cmd = ctl.update(state, t, on_plan(t), PLAN_SPEED_M_S * EAST, on_plan(t) - 0.6 * EAST)
        assert not cmd.stuck
    at_goal = straight_plan().goal_m - 0.2 * EAST
    state = ctl.initial_state()
    for k in range(int(8.0 / DT_S)):
        state, cmd = ctl.update(state, 10.0 + k * DT_S, at_goal, np.zeros(2), at_goal - 0.8 * EAST)
    assert not cmd.stuck


# -- approach ---------------------------------------------------------------------


def fly_approach(ctl: HerdingController, herder: np.ndarray, target: np.ndarray, sheets=(), ticks: int = 1500):
    """Tick the approach with a herder that is wherever its last setpoint was (a perfect follower);
    returns every setpoint and the last command."""
    state = ctl.initial_approach_state()
    setpoints = []
    cmd = None
    for k in range(ticks):
        state, cmd = ctl.approach(state, DT_S * k, herder, target, sheets)
        setpoints.append(cmd.position_ned[:2].copy())
        herder = cmd.position_ned[:2]
        if cmd.phase == "creep":
            break
    return np.array(setpoints), cmd


def test_approach_flies_to_the_waiting_point_then_creeps_in_and_is_ready_when_settled():
    ctl = controller()
    g = ctl.gains
    target = START
    far = ctl.approach_point(target)
    assert far == pytest.approx(target - g.approach_far_m * EAST)
    setpoints, cmd = fly_approach(ctl, target - 2.0 * EAST, target)
    assert cmd.phase == "creep" and cmd.position_ned[2] == -1.0
    assert setpoints[-2] == pytest.approx(far, abs=g.ready_tolerance_m)  # arrived at the waiting point ...
    steps = np.linalg.norm(np.diff(setpoints[:-1], axis=0), axis=1)
    assert steps.max() <= g.approach_speed_m_s * DT_S + 1e-9  # ... at no more than the approach speed
    creep = ctl.approach_setpoint(far, target)
    assert creep.phase == "creep"
    assert creep.velocity_ned[:2] == pytest.approx(g.creep_speed_m_s * EAST)
    gap = np.linalg.norm(target - creep.position_ned[:2])
    assert g.approach_near_m <= gap < g.approach_far_m
    near = ctl.approach_point(target, g.approach_near_m)
    assert ctl.approach_setpoint(near, target).velocity_ned == pytest.approx(np.zeros(3))
    assert not ctl.ready_to_herd(far, np.zeros(2), target)
    assert not ctl.ready_to_herd(near, np.array([0.2, 0.0]), target)  # still moving
    assert ctl.ready_to_herd(near, np.zeros(2), target)


def test_herding_starts_as_soon_as_the_target_starts_to_slide():
    ctl = controller()
    far = ctl.approach_point(START)
    assert not ctl.ready_to_herd(far, np.zeros(2), START + 0.005 * EAST)
    assert ctl.ready_to_herd(far, np.zeros(2), START + 0.02 * EAST)


def test_approach_from_in_front_goes_round_the_target_never_over_it():
    ctl = controller()
    g = ctl.gains
    setpoints, cmd = fly_approach(ctl, START + 1.0 * EAST, START)  # in front: it must not fly over the target
    assert cmd.phase == "creep"
    before_creep = setpoints[:-1]
    assert np.linalg.norm(before_creep - START, axis=1).min() >= g.approach_far_m - 0.02 - 1e-6


def test_the_approach_brakes_into_each_bend_of_its_route():
    # The vehicle lags its setpoint: a route turned at full speed round the target's disk overshot its
    # corner by 0.25 m towards a sheet (generated layout standard-1022).
    ctl = controller()
    g = ctl.gains
    state = ctl.initial_approach_state()
    herder = START + 1.0 * EAST  # in front: the route goes round the target's disk, bend after bend
    arrivals = []  # (speed along the route, the bend's cos) on the last tick before each bend
    for k in range(1500):
        before = state.route.progress_s_m
        state, cmd = ctl.approach(state, DT_S * k, herder, START)
        if cmd.phase == "creep":
            break
        route = state.route
        vertices, s_m = np.array(route.route_xy), route.route_s_m
        for j in range(1, len(vertices) - 1):
            if before < s_m[j] - 1e-9 and route.progress_s_m >= s_m[j] - 0.03:
                cos_turn = float(unit(vertices[j] - vertices[j - 1]) @ unit(vertices[j + 1] - vertices[j]))
                arrivals.append(((route.progress_s_m - before) / DT_S, cos_turn))
        herder = cmd.position_ned[:2]
    assert cmd.phase == "creep"
    assert len(arrivals) >= 3, "the route round the target has bends"
    for speed, cos_turn in arrivals:
        assert speed <= max(g.approach_speed_m_s * cos_turn, 0.15) + 0.06
    assert min(speed for speed, _ in arrivals) < g.approach_speed_m_s - 0.1


def test_approach_keeps_out_of_untargeted_sheets_all_the_way():
    ctl = controller()
    sheet = START - np.array([0.0, 2.0]) + np.array([0.2, 0.0])  # right on the straight line in
    setpoints, cmd = fly_approach(ctl, START - 4.0 * EAST, START, [sheet])
    assert cmd.phase == "creep"
    assert np.linalg.norm(setpoints - sheet, axis=1).min() >= ctl.keep_out_m - 1e-9


# -- path frame -------------------------------------------------------------------


def test_projection_measures_progress_along_the_path_not_in_time():
    ctl = controller()
    s, foot, tangent = ctl.project(START + np.array([0.3, 1.2]), 1.0)
    assert s == pytest.approx(1.2, abs=2e-3)
    assert foot == pytest.approx(START + 1.2 * EAST, abs=2e-3)
    assert tangent == pytest.approx(EAST)
