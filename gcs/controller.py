# Over 600 lines: the herding law, its approach and transit, and the small pure steps they are made of.
r"""The herding controller: where the herder must fly so that its downwash pushes the target along the plan.

The derivation (the push model and the table it was measured from, the law step by step, the approach,
tuning notes) is ``docs/controller.md``; the physics under it is ``docs/herding-physics.md``.

Contract of :class:`HerdingController`:

* Built from the plan's :class:`planning.trajectory.Trajectory`, the herding height ``flight_height_m``
  (m above the floor) and :class:`ControllerGains` (defaults tuned on the model-level simulator).
* :meth:`~HerdingController.update` is one control tick at herding time ``t_s`` (s, 0 = start of the
  trajectory). Inputs: the previous :class:`ControllerState` (``initial_state()`` on the first tick),
  the observed target position and velocity, the herder's position, and the untargeted sheets'
  positions. Output: the next state and a :class:`HerderCommand` (position setpoint at the herding
  height, velocity feed-forward, and the law's intermediate quantities for the log: desired target
  point, standoff, reach estimate and push gain, along- and cross-track errors, ``stuck``).
* Before herding starts, :meth:`~HerdingController.approach_setpoint` gives an
  :class:`ApproachCommand` (reposition to the waiting point, then creep in), and
  :meth:`~HerdingController.ready_to_herd` says when the clock may start.
* Units and frame: NED metres and m/s (x north, y east, z down); positions and velocities may be
  given in 2-D or 3-D (the horizontal part is used); setpoints are at ``z = -flight_height_m``.
* Pure: no I/O, no clock (time comes in as ``t_s``), no randomness; all memory is in the immutable
  :class:`ControllerState`, so the same inputs give the same outputs. Only observations (positions,
  velocities) go in, no sheet parameters.
"""
from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from gcs.keep_out import (
    Disks,
    brake_inside_xy,
    brake_towards_xy,
    filter_setpoint_xy,
    nearest_outside,
    nearest_outside_xy,
)
from planning.errors import PlanningError
from planning.route import Bounds, Disk, route
from planning.trajectory import Trajectory

XY = tuple[float, float]


@dataclass(frozen=True)
class ControllerGains:
    """Every gain of the law (``docs/controller.md``); defaults tuned on the model-level simulator."""

    # push model s(r) = k (R - r), nominal sheet at h = 1 m
    push_slope_1_s: float = 3.3  # k
    push_reach_m: float = 0.705  # R: initial reach estimate
    push_gain_reference_standoff_m: float = 0.55  # r_ref of the reported push gain
    # what the target should do
    k_along_1_s: float = 2.3  # along-track speed per metre of lag (0.7 k: the herder follows 30 % of the jitter)
    k_cross_1_s: float = 0.25  # lateral speed per metre off the path (higher gains amplify the herder's jitter)
    min_push_speed_m_s: float = 0.2  # floor of the lateral law's denominator
    max_push_angle_rad: float = 0.8  # largest push angle from the path tangent
    max_target_speed_m_s: float = 1.0  # cap of u_a (a lagging target is not rushed beyond this)
    preview_s: float = 0.2  # the push frame looks this far ahead along the path
    speed_lead_s: float = 0.4  # the standoff is set for the plan's speed this far ahead (the sheet's lag)
    # standoff
    min_standoff_m: float = 0.44  # inside ~0.4 m the jet pins the sheet; weak sheets slide fastest here
    max_standoff_m: float = 0.90  # beyond a nominal sheet's sliding reach: the herder waits for the plan
    breakaway_standoff_m: float = 0.48  # largest push margin over static friction
    pinned_standoff_m: float = 0.42  # a resting, lagging target closer than this is pinned: back off
    start_closing_speed_m_s: float = 0.5  # until the target first slides: no rushing in (overshoot, jet tilt)
    # reach estimate
    reach_adapt_rate_1_s: float = 0.5  # gamma: 1 / time constant of the estimate (faster chases turbulence)
    sheet_lag_s: float = 0.4  # the sheet's speed lags the standoff by about this
    min_push_reach_m: float = 0.50  # bounds of the estimate
    max_push_reach_m: float = 1.10
    rest_speed_m_s: float = 0.02  # slower than this (filtered) counts as at rest
    velocity_filter_s: float = 0.05  # lag on the observed target velocity for the rest test (mocap noise)
    # herder reference and vehicle
    reference_omega_rad_s: float = 4.0  # w: bandwidth of the herder reference (higher: the jet twitches)
    reference_damping: float = 1.0  # zeta: critically damped, no overshoot towards the target
    max_herder_acc_m_s2: float = 2.0  # also bounds the jet's tilt offset to 0.2 m
    max_herder_speed_m_s: float = 2.0  # PX4 MPC_XY_VEL_MAX
    feedforward_filter_s: float = 0.4  # lag on hd* (h* jumps when limits switch)
    vehicle_velocity_gain_1_s: float = 1.8  # K_v: PX4 MPC_XY_VEL_P_ACC
    vehicle_position_gain_1_s: float = 0.95  # PX4 MPC_XY_P (sets the creep's setpoint lead)
    # guards
    keep_out_m: float = 0.80  # no herder setpoint closer than this to a sheet (without a site's radius)
    keep_out_tracking_m: float = 0.05  # a site's keep-out: its disturbance radius plus this (hover jitter)
    keep_out_margin_m: float = 0.10  # the wanted herder position keeps this much more
    keep_out_brake_m_s2: float = 0.8  # the reference approaches a keep-out rim no faster than it can stop
    retreat_speed_m_s: float = 0.25  # the herder's speed standing off beyond reach once the target has arrived
    arrived_m: float = 0.02  # along-track lag below which a target at the end of the path has arrived
    stuck_s: float = 4.0  # no progress for this long: stuck
    progress_m: float = 0.05  # what counts as progress
    # approach
    approach_far_m: float = 0.85  # waiting point: beyond a nominal sheet's reach even in gusts
    approach_near_m: float = 0.50  # the creep ends here at the latest
    approach_speed_m_s: float = 0.8  # along the route to the waiting point
    approach_acc_m_s2: float = 0.5  # braking into the waiting point
    route_margin_m: float = 0.10  # the route keeps this beyond keep_out_m (the vehicle lags its setpoint)
    route_leash_m: float = 0.5  # the route setpoint runs at most this far ahead of the herder
    route_replan_m: float = 0.5  # a herder this far off its route gets a new one
    creep_speed_m_s: float = 0.1  # slow enough that the target starts to slide at its own break-free distance
    start_move_m: float = 0.01  # the target moved this far from the plan's start: herding starts
    ready_tolerance_m: float = 0.05  # settled at the end of the creep: within this ...
    ready_speed_m_s: float = 0.05  # ... and slower than this


