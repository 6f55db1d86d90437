"""Plan a target path: cost map -> A* -> any-angle waypoints -> curve -> timed trajectory -> checks.

:func:`plan_scenario` plans a :class:`~planning.scenario.Scenario` (circular
obstacles, herder parameters); :func:`plan_grid` plans on any occupancy or cost
grid. Both return a :class:`Plan` or raise :class:`~planning.errors.PlanningError`.

With the default settings the returned curve keeps d_corr from every obstacle
(or touches no blocked cell): a single Bezier that cuts a corner falls back to
the cubic chain, and a cubic chain that overshoots is refined by putting back A*
nodes where it does, until it keeps the clearance. The check is exact, over the
whole curve, not at samples (``clearance.curve_clearance``,
``clearance.BlockedCells``). Only the ``none`` cost model, which
ignores obstacles by design, is exempt.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from . import anyangle, costs, curves, herder_room, search
from .clearance import BlockedCells, Clearance, curve_clearance
from .costs import CostParams
from .errors import PlanningError, require
from .grid import Grid, Obstacle
from .herder_room import HerderRoom
from .scenario import DEFAULT_FLIGHT_HEIGHT_M, Scenario
from .trajectory import Trajectory

# The herder's track is checked at this many points of the curve (it keeps a margin over the disturbance
# radius, so a sample spacing of centimetres is enough; the target's own clearance is exact).
HERDER_TRACK_SAMPLES = 2000
END_BLEND_M = 1.0  # the exact start and goal replace their cells' centres over this much path (_path_points)


@dataclass(frozen=True)
class HerderParams:
    standoff_m: float = 0.55
    disturbance_radius_m: float = 0.8
    flight_height_m: float = DEFAULT_FLIGHT_HEIGHT_M
    # Where the herder stands behind the target: nearest while pushing hardest (the controller's
    # min_standoff_m) to farthest while waiting before the push (its approach_far_m / max_standoff_m).
    standoff_min_m: float = 0.44
    standoff_max_m: float = 0.90
    # The plan keeps the herder this much beyond the disturbance radius: what the vehicle's tracking,
    # its hover jitter and the keep-out filter's own margin take up in flight.
    room_margin_m: float = 0.15
    # Room beyond the minimum that the plan keeps where the layout allows it, tried largest first after
    # the minimum itself (whose error is the refusal; plan_obstacles). In full turbulence light sheets
    # start up to 0.3 m beyond the default disturbance radius (docs/simulator-physics.md, section 3),
    # so the plan takes the room a layout leaves, in 0.1 m steps.
    preferred_extra_room_m: tuple[float, ...] = (0.3, 0.2, 0.1)
    # ... but only on a path at most this much longer than the one with the least room: a longer path
    # is a faster target (the desired time is fixed), and the detours room buys often hug a wall. On
    # the tuning layouts 1.10 and no limit moved sheets in 6-9 points fewer runs than 1.03 but completed
    # 4-6 points fewer, and 1.10 doubled the thesis experiment's RMS (docs/planner.md).
    room_detour_max_ratio: float = 1.03
    # The extra room this plan keeps (one of the above, or 0): set by the planner, read by the mission.
    extra_room_m: float = 0.0

    def __post_init__(self) -> None:
        for value in (*self.preferred_extra_room_m, self.extra_room_m):
            require(math.isfinite(value) and value >= 0, "bad_parameter",
                    f"extra herder room must be a finite number of metres >= 0, got {value!r}")
        require(self.room_detour_max_ratio >= 1, "bad_parameter",
                f"room_detour_max_ratio must be >= 1 (a path length ratio), got {self.room_detour_max_ratio!r}")

    @property
    def kept_radius_m(self) -> float:
        """The distance from every sheet the plan keeps the herder beyond (before ``room_margin_m``)."""
        return self.disturbance_radius_m + self.extra_room_m

    @property
    def room(self) -> HerderRoom:
        return HerderRoom(self.kept_radius_m + self.room_margin_m, self.standoff_min_m, self.standoff_max_m)


@dataclass(frozen=True)
class PlanOptions:
    cost: CostParams = field(default_factory=CostParams)
    any_angle: bool = True
    curve: str = "cubic"  # "bezier" | "cubic"
    corner_cut: bool = False
    desired_time_s: float = 15.0
    goal_tolerance_m: float = 0.5
    max_speed_m_s: float | None = None  # a scenario's default is TARGET_SPEED_LIMIT_M_S (planning.scenario)
    max_acc_m_s2: float | None = None
    turn_acc_m_s2: float | None = None  # speed on bends at most sqrt(turn_acc / curvature) (trajectory.py)
    herder: HerderParams | None = field(default_factory=HerderParams)

    def __post_init__(self) -> None:
        require(self.curve in ("bezier", "cubic"), "bad_parameter",
                f"unknown curve {self.curve!r}: choose bezier or cubic")
        require(math.isfinite(self.desired_time_s) and 0 < self.desired_time_s <= 3600, "bad_parameter",
                f"desired time must be a number of seconds in (0, 3600], got {self.desired_time_s!r}")
        for label in ("max_speed_m_s", "max_acc_m_s2", "turn_acc_m_s2"):
            value = getattr(self, label)
            require(value is None or (math.isfinite(value) and value > 0), "bad_parameter",
                    f"{label} must be a positive finite number or unset, got {value!r}")
        require(math.isfinite(self.goal_tolerance_m) and self.goal_tolerance_m > 0, "bad_parameter",
                f"goal tolerance must be > 0 m, got {self.goal_tolerance_m!r}")

    def to_dict(self) -> dict:
        return {
            "cost": dict(self.cost.__dict__), "any_angle": self.any_angle, "curve": self.curve,
            "corner_cut": self.corner_cut, "desired_time_s": self.desired_time_s,
            "goal_tolerance_m": self.goal_tolerance_m, "max_speed_m_s": self.max_speed_m_s,
            "max_acc_m_s2": self.max_acc_m_s2, "turn_acc_m_s2": self.turn_acc_m_s2,
            "herder": None if self.herder is None else dict(self.herder.__dict__),
        }


@dataclass
class Plan:
    grid: Grid
    options: PlanOptions
    obstacles: list[Obstacle]
    cost_map: np.ndarray  # what was searched (for `thesis`, the equation (1) factor per unit f)
    blocked: np.ndarray
    node_cells: np.ndarray  # (k, 2) (row, col)
    waypoint_index: np.ndarray  # indices into node_cells kept by the any-angle step
    curve: curves.Curve
    trajectory: Trajectory
    search_cost: float  # A* path cost, metres x cell cost (for `thesis`, metres)
    expanded: int
    curve_clearance: Clearance
    herder_clearance: Clearance | None
    warnings: list[str]
    timings_ms: dict[str, float]
    name: str = ""

    start_xy: tuple[float, float] = (0.0, 0.0)
    goal_xy: tuple[float, float] = (0.0, 0.0)

    @property
    def nodes_xy(self) -> np.ndarray:
        """The A* node centres, with the exact start and goal at the ends."""
        return _path_points(self.grid, self.node_cells, self.start_xy, self.goal_xy)

    @property
    def waypoints_xy(self) -> np.ndarray:
        return self.nodes_xy[self.waypoint_index]

    def herder_keep_out_radius_m(self, site_radius_m: float) -> float:
        """How far the herder is to keep from every sheet in flight: the site's disturbance radius plus
        the extra room this plan found for it (``options.herder.extra_room_m``)."""
        return site_radius_m + (0.0 if self.options.herder is None else self.options.herder.extra_room_m)

    @property
    def node_path_length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.nodes_xy, axis=0), axis=1).sum())

    def to_dict(self, sample_dt_s: float = 0.1) -> dict:
        """Everything a client needs, JSON-ready: nodes, curve samples, trajectory, checks, timings."""
        state = self.trajectory.sample(sample_dt_s)
        curve = self.trajectory.curve_points()
        step = max(1, len(curve) // 400)
        return {
            "name": self.name,
            "options": self.options.to_dict(),
            "arena": {"width_m": self.grid.width_m, "length_m": self.grid.length_m,
                      "resolution_m": self.grid.resolution_m, "rows": self.grid.n_rows,
                      "cols": self.grid.n_cols, "n_total": self.grid.n_total},
            "obstacles": [{"name": o.name, "x_m": o.x_m, "y_m": o.y_m, "radius_m": o.radius_m}
                          for o in self.obstacles],
            "nodes_xy_m": self.nodes_xy.round(4).tolist(),
            "waypoints_xy_m": self.waypoints_xy.round(4).tolist(),
            "curve_xy_m": np.vstack((curve[::step], curve[-1:])).round(4).tolist(),
            "trajectory": {
                "duration_s": self.trajectory.duration_s,
                "length_m": self.trajectory.length_m,
                "goal_tolerance_m": self.trajectory.goal_tolerance_m,
                "t_s": state.t_s.round(4).tolist(),
                "position_m": state.position_m.round(4).tolist(),
                "velocity_m_s": state.velocity_m_s.round(4).tolist(),
                "acceleration_m_s2": state.acceleration_m_s2.round(4).tolist(),
            },
            "search": {"cost": self.search_cost, "expanded": self.expanded,
                       "nodes": int(len(self.node_cells)), "node_path_length_m": self.node_path_length_m},
            "curve_clearance": self.curve_clearance.to_dict(),
            "herder_clearance": None if self.herder_clearance is None else self.herder_clearance.to_dict(),
            "warnings": list(self.warnings),
            "timings_ms": dict(self.timings_ms),
        }


def options_from_scenario(scenario: Scenario) -> PlanOptions:
    c, h, p = scenario.cost, scenario.herder, scenario.planner
    return PlanOptions(
        cost=CostParams(model=c.model, d_corr_m=c.d_corr_m, k_weight=c.k_weight,
                        inflation_gain=c.inflation_gain, inflation_decay_m=c.inflation_decay_m,
                        herder_gain=c.herder_gain, keep_out_m=h.standoff_m + h.disturbance_radius_m,
                        wall_margin_m=h.standoff_m),
        any_angle=p.any_angle, curve=p.curve, corner_cut=p.corner_cut,
        desired_time_s=scenario.desired_time_s, goal_tolerance_m=scenario.goal.tolerance_m,
        max_speed_m_s=p.max_speed_m_s, max_acc_m_s2=p.max_acc_m_s2, turn_acc_m_s2=p.turn_acc_m_s2,
        herder=HerderParams(standoff_m=h.standoff_m, disturbance_radius_m=h.disturbance_radius_m,
                            flight_height_m=h.flight_height_m),
    )


def plan_scenario(scenario: Scenario, **overrides) -> Plan:
    """Plan a scenario; ``overrides`` replace PlanOptions fields (``cost_model=`` sets the cost model)."""
    options = options_from_scenario(scenario)
    model = overrides.pop("cost_model", None)
    if model is not None:
        options = replace(options, cost=replace(options.cost, model=model))
    options = replace(options, **overrides)
    grid = Grid(scenario.arena.width_m, scenario.arena.length_m, scenario.arena.resolution_m)
    obstacles = [Obstacle(o.x_m, o.y_m, o.radius_m, o.name) for o in scenario.obstacles]
    plan = plan_obstacles(grid, obstacles, (scenario.target.x_m, scenario.target.y_m),
                          (scenario.goal.x_m, scenario.goal.y_m), options)
    plan.name = scenario.name
    return plan


def _check_endpoint(label: str, xy: tuple[float, float], grid: Grid, obstacles: list[Obstacle],
                    d_corr_m: float) -> tuple[int, int]:
    cell = grid.cell_of(*xy)
    for o in obstacles:
        d = math.hypot(xy[0] - o.x_m, xy[1] - o.y_m)
        if d < d_corr_m:
            raise PlanningError(
                f"{label}_in_obstacle",
                f"the {label} ({xy[0]:.2f}, {xy[1]:.2f}) m is {d:.2f} m from {o.name or 'an obstacle'}, "
                f"inside d_corr = {d_corr_m} m: move it away or reduce d_corr", obstacle=o.name)
    return cell


def check_not_at_goal(start_xy, goal_xy, tolerance_m: float) -> None:
    """:class:`PlanningError` ``already_at_goal`` when the target starts inside the goal tolerance: a mission
    would be complete before it began, and the herder would only hover over the sheets."""
    d = math.hypot(float(start_xy[0]) - float(goal_xy[0]), float(start_xy[1]) - float(goal_xy[1]))
    require(d > tolerance_m, "already_at_goal",
            f"the target is {d:.2f} m from the goal, already inside its {tolerance_m:g} m tolerance: there is "
            "nothing to herd; move the goal (or the target)", distance_m=round(d, 3), tolerance_m=tolerance_m)


def plan_obstacles(grid: Grid, obstacles: list[Obstacle], start_xy, goal_xy, options: PlanOptions) -> Plan:
    """Plan around circular obstacles on an arena grid (refused when the start is already at the goal).

    With the `herder` cost model the plan keeps the most herder room the layout allows without a long
    detour: it plans with the least room first (its error is the reason a layout is refused), then
    with each of ``options.herder.preferred_extra_room_m``, largest first, and keeps the first that
    plans and is at most ``room_detour_max_ratio`` times longer (``plan.options.herder.extra_room_m``
    says which). A `herder` plan keeps its room along its whole timed track, or is refused
    (``no_herder_room``): the herder is never planned closer to a sheet than that.
    """
    t0 = time.perf_counter()
    herder = options.herder
    if options.cost.model != "herder" or herder is None or not obstacles:
        return _plan_obstacles(grid, obstacles, start_xy, goal_xy, options)
    plan = _plan_obstacles(grid, obstacles, start_xy, goal_xy, _with_extra_room(options, 0.0))
    longest_m = plan.trajectory.length_m * herder.room_detour_max_ratio
    for extra in sorted({e for e in herder.preferred_extra_room_m if e > 0}, reverse=True):
        try:
            roomier = _plan_obstacles(grid, obstacles, start_xy, goal_xy, _with_extra_room(options, extra))
        except PlanningError:
            continue
        if roomier.trajectory.length_m <= longest_m:
            plan = roomier
            break
    plan.timings_ms["total_ms"] = _ms(t0)  # the tries with more room included
    return plan


def _with_extra_room(options: PlanOptions, extra_m: float) -> PlanOptions:
    """``options`` keeping ``extra_m`` more herder room: the hard constraint and the soft cost alike."""
    assert options.herder is not None
    grown = extra_m - options.herder.extra_room_m
    return replace(options, herder=replace(options.herder, extra_room_m=extra_m),
                   cost=replace(options.cost, keep_out_m=options.cost.keep_out_m + grown))


def _plan_obstacles(grid: Grid, obstacles: list[Obstacle], start_xy, goal_xy, options: PlanOptions) -> Plan:
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    params = options.cost
    check_not_at_goal(start_xy, goal_xy, options.goal_tolerance_m)
    start = _check_endpoint("start", start_xy, grid, obstacles, params.d_corr_m)
    goal = _check_endpoint("goal", goal_xy, grid, obstacles, params.d_corr_m)
    forbidden = costs.forbidden_mask(grid, obstacles, params.d_corr_m)
    # The `herder` model keeps the herder's room as a hard constraint (planning/herder_room.py).
    room = options.herder.room if params.model == "herder" and options.herder is not None and obstacles else None
    if params.model == "thesis":
        cost_map = search.thesis_factor(grid.shape, obstacles, resolution_m=grid.resolution_m,
                                        d_corr_m=params.d_corr_m, k_weight=params.k_weight,
                                        eps_m=params.thesis_eps_m)
        timings["cost_map_ms"] = _ms(t0)
        t1 = time.perf_counter()
        found = search.astar_thesis(cost_map, start, goal, resolution_m=grid.resolution_m,
                                    corner_cut=options.corner_cut)
        shortcut_cost = np.where(forbidden, np.inf, 1.0)
    else:
        cost_map = costs.cell_cost(grid, obstacles, params)
        # A start or goal outside d_corr may still lie in a cell whose centre is inside it:
        # let the search leave and enter those two cells, at the map's highest finite cost.
        for r, c in (start, goal):
            if not np.isfinite(cost_map[r, c]):
                cost_map[r, c] = float(cost_map[np.isfinite(cost_map)].max())
        timings["cost_map_ms"] = _ms(t0)
        t1 = time.perf_counter()
        if room is not None:
            # Searched over (cell, heading): where the herder stands depends on the direction the
            # target moves.
            allowed, turning = herder_room.allowed_headings(grid, obstacles, room)
            cells, _, cost, expanded = herder_room.search(cost_map, allowed, turning, start, goal, room)
            found = search.SearchResult(cells, cost, expanded)
        else:
            found = search.astar(cost_map, start, goal, corner_cut=options.corner_cut)
        shortcut_cost = cost_map
    timings["search_ms"] = _ms(t1)

    def clearance_of(curve: curves.Curve) -> tuple[Clearance, float]:
        return curve_clearance(curve, obstacles, params.d_corr_m)

    plan = _finish(grid, found, start_xy, goal_xy, shortcut_cost, cost_map, forbidden, obstacles, options,
                   clearance_of, enforce=params.model != "none", timings=timings, room=room)
    timings["total_ms"] = _ms(t0)
    return plan


def plan_grid(grid_values: np.ndarray, resolution_m: float, start_xy, goal_xy, *,
              options: PlanOptions | None = None) -> Plan:
    """Plan on an arbitrary grid: bool occupancy (True = blocked) or float cell costs (inf/nan = blocked).

    Row r, column c of the array is the cell at x = (c + 0.5) res, y = (r + 0.5) res.
    """
    options = options or PlanOptions(herder=None)
    values = np.asarray(grid_values)
    require(values.ndim == 2, "bad_parameter", f"the grid must be 2-D, got shape {values.shape}")
    grid = Grid(values.shape[1] * resolution_m, values.shape[0] * resolution_m, resolution_m)
    require(grid.shape == values.shape, "bad_parameter", "grid shape and resolution disagree")
    if values.dtype == bool:
        cost_map = np.where(values, np.inf, 1.0)
    else:
        cost_map = np.where(np.isnan(values.astype(np.float64)), np.inf, values.astype(np.float64))
    blocked = ~np.isfinite(cost_map)
    t0 = time.perf_counter()
    start, goal = grid.cell_of(*start_xy), grid.cell_of(*goal_xy)
    found = search.astar(cost_map, start, goal, corner_cut=options.corner_cut)
    timings = {"cost_map_ms": 0.0, "search_ms": _ms(t0)}

    blocked_cells = BlockedCells(grid, blocked)

    def clearance_of(curve: curves.Curve) -> tuple[Clearance, float]:
        contact = blocked_cells.first_contact(curve)
        if contact is not None:
            u, xy = contact
            return Clearance(0.0, 0.0 + 1e-9, xy, None, "blocked cell"), u
        return Clearance(float("inf"), 0.0, (float(start_xy[0]), float(start_xy[1])), None, None), 0.0

    plan = _finish(grid, found, start_xy, goal_xy, cost_map, cost_map, blocked, [], options, clearance_of,
                   enforce=True, timings=timings)
    timings["total_ms"] = _ms(t0)
    return plan


def _finish(grid, found, start_xy, goal_xy, shortcut_cost, cost_map, blocked, obstacles, options, clearance_of,
            *, enforce, timings, room: HerderRoom | None = None) -> Plan:
    """Shortcut, curve, trajectory and checks. ``room``: the herder's room is a hard constraint (the
    `herder` cost model): shortcuts and the curve keep it too."""
    warnings: list[str] = []
    if len(found.cells) == 1:  # start and goal share a cell: still a two-point path, start to goal
        found = search.SearchResult(np.vstack((found.cells, found.cells)), found.cost, found.expanded)
    t = time.perf_counter()
    if options.any_angle:
        keeps_room = None if room is None else (lambda a, b: herder_room.segment_ok(a, b, obstacles, room))
        waypoint_index = anyangle.shortcut(grid, found.cells, shortcut_cost, segment_ok=keeps_room)
    else:
        waypoint_index = np.arange(len(found.cells))
    timings["any_angle_ms"] = _ms(t)
    t = time.perf_counter()
    nodes_xy = _path_points(grid, found.cells, start_xy, goal_xy)

    def check(curve: curves.Curve) -> tuple[Clearance, float]:
        """The target's clearance (exact), then (the `herder` model) the herder's track: the first that fails."""
        target, worst_u = clearance_of(curve)
        if room is None or not target.ok or not obstacles:
            return target, worst_u
        u = np.linspace(0.0, 1.0, HERDER_TRACK_SAMPLES)
        points = curve.points(u)
        gap, k, name = herder_room.herder_track_clearance(points, curve.tangents(u), obstacles, room)
        if gap >= room.keep_out_m:
            return target, worst_u
        return Clearance(gap, room.keep_out_m, (float(points[k, 0]), float(points[k, 1])), None, name), float(u[k])

    curve, waypoint_index, _ = _fit_curve(options.curve, nodes_xy, waypoint_index, check, enforce, warnings,
                                          _corner_cuts(found.cells, blocked))
    clearance, _ = clearance_of(curve)
    timings["curve_ms"] = _ms(t)
    t = time.perf_counter()
    trajectory = Trajectory(curve, options.desired_time_s, max_speed_m_s=options.max_speed_m_s,
                            max_acc_m_s2=options.max_acc_m_s2, goal_tolerance_m=options.goal_tolerance_m,
                            turn_acc_m_s2=options.turn_acc_m_s2)
    herder = None
    if options.herder is not None and obstacles:
        herder = _herder_clearance(trajectory, obstacles, options.herder.room)
        if not herder.ok:
            close = (f"the herder comes within {herder.min_distance_m:.2f} m of {herder.obstacle} at t = "
                     f"{herder.at_t_s:.1f} s (disturbance radius + margin {herder.required_m:.2f} m)")
            if room is not None:
                # The `herder` model refuses what it cannot fly without blowing on a sheet (issue 14: such
                # plans, flown with a warning, moved a sheet in 23 of 30 runs on `realistic`).
                raise PlanningError(
                    "no_herder_room",
                    f"{close} even on a curve through every search node: that sheet would move. Move the "
                    "start, the goal or that sheet; or plan with the `inflation` cost model to fly it anyway "
                    "(with this warning)", obstacle=herder.obstacle, keep_out_m=herder.required_m,
                    closest_m=round(herder.min_distance_m, 3), at_t_s=herder.at_t_s)
            warnings.append(f"{close}: expect that sheet to move; the `{options.cost.model}` cost model does not "
                            "leave the herder room; plan with the `herder` cost model, which does")
    timings["trajectory_ms"] = _ms(t)
    return Plan(grid=grid, options=options, obstacles=list(obstacles), cost_map=cost_map, blocked=blocked,
                node_cells=found.cells, waypoint_index=waypoint_index, curve=curve, trajectory=trajectory,
                search_cost=found.cost * grid.resolution_m, expanded=found.expanded,
                curve_clearance=clearance, herder_clearance=herder, warnings=warnings, timings_ms=timings,
                start_xy=(float(start_xy[0]), float(start_xy[1])), goal_xy=(float(goal_xy[0]), float(goal_xy[1])))


def _herder_clearance(trajectory: Trajectory, obstacles: list[Obstacle], room: HerderRoom,
                      dt_s: float = 0.02) -> Clearance:
    """The herder's closest approach to a sheet along the timed trajectory, anywhere in its standoff range."""
    state = trajectory.sample(dt_s)
    gap, k, name = herder_room.herder_track_clearance(state.position_m, state.tangent, obstacles, room)
    at = state.position_m[k]
    return Clearance(gap, room.keep_out_m, (float(at[0]), float(at[1])), float(state.t_s[k]), name)


