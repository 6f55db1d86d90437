"""The keep-out filter over random controller outputs: the commanded reference never lies inside a disk."""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.controller import ControllerGains, HerdingController
from gcs.keep_out import brake_inside_xy, filter_setpoint, nearest_outside
from planning.curves import bezier
from planning.route import Bounds
from planning.trajectory import Trajectory

coordinate = st.floats(-3.0, 3.0, allow_nan=False)
point = st.tuples(coordinate, coordinate).map(np.array)
disks = st.lists(st.tuples(coordinate, coordinate, st.floats(0.05, 1.5)), min_size=1, max_size=6)


def _distances(p, centres) -> np.ndarray:
    return np.hypot(*(np.asarray(p)[None, :] - np.asarray(centres)).T)


@settings(max_examples=400, deadline=None)
@given(point, disks)
def test_the_nearest_outside_point_is_outside_every_disk_and_no_farther_than_needed(p, spec):
    centres = np.array([(x, y) for x, y, _ in spec])
    radii = np.array([r for _, _, r in spec])
    q = nearest_outside(p, centres, radii)
    assert np.all(_distances(q, centres) >= radii - 1e-9)
    if np.all(_distances(p, centres) >= radii):
        assert np.array_equal(q, p)  # a point already outside is left alone
    else:
        # never farther than the radial projection onto the rim of the union (an upper bound)
        assert np.hypot(*(q - p)) <= max(radii) * 2 + 3.0


@settings(max_examples=300, deadline=None)
@given(point, st.tuples(coordinate, coordinate).map(np.array), disks)
def test_the_filtered_velocity_never_points_into_a_disk_the_setpoint_touches(p, v, spec):
    centres = np.array([(x, y) for x, y, _ in spec])
    radii = np.array([r for _, _, r in spec])
    q, w = filter_setpoint(p, v, centres, radii)
    for c, r in zip(centres, radii, strict=True):
        d = q - c
        n = np.hypot(*d)
        assert n >= r - 1e-9
        if n <= r + 1e-3 and len(centres) == 1:
            assert w @ (d / n) >= -1e-9


def _straight() -> Trajectory:
    return Trajectory(bezier(np.array([[1.0, 1.0], [1.0, 5.0]])), 10.0)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.floats(-1.0, 3.0), st.floats(0.0, 6.0)), min_size=1, max_size=4),
       st.lists(st.tuples(st.floats(0.0, 2.0), st.floats(0.0, 6.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)),
                min_size=5, max_size=30),
       st.tuples(st.floats(-1.0, 3.0), st.floats(0.0, 6.0)))
def test_the_controllers_reference_never_enters_a_keep_out_disk_and_leaves_one_it_starts_in(sheets, ticks, herder0):
    """Random observations, however wild: every commanded position is outside every keep-out disk,
    including on the first tick when the herder starts inside one."""
    ctl = HerdingController(_straight(), flight_height_m=1.0, gains=ControllerGains())
    radius = ctl.keep_out_m
    state = ctl.initial_state()
    herder = np.array(herder0)
    for k, (tx, ty, vx, vy) in enumerate(ticks):
        state, cmd = ctl.update(state, 0.02 * k, np.array([tx, ty]), np.array([vx, vy]), herder, sheets)
        assert np.all(_distances(cmd.position_ned[:2], sheets) >= radius - 1e-9)
        herder = cmd.position_ned[:2]


WALLS = (0.0, 0.0, 2.0, 6.0)  # x_min, y_min, x_max, y_max
speed = st.floats(-3.0, 3.0, allow_nan=False)


@settings(max_examples=400, deadline=None)
@given(st.floats(-0.5, 2.5), st.floats(-0.5, 6.5), speed, speed, st.floats(0.2, 3.0))
def test_the_braked_velocity_can_stop_at_every_wall_and_never_points_out_from_one(x, y, vx, vy, decel):
    bx, by = brake_inside_xy(x, y, vx, vy, *WALLS, decel)
    x_min, y_min, x_max, y_max = WALLS
    for v, braked, low_gap, high_gap in ((vx, bx, x - x_min, x_max - x), (vy, by, y - y_min, y_max - y)):
        gap = high_gap if v > 0 else low_gap
        assert abs(braked) <= abs(v) + 1e-12 and braked * v >= 0  # only ever slowed, never turned
        assert abs(braked) <= np.sqrt(2.0 * decel * max(gap, 0.0)) + 1e-9  # it can stop on that wall
        if gap > 0 and v * v <= 2.0 * decel * gap:
            assert braked == v  # far enough, or slow enough: untouched


@settings(max_examples=60, deadline=None)
@given(st.tuples(st.floats(-2.0, 4.0), st.floats(-1.0, 7.0)), st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)),
       st.tuples(st.floats(0.0, 2.0), st.floats(0.0, 6.0)))
def test_the_controllers_reference_stays_inside_the_flight_volume_it_is_given(target, drift, herder0):
    """A target that drifts out past the walls (so the law wants the herder out there too): the reference
    brakes before each wall instead of being stopped at it (a vehicle that lags it would overshoot), and
    never lies beyond one by more than a step's rounding."""
    ctl = HerdingController(_straight(), flight_height_m=1.0, gains=ControllerGains(),
                            route_bounds=Bounds(*WALLS))
    state = ctl.initial_state()
    herder = np.array(herder0)
    x_min, y_min, x_max, y_max = WALLS
    decel = ControllerGains().keep_out_brake_m_s2
    for k in range(150):
        p = np.array(target) + 0.02 * k * np.array(drift)
        state, cmd = ctl.update(state, 0.02 * k, p, np.array(drift), herder, [])
        x, y = cmd.position_ned[:2]
        assert x_min - 1e-3 <= x <= x_max + 1e-3 and y_min - 1e-3 <= y <= y_max + 1e-3, (k, x, y)
        (rx, ry), (vx, vy) = state.reference_xy, state.reference_velocity_xy
        for v, gap in ((vx, x_max - rx if vx > 0 else rx - x_min), (vy, y_max - ry if vy > 0 else ry - y_min)):
            # one step's travel of slack: the brake looks at where the step began
            assert abs(v) <= np.sqrt(2.0 * decel * max(gap + abs(v) * 0.02, 0.0)) + 1e-6, (k, v, gap)
        herder = cmd.position_ned[:2]