# The states and commands are named tuples: immutable, and built at every control tick (a frozen dataclass
# costs about five times as much to build). Vectors inside the states are (x, y) tuples of floats.


class ControllerState(NamedTuple):
    """Everything the controller remembers between ticks (immutable; ``update`` returns the next one)."""

    push_reach_m: float
    path_s_m: float | None = None  # arc length of the target's last projection on the path
    velocity_xy: XY | None = None  # filtered target velocity
    lagged_standoff_m: float | None = None  # r_bar
    sliding_s: float = 0.0  # how long the target has been sliding
    reference_xy: XY | None = None  # h_r
    reference_velocity_xy: XY = (0.0, 0.0)  # v_r
    desired_herder_xy: XY | None = None  # h* of the last tick
    desired_herder_velocity_xy: XY = (0.0, 0.0)  # hd*
    progress_xy: XY | None = None  # where the target was when it last made progress ...
    progress_time_s: float = 0.0  # ... and when
    started: bool = False  # the target has slid since herding began
    stuck: bool = False
    time_s: float | None = None


class RouteState(NamedTuple):
    """A flight along a route around the sheets (the approach, the flight to the landing spot)."""

    route_xy: tuple[XY, ...] | None = None  # waypoints, from where the herder was to the goal
    route_s_m: tuple[float, ...] | None = None  # arc length at each waypoint
    progress_s_m: float = 0.0  # where the setpoint is along the route
    goal_xy: XY | None = None  # the goal the route was planned to
    time_s: float | None = None
    speed_m_s: float = 0.0  # the setpoint's speed along the route at the last tick (kept across re-plans)


class ApproachState(NamedTuple):
    """What the approach remembers between ticks: its route to the waiting point, and whether it creeps."""

    route: RouteState = RouteState()
    creeping: bool = False  # the creep has begun: it does not go back to the route
    time_s: float | None = None


class HerderCommand(NamedTuple):
    """One herder setpoint (NED) and why: the quantities a lab wants to log."""

    position_ned: np.ndarray  # (3,) setpoint h_r at the herding height
    velocity_ned: np.ndarray  # (3,) feed-forward
    desired_target_xy: np.ndarray  # p_d(t)
    desired_herder_xy: np.ndarray  # h* before smoothing
    target_speed_cmd_m_s: float  # max(u_a, 0)
    standoff_m: float  # r*
    push_reach_m: float  # R^
    push_gain: float  # (R^ - r_ref) / (R - r_ref)
    along_error_m: float  # e_a
    cross_error_m: float  # y
    stuck: bool


class ApproachCommand(NamedTuple):
    """A herder setpoint during the approach; ``phase`` is "reposition" or "creep"."""

    position_ned: np.ndarray
    velocity_ned: np.ndarray
    phase: str


# -- small pure pieces of the law (plain floats: they run at the control rate) ------------------


def lowpass(previous, value, dt_s: float, tau_s: float):
    """First-order lag of ``value`` (exact for a constant input over ``dt_s``); None starts at ``value``."""
    if previous is None or tau_s <= 0.0:
        return value
    return previous + (1.0 - math.exp(-dt_s / tau_s)) * (value - previous)