def _path_points(grid: Grid, cells: np.ndarray, start_xy, goal_xy) -> np.ndarray:
    """Node centres along the path, moved so that the ends are the exact start and goal.

    Each end's offset from its cell's centre fades out over :data:`END_BLEND_M` of path, so the first and
    last moves keep their headings. Moving only the end node turned the curve's first tangent by up to
    25 degrees at 0.1 m cells, and the herder waiting behind the target swung 0.1-0.4 m towards a sheet
    the search had kept clear. Every node stays inside its own cell.
    """
    points = grid.centres_of(cells)
    s = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))))
    blend_m = min(END_BLEND_M, s[-1] / 2.0)
    if blend_m <= 0.0:
        points[0], points[-1] = start_xy, goal_xy
        return points
    from_start = np.clip(1.0 - s / blend_m, 0.0, 1.0)[:, None]
    from_goal = np.clip(1.0 - (s[-1] - s) / blend_m, 0.0, 1.0)[:, None]
    start_offset = np.asarray(start_xy, dtype=float) - points[0]
    goal_offset = np.asarray(goal_xy, dtype=float) - points[-1]
    return points + from_start * start_offset + from_goal * goal_offset


def _corner_cuts(cells: np.ndarray, blocked: np.ndarray) -> np.ndarray:
    """For each step of the node path, whether it is a diagonal past a blocked cell (only with corner_cut)."""
    a, b = cells[:-1], cells[1:]
    diagonal = np.abs(b - a).sum(axis=1) == 2
    return diagonal & (blocked[a[:, 0], b[:, 1]] | blocked[b[:, 0], a[:, 1]])