def lowpass_xy(previous: XY | None, value: XY, dt_s: float, tau_s: float) -> XY:
    """:func:`lowpass` of an (x, y) pair."""
    if previous is None or tau_s <= 0.0:
        return value
    a = 1.0 - math.exp(-dt_s / tau_s)
    return previous[0] + a * (value[0] - previous[0]), previous[1] + a * (value[1] - previous[1])


def push_direction(tangent, along_speed_m_s: float, cross_speed_m_s: float, gains: ControllerGains) -> XY:
    """Step 3: unit direction the target must be pushed in (the herder stands behind it, along ``-d``)."""
    tx, ty = tangent
    sin_phi = cross_speed_m_s / max(along_speed_m_s, gains.min_push_speed_m_s)
    limit = math.sin(gains.max_push_angle_rad)
    sin_phi = min(max(sin_phi, -limit), limit)
    cos_phi = math.sqrt(1.0 - sin_phi * sin_phi)
    return cos_phi * tx + sin_phi * -ty, cos_phi * ty + sin_phi * tx  # cos t + sin n, n = (-t_y, t_x)


def standoff_for_speed(speed_m_s: float, reach_m: float, gains: ControllerGains) -> float:
    """Step 4: distance behind the target at which it slides at ``speed_m_s`` (push model inverted, clipped)."""
    r = reach_m - max(speed_m_s, 0.0) / gains.push_slope_1_s
    return min(max(r, gains.min_standoff_m), gains.max_standoff_m)


def keep_clear(point_xy, obstacles_xy, radius_m: float) -> np.ndarray:
    """The nearest point to ``point_xy`` outside every obstacle's ``radius_m`` disk (:mod:`gcs.keep_out`)."""
    return nearest_outside(point_xy, obstacles_xy, radius_m)


def reach_update(reach_m: float, lagged_standoff_m: float, push_speed_m_s: float, dt_s: float,
                 gains: ControllerGains) -> float:
    """Step 6: one step of the reach estimate towards ``r_bar + v_p / k`` (the caller checks the gating)."""
    observed = lagged_standoff_m + push_speed_m_s / gains.push_slope_1_s
    reach = reach_m + gains.reach_adapt_rate_1_s * dt_s * (observed - reach_m)
    return min(max(reach, gains.min_push_reach_m), gains.max_push_reach_m)


def reference_step(position_xy: XY, velocity_xy: XY, goal_xy: XY, goal_velocity_xy: XY, dt_s: float,
                   gains: ControllerGains) -> tuple[XY, XY, XY]:
    """Step 7: advance the herder reference; returns (position, velocity, acceleration)."""
    w, z = gains.reference_omega_rad_s, gains.reference_damping
    (px, py), (vx, vy) = position_xy, velocity_xy
    ax = w * w * (goal_xy[0] - px) + 2.0 * z * w * (goal_velocity_xy[0] - vx)
    ay = w * w * (goal_xy[1] - py) + 2.0 * z * w * (goal_velocity_xy[1] - vy)
    ax, ay = _clip_norm(ax, ay, gains.max_herder_acc_m_s2)
    vx, vy = _clip_norm(vx + ax * dt_s, vy + ay * dt_s, gains.max_herder_speed_m_s)
    return (px + vx * dt_s, py + vy * dt_s), (vx, vy), (ax, ay)


def limit_closing(velocity_xy: XY, acc_xy: XY, to_target_xy: XY, limit_m_s: float) -> tuple[XY, XY]:
    """Cap the velocity component towards the target at ``limit_m_s`` (and drop acceleration towards it then)."""
    d = math.hypot(*to_target_xy)
    if d < 1e-9:
        return velocity_xy, acc_xy
    ux, uy = to_target_xy[0] / d, to_target_xy[1] / d
    (vx, vy), (ax, ay) = velocity_xy, acc_xy
    closing = vx * ux + vy * uy
    if closing > limit_m_s:
        vx, vy = vx - (closing - limit_m_s) * ux, vy - (closing - limit_m_s) * uy
        toward = ax * ux + ay * uy
        if toward > 0.0:
            ax, ay = ax - toward * ux, ay - toward * uy
    return (vx, vy), (ax, ay)


def _redo_step(start_xy: XY, velocity_xy: XY, acc_xy: XY, new_velocity_xy: XY, dt_s: float) -> tuple[XY, XY, XY]:
    """The reference step from ``start_xy`` redone at ``new_velocity_xy``: (position, velocity, acceleration),
    the acceleration including the change from ``velocity_xy`` (the feed-forward sees it)."""
    step = max(dt_s, 1e-9)
    acc = (acc_xy[0] + (new_velocity_xy[0] - velocity_xy[0]) / step,
           acc_xy[1] + (new_velocity_xy[1] - velocity_xy[1]) / step)
    position = start_xy[0] + new_velocity_xy[0] * dt_s, start_xy[1] + new_velocity_xy[1] * dt_s
    return position, new_velocity_xy, acc


def _clip_norm(x: float, y: float, limit: float) -> XY:
    n = math.hypot(x, y)
    return (x * (limit / n), y * (limit / n)) if n > limit else (x, y)


def _xy(v) -> XY:
    """The horizontal part of a 2-D or 3-D position or velocity (array, tuple or list) as two floats."""
    if isinstance(v, np.ndarray):
        a = v.tolist()
        return a[0], a[1]
    return float(v[0]), float(v[1])


def _centres(obstacles_xy) -> list[XY]:
    """The sheets' (x, y) from a sequence of positions or a (k, 2) array."""
    if isinstance(obstacles_xy, np.ndarray):
        return [(x, y) for x, y in obstacles_xy.reshape(-1, 2).tolist()]
    return [_xy(o) for o in obstacles_xy]


def _disks(centres: list[XY], radius_m: float) -> Disks:
    return [(x, y, radius_m) for x, y in centres]


class HerdingController:
    """Herds one target along ``trajectory``; the control law is ``docs/controller.md``."""

    def __init__(self, trajectory: Trajectory, *, flight_height_m: float, gains: ControllerGains | None = None,
                 route_bounds: Bounds | None = None, disturbance_radius_m: float | None = None):
        """``disturbance_radius_m``: the site's (its scenario's herder.disturbance_radius_m); the keep-out
        around every untargeted sheet is then that plus ``keep_out_tracking_m``, else ``keep_out_m``."""
        self.trajectory = trajectory
        self.flight_height_m = flight_height_m
        self.gains = gains or ControllerGains()
        self.keep_out_m = (self.gains.keep_out_m if disturbance_radius_m is None
                           else disturbance_radius_m + self.gains.keep_out_tracking_m)
        self._path = np.asarray(trajectory.curve_points(), dtype=float)
        self._path_s = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(self._path, axis=0).T))))
        tangent = np.gradient(self._path, axis=0)
        self._path_tangent = tangent / np.maximum(np.hypot(*tangent.T)[:, None], 1e-12)
        # The same tables for the control tick: contiguous coordinates for the projection's window, lists
        # for single lookups.
        self._path_x = np.ascontiguousarray(self._path[:, 0])
        self._path_y = np.ascontiguousarray(self._path[:, 1])
        self._path_s_list: list[float] = self._path_s.tolist()
        self._path_xy_list: list[XY] = [(x, y) for x, y in self._path.tolist()]
        self._path_tangent_list: list[XY] = [(x, y) for x, y in self._path_tangent.tolist()]
        self._start_tangent = trajectory.state(0.0).tangent[0].copy()
        self._behind: XY = (-float(self._start_tangent[0]), -float(self._start_tangent[1]))
        self._goal: XY = _xy(trajectory.goal_m)
        self._start: XY = _xy(trajectory.start_m)
        if route_bounds is None:  # the plan's neighbourhood: the mission passes the flight volume's floor plan
            lo, hi = self._path.min(axis=0) - 3.0, self._path.max(axis=0) + 3.0
            route_bounds = Bounds(float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
        self.route_bounds = route_bounds

    def initial_state(self) -> ControllerState:
        return ControllerState(push_reach_m=self.gains.push_reach_m)

    # -- approach -------------------------------------------------------------------

    def approach_point(self, target_xy, standoff_m: float | None = None) -> np.ndarray:
        """The point ``standoff_m`` (default: the waiting distance ``approach_far_m``) behind the target
        along the path's first tangent."""
        return np.array(self._behind_target(_xy(target_xy), standoff_m))

    def _behind_target(self, target: XY, standoff_m: float | None = None) -> XY:
        d = self.gains.approach_far_m if standoff_m is None else standoff_m
        return target[0] + d * self._behind[0], target[1] + d * self._behind[1]

    def initial_approach_state(self) -> ApproachState:
        return ApproachState()

    def initial_route_state(self) -> RouteState:
        return RouteState()

    def stop_point(self, herder_xy, herder_velocity_xy) -> np.ndarray:
        """Where the vehicle comes to rest if its setpoint stays where it is now: PX4's position loop
        (``MPC_XY_P``, ``vehicle_position_gain_1_s``) closes a velocity v over v / Kp."""
        return (np.asarray(herder_xy, dtype=float)[:2]
                + np.asarray(herder_velocity_xy, dtype=float)[:2] / self.gains.vehicle_position_gain_1_s)

    @property
    def route_clearance_m(self) -> float:
        """How far the routes keep the herder from a sheet: the keep-out plus ``route_margin_m``."""
        return self.keep_out_m + self.gains.route_margin_m

    def sheet_disk(self, sheet_xy, name: str = "") -> Disk:
        """A sheet's keep-out disk as the routes keep it (:attr:`route_clearance_m`)."""
        return Disk(float(sheet_xy[0]), float(sheet_xy[1]), self.route_clearance_m, name)

    def _command(self, x: float, y: float, vx: float, vy: float, phase: str) -> ApproachCommand:
        return ApproachCommand(np.array([x, y, -self.flight_height_m]), np.array([vx, vy, 0.0]), phase)

    def approach(self, state: ApproachState, t_s: float, herder_xy, target_xy,
                 obstacles_xy=()) -> tuple[ApproachState, ApproachCommand]:
        """One approach tick: along a route that keeps out of every sheet to the waiting point, then a creep
        along the approach line towards ``approach_near_m`` (docs/controller.md, "Approach").

        The route (:meth:`transit`) keeps the keep-out plus ``route_margin_m`` from every untargeted sheet
        and ``approach_far_m`` from the target, so the target is not blown before the creep.
        """
        g = self.gains
        h, p = _xy(herder_xy), _xy(target_xy)
        centres = _centres(obstacles_xy)
        bx, by = self._behind
        rx, ry = h[0] - p[0], h[1] - p[1]
        along = rx * bx + ry * by
        lateral = math.hypot(rx - along * bx, ry - along * by)
        on_line = (lateral <= 2.0 * g.ready_tolerance_m and g.approach_near_m - g.ready_tolerance_m
                   <= along <= g.approach_far_m + g.ready_tolerance_m)
        if on_line or state.creeping:
            # Creep: the setpoint leads by creep / K_p so that PX4's position loop moves at the creep speed.
            d = max(g.approach_near_m, along - g.creep_speed_m_s / g.vehicle_position_gain_1_s)
            wx, wy = self._behind_target(p, d)
            speed = g.creep_speed_m_s if along > g.approach_near_m + 0.01 else 0.0
            x, y, vx, vy = filter_setpoint_xy(wx, wy, -bx * speed, -by * speed, _disks(centres, self.keep_out_m))
            return ApproachState(state.route, True, t_s), self._command(x, y, vx, vy, "creep")
        waiting = nearest_outside_xy(*self._behind_target(p), _disks(centres, self.keep_out_m))
        target_disk = Disk(p[0], p[1], g.approach_far_m - 0.02, "the target")
        route_state, command = self.transit(state.route, t_s, h, waiting, centres, [target_disk])
        return (ApproachState(route_state, state.creeping, t_s),
                ApproachCommand(command.position_ned, command.velocity_ned, "reposition"))

    def transit(self, state: RouteState, t_s: float, herder_xy, goal_xy, obstacles_xy=(),
                extra_disks: Sequence[Disk] = ()) -> tuple[RouteState, ApproachCommand]:
        """One tick of a flight at the herding height to ``goal_xy`` along a route around every sheet.

        The route (:func:`planning.route.route`) keeps the keep-out plus ``route_margin_m`` from every
        untargeted sheet (and out of ``extra_disks``); it is planned on the first tick and again when the
        goal moves or the herder strays from it. The setpoint runs along the route at ``approach_speed_m_s``
        (braking to stop at the goal) on a leash of ``route_leash_m`` ahead of the herder, with the route's
        direction as velocity feed-forward; the keep-out filter holds it out of every sheet's disk.
        ``phase`` of the command is ``"arrived"`` once the setpoint has reached the goal.
        """
        g = self.gains
        h, goal = _xy(herder_xy), _xy(goal_xy)
        centres = _centres(obstacles_xy)
        dt = 0.0 if state.time_s is None else max(0.0, t_s - state.time_s)
        route_xy, route_s, progress = state.route_xy, state.route_s_m, state.progress_s_m
        stale = (route_xy is None or route_s is None or state.goal_xy is None
                 or math.hypot(goal[0] - state.goal_xy[0], goal[1] - state.goal_xy[1]) > 0.1
                 or _distance_to_polyline(h, route_xy) > g.route_replan_m)
        if stale:
            disks = [self.sheet_disk(o, f"sheet {k}") for k, o in enumerate(centres)] + list(extra_disks)
            try:
                vertices = route(h, goal, disks, self.route_bounds)
            except PlanningError:
                # No route that keeps every margin (the plan should have refused this layout): the straight
                # line; the keep-out filter still holds every setpoint out of the sheets' disks.
                vertices = np.array([h, goal])
            s = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(vertices, axis=0).T))))
            route_xy = tuple((x, y) for x, y in vertices.tolist())
            route_s = tuple(s.tolist())
            progress = 0.0
        assert route_xy is not None and route_s is not None
        here_s = _project_on_polyline(h, route_xy, route_s)
        length = route_s[-1]
        # Brake to stop at the goal, v <= sqrt(2 a (L - s)), and into every bend: the vehicle lags its setpoint,
        # and a route turned at full speed round a keep-out disk overshot its corner 0.25 m towards a sheet.
        # It speeds up no faster than it brakes, and the feed-forward carries the change of speed (acceleration
        # over K_v, as the herding law's does): without it the vehicle, braking late, overshot the waiting
        # point 0.3 m towards a sheet.
        speed = min(g.approach_speed_m_s, math.sqrt(2.0 * g.approach_acc_m_s2 * max(length - progress, 0.0)),
                    _bend_speed_limit(route_xy, route_s, progress, g.approach_speed_m_s, g.approach_acc_m_s2),
                    state.speed_m_s + g.approach_acc_m_s2 * dt)
        progress = min(progress + speed * dt, here_s + g.route_leash_m, length)
        (px, py), (tx, ty) = _polyline_at(route_xy, route_s, progress)
        along_acc = (speed - state.speed_m_s) / dt if dt > 0.0 else 0.0
        feedforward = max(speed + along_acc / g.vehicle_velocity_gain_1_s, 0.0)
        x, y, vx, vy = filter_setpoint_xy(px, py, tx * feedforward, ty * feedforward, _disks(centres, self.keep_out_m))
        new_state = RouteState(route_xy, route_s, progress, goal, t_s, speed)
        return new_state, self._command(x, y, vx, vy, "arrived" if progress >= length - 1e-9 else "transit")

    def approach_setpoint(self, herder_xy, target_xy, obstacles_xy=()) -> ApproachCommand:
        """A stateless approach step (a fresh route each call): for tests and one-off use; missions use
        :meth:`approach`, which keeps the route."""
        return self.approach(self.initial_approach_state(), 0.0, herder_xy, target_xy, obstacles_xy)[1]

    def ready_to_herd(self, herder_xy, herder_velocity_xy, target_xy) -> bool:
        """Herding may start: settled at the end of the creep, or the target has started to slide."""
        g = self.gains
        (hx, hy), p = _xy(herder_xy), _xy(target_xy)
        nx, ny = self._behind_target(p, g.approach_near_m)
        settled = (math.hypot(hx - nx, hy - ny) <= g.ready_tolerance_m
                   and math.hypot(*_xy(herder_velocity_xy)) <= g.ready_speed_m_s)
        moved = math.hypot(p[0] - self._start[0], p[1] - self._start[1]) > g.start_move_m
        return settled or moved

    # -- path geometry --------------------------------------------------------------

    def project(self, point_xy, s_hint_m: float | None = None) -> tuple[float, np.ndarray, np.ndarray]:
        """(arc length, path point, unit tangent) of the path point closest to ``point_xy``: within
        -0.5 m .. +1.5 m of arc length around ``s_hint_m`` (the last projection), anywhere if None."""
        k = self._nearest_index(_xy(point_xy), s_hint_m)
        return self._path_s_list[k], self._path[k], self._path_tangent[k]

    def _nearest_index(self, point: XY, s_hint_m: float | None) -> int:
        """Index of the table point nearest ``point`` in the window of :meth:`project` (the first of ties)."""
        if s_hint_m is None:
            lo, hi = 0, len(self._path_s_list)
        else:
            lo = bisect.bisect_left(self._path_s_list, s_hint_m - 0.5)
            hi = bisect.bisect_left(self._path_s_list, s_hint_m + 1.5) + 1
        dx = self._path_x[lo:hi] - point[0]
        dy = self._path_y[lo:hi] - point[1]
        np.multiply(dx, dx, out=dx)
        np.multiply(dy, dy, out=dy)
        np.add(dx, dy, out=dx)  # squared distances, as (window - point) ** 2 summed over x and y
        return lo + int(dx.argmin())

    def _plan_speed(self, t_s: float) -> float:
        """The desired point's speed at herding time ``t_s`` (0 after the end)."""
        return self.trajectory.time_law.at(t_s)[1]

    def tangent_at(self, s_m: float) -> np.ndarray:
        return np.array(self._tangent_at(s_m))

    def _tangent_at(self, s_m: float) -> XY:
        k = min(bisect.bisect_left(self._path_s_list, s_m), len(self._path_s_list) - 1)
        return self._path_tangent_list[k]

    # -- herding --------------------------------------------------------------------

    def update(self, state: ControllerState, t_s: float, target_xy, target_velocity_xy, herder_xy,
               obstacles_xy=()) -> tuple[ControllerState, HerderCommand]:
        """One control tick at herding time ``t_s`` (0 = start of the trajectory): the steps of docs/controller.md."""
        g = self.gains
        p, v, herder = _xy(target_xy), _xy(target_velocity_xy), _xy(herder_xy)
        centres = _centres(obstacles_xy)
        keep_out = _disks(centres, self.keep_out_m)
        dt = 0.0 if state.time_s is None else max(0.0, t_s - state.time_s)
        s_d, v_plan, _ = self.trajectory.time_law.at(t_s)  # the desired point's arc length and speed
        p_d = self.trajectory.point_at_s(s_d)

        # 1. path frame
        k = self._nearest_index(p, state.path_s_m)
        s_p = self._path_s_list[k]
        (fx, fy), foot_tangent = self._path_xy_list[k], self._path_tangent_list[k]
        e_along = s_d - s_p
        y = (p[0] - fx) * -foot_tangent[1] + (p[1] - fy) * foot_tangent[0]  # (p - c(s_p)) . N(s_p)
        tangent = self._tangent_at(s_p + g.preview_s * v_plan) if g.preview_s > 0 else foot_tangent

        # 2.-3. what the target should do, hence where to push from
        # The sheet answers a change of standoff only after its lag: the speed it is pushed for is the plan's
        # speed that much ahead (it backs off in time for a slowing plan, and for the end of the path).
        v_lead = v_plan if g.speed_lead_s <= 0.0 else self._plan_speed(t_s + g.speed_lead_s)
        u_along = min(v_lead + g.k_along_1_s * e_along, g.max_target_speed_m_s)
        dx, dy = push_direction(tangent, u_along, -g.k_cross_1_s * y, g)

        # 6. reach estimate (before the standoff, which uses it)
        v_f = lowpass_xy(state.velocity_xy, v, dt, g.velocity_filter_s)
        sliding = math.hypot(*v_f) > g.rest_speed_m_s
        sliding_s = state.sliding_s + dt if sliding else 0.0
        rel_x, rel_y = p[0] - herder[0], p[1] - herder[1]
        r_meas = math.hypot(rel_x, rel_y)
        r_bar = lowpass(state.lagged_standoff_m, r_meas, dt, g.sheet_lag_s)
        reach = state.push_reach_m
        if (g.reach_adapt_rate_1_s > 0.0 and sliding_s > g.sheet_lag_s and r_meas > 1e-6
                and g.min_standoff_m - 0.02 <= r_bar <= reach + 0.05):
            reach = reach_update(reach, r_bar, (v[0] * rel_x + v[1] * rel_y) / r_meas, dt, g)

        # 4. standoff
        standoff = standoff_for_speed(u_along, reach, g)
        started = state.started or sliding
        if not sliding and e_along > 0.0 and (r_meas < g.pinned_standoff_m or not started):
            standoff = max(standoff, g.breakaway_standoff_m)
        goal = self._goal
        arrived = (v_plan == 0.0 and t_s > 0.0 and e_along <= g.arrived_m
                   and math.hypot(p[0] - goal[0], p[1] - goal[1]) <= self.trajectory.goal_tolerance_m)
        if arrived:
            # The desired point rests at the goal and the target has arrived there (inside the tolerance,
            # at or past the path's end): stand off beyond any sheet's reach, so it comes to rest instead
            # of being pushed on past the goal.
            standoff = g.max_standoff_m

        # 5. wanted herder position, 7. smooth reference and feed-forward
        wanted = nearest_outside_xy(p[0] - standoff * dx, p[1] - standoff * dy,
                                    _disks(centres, self.keep_out_m + g.keep_out_margin_m))
        previous_wanted = state.desired_herder_xy
        if previous_wanted is None or dt <= 0.0:
            wanted_velocity = state.desired_herder_velocity_xy
        else:
            wanted_velocity = lowpass_xy(state.desired_herder_velocity_xy,
                                         ((wanted[0] - previous_wanted[0]) / dt, (wanted[1] - previous_wanted[1]) / dt),
                                         dt, g.feedforward_filter_s)
        if state.reference_xy is None:  # start at the herder, at rest: it decelerates from the creep
            ref_p, ref_v = herder, (0.0, 0.0)
        else:
            ref_p, ref_v = state.reference_xy, state.reference_velocity_xy
        previous_ref_p = ref_p
        ref_p, ref_v, acc = reference_step(ref_p, ref_v, wanted, wanted_velocity, dt, g)
        if not started:
            ref_v, acc = limit_closing(ref_v, acc, (p[0] - ref_p[0], p[1] - ref_p[1]), g.start_closing_speed_m_s)
        speed = math.hypot(*ref_v)
        if arrived and speed > g.retreat_speed_m_s:
            # The retreat is slow: the herder lands next, and a vehicle stood off at 0.6 m/s overshot 0.2 m
            # towards a sheet when the landing flight took over.
            slowed = ref_v[0] * (g.retreat_speed_m_s / speed), ref_v[1] * (g.retreat_speed_m_s / speed)
            ref_p, ref_v, acc = _redo_step(previous_ref_p, ref_v, acc, slowed, dt)
        # The keep-out is a hard constraint on the reference itself (what the vehicle is sent), not only
        # on the point the law would like: the reference brakes before a disk, so the vehicle that lags
        # it does not overshoot in, and is projected out of any disk as the last word.
        braked = brake_towards_xy(*previous_ref_p, *ref_v, keep_out, g.keep_out_brake_m_s2)
        b = self.route_bounds  # and before the flight volume's walls, where the geofence would stop it short
        braked = brake_inside_xy(*previous_ref_p, *braked, b.x_min_m, b.y_min_m, b.x_max_m, b.y_max_m,
                                 g.keep_out_brake_m_s2)
        if braked != ref_v:
            ref_p, ref_v, acc = _redo_step(previous_ref_p, ref_v, acc, braked, dt)
        x, y_ref, vx, vy = filter_setpoint_xy(*ref_p, *ref_v, keep_out)
        ref_p, ref_v = (x, y_ref), (vx, vy)
        kv = g.vehicle_velocity_gain_1_s
        ffx, ffy = _clip_norm(vx + acc[0] / kv, vy + acc[1] / kv, g.max_herder_speed_m_s)
        _, _, ffx, ffy = filter_setpoint_xy(x, y_ref, ffx, ffy, keep_out)

        # 8. progress watchdog
        if state.progress_xy is None or math.hypot(p[0] - state.progress_xy[0],
                                                   p[1] - state.progress_xy[1]) > g.progress_m:
            progress_xy, progress_time = p, t_s
        else:
            progress_xy, progress_time = state.progress_xy, state.progress_time_s
        outside_goal = math.hypot(p[0] - self._goal[0], p[1] - self._goal[1]) > self.trajectory.goal_tolerance_m
        stuck = state.stuck or (outside_goal and t_s - progress_time >= g.stuck_s)

        new_state = ControllerState(
            push_reach_m=reach, path_s_m=s_p, velocity_xy=v_f, lagged_standoff_m=r_bar, sliding_s=sliding_s,
            reference_xy=ref_p, reference_velocity_xy=ref_v, desired_herder_xy=wanted,
            desired_herder_velocity_xy=wanted_velocity, progress_xy=progress_xy, progress_time_s=progress_time,
            started=started, stuck=stuck, time_s=t_s)
        r_ref = g.push_gain_reference_standoff_m
        command = HerderCommand(
            position_ned=np.array([x, y_ref, -self.flight_height_m]), velocity_ned=np.array([ffx, ffy, 0.0]),
            desired_target_xy=np.array(p_d), desired_herder_xy=np.array(wanted),
            target_speed_cmd_m_s=max(u_along, 0.0), standoff_m=standoff, push_reach_m=reach,
            push_gain=max(reach - r_ref, 0.0) / max(g.push_reach_m - r_ref, 1e-9),
            along_error_m=e_along, cross_error_m=y, stuck=stuck)
        return new_state, command