def _fit_curve(kind, nodes_xy, waypoint_index, clearance_of, enforce, warnings, corner_cuts):
    """The requested curve, falling back or refining until it keeps the clearance (when enforced).

    ``corner_cuts[i]``: the step from node i to node i + 1 passes a blocked cell's corner. A curve
    through both ends of such a step cannot keep clear of that cell, so refining stops there.
    """
    if kind == "bezier":
        curve = curves.bezier(nodes_xy[waypoint_index])
        clearance, _ = clearance_of(curve)
        if clearance.ok or not enforce:
            return curve, waypoint_index, clearance
        warnings.append(
            f"the single Bezier of {len(waypoint_index)} nodes comes within {clearance.min_distance_m:.2f} m of "
            f"{clearance.obstacle} (d_corr {clearance.required_m} m); fell back to the cubic chain")
    index = np.asarray(waypoint_index)
    for _ in range(len(nodes_xy)):
        curve = curves.cubic_chain(nodes_xy[index])
        clearance, worst_u = clearance_of(curve)
        if clearance.ok or not enforce:
            return curve, index, clearance
        # Put back the A* node in the middle of the span that comes too close.
        span = min(int(worst_u * (len(index) - 1)), len(index) - 2)
        lo, hi = int(index[span]), int(index[span + 1])
        if hi - lo < 2 and corner_cuts[lo]:
            warnings.append(
                f"the curve comes within {clearance.min_distance_m:.2f} m of {clearance.obstacle} (required "
                f"{clearance.required_m} m) at ({clearance.at_xy_m[0]:.2f}, {clearance.at_xy_m[1]:.2f}) m, where the "
                "A* path cuts a blocked cell's corner (corner_cut=True): plan with corner_cut=False to keep clear")
            return curve, index, clearance
        if hi - lo < 2:
            # This span is already one grid step; refine a neighbour that still has nodes to give.
            gaps = np.flatnonzero(np.diff(index) >= 2)
            if gaps.size == 0:
                break
            span = int(gaps[np.argmin(np.abs(gaps - span))])
            lo, hi = int(index[span]), int(index[span + 1])
        index = np.insert(index, span + 1, (lo + hi) // 2)
    warnings.append(
        f"the curve comes within {clearance.min_distance_m:.2f} m of {clearance.obstacle} "
        f"(required {clearance.required_m} m) even through every A* node")
    return curve, index, clearance


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3