# -- routes as polylines of (x, y) tuples (a few vertices: plain loops) ------------------------


def _segment_foot(point: XY, a: XY, b: XY) -> tuple[float, float, float]:
    """(u, |ab|^2, squared distance) of the point ``a + u (b - a)`` of the segment nearest ``point``."""
    abx, aby = b[0] - a[0], b[1] - a[1]
    n2 = max(abx * abx + aby * aby, 1e-18)
    u = min(max(((point[0] - a[0]) * abx + (point[1] - a[1]) * aby) / n2, 0.0), 1.0)
    fx, fy = a[0] + u * abx - point[0], a[1] + u * aby - point[1]
    return u, n2, fx * fx + fy * fy


def _project_on_polyline(point: XY, vertices: Sequence[XY], s_m: Sequence[float]) -> float:
    """Arc length of the point of the polyline nearest to ``point``."""
    best_k, best_u, best_n2, best_d2 = 0, 0.0, 1e-18, math.inf
    for k in range(len(vertices) - 1):
        u, n2, d2 = _segment_foot(point, vertices[k], vertices[k + 1])
        if d2 < best_d2:
            best_k, best_u, best_n2, best_d2 = k, u, n2, d2
    return s_m[best_k] + best_u * math.sqrt(best_n2)


def _distance_to_polyline(point: XY, vertices: Sequence[XY]) -> float:
    if len(vertices) == 1:
        return math.hypot(point[0] - vertices[0][0], point[1] - vertices[0][1])
    return math.sqrt(min(_segment_foot(point, vertices[k], vertices[k + 1])[2] for k in range(len(vertices) - 1)))


BEND_MIN_SPEED_M_S = 0.15  # the slowest a route's bend is taken (a right angle or sharper)


def _bend_speed_limit(vertices: Sequence[XY], s_m: Sequence[float], at_s_m: float, speed_m_s: float,
                      acc_m_s2: float) -> float:
    """The fastest the setpoint may run at ``at_s_m`` and still brake into each bend ahead to
    ``speed_m_s cos(turn)`` (at least :data:`BEND_MIN_SPEED_M_S`): sqrt(v_bend^2 + 2 a d)."""
    limit = speed_m_s
    for k in range(1, len(vertices) - 1):
        ahead = s_m[k] - at_s_m
        if ahead < 0.0:
            continue
        (ax, ay), (bx, by), (cx, cy) = vertices[k - 1], vertices[k], vertices[k + 1]
        n1, n2 = math.hypot(bx - ax, by - ay), math.hypot(cx - bx, cy - by)
        if n1 <= 0.0 or n2 <= 0.0:
            continue
        cos_turn = ((bx - ax) * (cx - bx) + (by - ay) * (cy - by)) / (n1 * n2)
        bend = max(speed_m_s * cos_turn, BEND_MIN_SPEED_M_S)
        limit = min(limit, math.sqrt(bend * bend + 2.0 * acc_m_s2 * ahead))
    return limit


def _polyline_at(vertices: Sequence[XY], s_m: Sequence[float], at_s_m: float) -> tuple[XY, XY]:
    """(point, unit tangent) at arc length ``at_s_m`` (clamped to the ends)."""
    if len(vertices) < 2 or s_m[-1] <= 0.0:
        return vertices[-1], (0.0, 0.0)
    k = min(max(bisect.bisect_right(s_m, at_s_m) - 1, 0), len(vertices) - 2)
    (ax, ay), (bx, by) = vertices[k], vertices[k + 1]
    n = math.hypot(bx - ax, by - ay)
    tx, ty = ((bx - ax) / n, (by - ay) / n) if n > 0 else (0.0, 0.0)
    along = min(max(at_s_m - s_m[k], 0.0), n)
    return (ax + tx * along, ay + ty * along), (tx, ty)
