"""The planner against the thesis' figures, its own contracts, and independent solvers."""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

from planning import costs, search
from planning.curves import bernstein_matrix, bezier, cubic_chain, de_casteljau
from planning.errors import PlanningError
from planning.grid import Grid, Obstacle
from planning.planner import HerderParams, PlanOptions, plan_grid, plan_obstacles, plan_scenario
from planning.scenario import Scenario
from planning.trajectory import Trajectory

ROOT = Path(__file__).resolve().parents[2]


def load(name: str) -> Scenario:
    return Scenario.model_validate_json((ROOT / "scenarios" / f"{name}.json").read_text())


def obstacles_entered(points_xy: np.ndarray, obstacles, d_corr_m: float) -> set[str]:
    return {o.name for o in obstacles
            if np.hypot(points_xy[:, 0] - o.x_m, points_xy[:, 1] - o.y_m).min() < d_corr_m}


def test_simulation_scenario_is_the_thesis_map():
    sc = load("thesis_simulation")
    assert Grid(sc.arena.width_m, sc.arena.length_m, sc.arena.resolution_m).n_total == 1800
    assert len(sc.obstacles) == 4
    # three obstacles lie on the straight line from start to goal
    a = np.array([sc.target.x_m, sc.target.y_m])
    b = np.array([sc.goal.x_m, sc.goal.y_m])
    u = (b - a) / np.linalg.norm(b - a)
    on_line = [o for o in sc.obstacles if abs(u[0] * (o.y_m - a[1]) - u[1] * (o.x_m - a[0])) < 1e-6]
    assert len(on_line) == 3


def test_figure_4_no_obstacle_term_goes_through_three_obstacles():
    sc = load("thesis_simulation")
    plan = plan_scenario(sc, cost_model="none", any_angle=False, curve="bezier")
    entered = obstacles_entered(plan.nodes_xy, plan.obstacles, sc.cost.d_corr_m)
    assert len(entered) == 3
    steps = np.diff(plan.node_cells, axis=0)
    diagonal = np.abs(steps).sum(axis=1) == 2
    assert diagonal.any() and (~diagonal).any()  # 45-degree segments and straight ones


@pytest.mark.parametrize("model", ["thesis", "inflation", "herder"])
def test_figure_5_every_obstacle_model_goes_around_all_four(model):
    sc = load("thesis_simulation")
    if model == "herder":
        # Figure 5's sheets leave no herder room at the default 0.8 m disturbance radius (refused with the
        # reason); at the reference study's 0.65 m they do.
        with pytest.raises(PlanningError) as refused:
            plan_scenario(sc, cost_model=model)
        assert refused.value.code == "no_herder_room"
        sc = sc.model_copy(update={"herder": sc.herder.model_copy(update={"disturbance_radius_m": 0.65})})
    plan = plan_scenario(sc, cost_model=model)
    assert obstacles_entered(plan.nodes_xy, plan.obstacles, sc.cost.d_corr_m) == set()
    assert obstacles_entered(plan.trajectory.curve_points(), plan.obstacles, sc.cost.d_corr_m) == set()
    assert plan.curve_clearance.ok


def test_herder_plan_leaves_the_herder_room_where_the_thesis_plan_does_not():
    sc = load("thesis_experiment")
    herder = plan_scenario(sc, cost_model="herder")
    assert herder.herder_clearance.ok, herder.herder_clearance
    assert herder.herder_clearance.min_distance_m >= sc.herder.disturbance_radius_m
    # The thesis' own pipeline: equation (1), the single Bezier through every A* node.
    thesis = plan_scenario(sc, cost_model="thesis", any_angle=False, curve="bezier")
    assert thesis.curve_clearance.ok  # the target path itself keeps d_corr ...
    assert not thesis.herder_clearance.ok  # ... but the herder behind it blows on a sheet
    warning = next(w for w in thesis.warnings if "the herder comes within" in w)
    assert "plan with the `herder` cost model" in warning


def test_the_herder_warning_gives_advice_for_the_model_that_made_the_plan():
    # Two sheets 1.2 m apart across a 2 m arena: the herder must pass within 0.6 m of one.
    grid = Grid(2.0, 6.0, 0.1)
    sheets = [Obstacle(0.4, 3.0, 0.1, "left"), Obstacle(1.6, 3.0, 0.1, "right")]
    plan = plan_obstacles(grid, sheets, (1.0, 0.5), (1.0, 5.5), PlanOptions(cost=costs.CostParams(model="inflation")))
    assert not plan.herder_clearance.ok
    warning = next(w for w in plan.warnings if "the herder comes within" in w)
    assert "the `inflation` cost model does not leave the herder room" in warning
    # The herder model does not fly such a layout: it refuses it, saying why.
    with pytest.raises(PlanningError) as info:
        plan_obstacles(grid, sheets, (1.0, 0.5), (1.0, 5.5), PlanOptions(cost=costs.CostParams(model="herder")))
    assert info.value.code == "no_herder_room"


def test_equation_1_against_a_hand_computed_value():
    # One obstacle at node (row 2, col 3) of a 10 x 10 grid at 0.1 m; node (2, 8) is 0.5 m away.
    grid = Grid(1.0, 1.0, 0.1)
    obstacle = Obstacle(x_m=0.35, y_m=0.25)
    factor = search.thesis_factor(grid.shape, [obstacle], resolution_m=0.1, d_corr_m=0.2, k_weight=50.0)
    n_total, k, d, d_corr = 100, 50.0, 0.5, 0.2
    assert factor[2, 8] == pytest.approx(abs(n_total / (k * (d - d_corr))), rel=1e-12)  # = 6.666...
    # h(n) = |sum f(n-1) * n_total / (k (d - d_corr))| with f(n-1) = 3.0 and two obstacles
    two = [obstacle, Obstacle(x_m=0.85, y_m=0.95)]
    factor2 = search.thesis_factor(grid.shape, two, resolution_m=0.1, d_corr_m=0.2, k_weight=50.0)
    d2 = math.hypot(0.85 - 0.85, 0.95 - 0.25)
    expected = abs(3.0 * n_total / (k * (d - d_corr)) + 3.0 * n_total / (k * (d2 - d_corr)))
    assert 3.0 * factor2[2, 8] == pytest.approx(expected, rel=1e-12)


def test_equation_1_singularity_is_clamped_to_half_a_cell():
    grid = Grid(1.0, 1.0, 0.1)
    obstacle = Obstacle(x_m=0.05, y_m=0.05)  # node (0, 0)
    factor = search.thesis_factor(grid.shape, [obstacle], resolution_m=0.1, d_corr_m=0.3, k_weight=1.0)
    assert factor[0, 3] == pytest.approx(100 / (1.0 * 0.05))  # d = d_corr exactly -> gap clamped to +eps
    assert np.isfinite(factor).all()
    assert factor[0, 0] == pytest.approx(100 / 0.3)  # inside the ring: |n_total / (k (0 - 0.3))|


def _networkx_cost(cost: np.ndarray, start, goal, corner_cut: bool) -> float:
    H, W = cost.shape
    graph = nx.DiGraph()
    for r in range(H):
        for c in range(W):
            if not np.isfinite(cost[r, c]):
                continue
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    vr, vc = r + dr, c + dc
                    if (dr, dc) == (0, 0) or not (0 <= vr < H and 0 <= vc < W) or not np.isfinite(cost[vr, vc]):
                        continue
                    if dr and dc and not corner_cut and not (np.isfinite(cost[r, vc]) and np.isfinite(cost[vr, c])):
                        continue
                    graph.add_edge((r, c), (vr, vc), weight=(math.sqrt(2) if dr and dc else 1.0) * cost[vr, vc])
    return nx.dijkstra_path_length(graph, start, goal)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("corner_cut", [True, False])
def test_inflation_search_is_optimal_against_networkx(seed, corner_cut):
    rng = np.random.default_rng(seed)
    H, W = rng.integers(8, 25, size=2)
    grid = Grid(W * 0.1, H * 0.1, 0.1)
    obstacles = [Obstacle(rng.uniform(0, W * 0.1), rng.uniform(0, H * 0.1)) for _ in range(rng.integers(1, 5))]
    cost = costs.cell_cost(grid, obstacles, costs.CostParams(model="inflation", d_corr_m=0.15,
                                                            inflation_gain=3.0, inflation_decay_m=0.2))
    cost[rng.random(cost.shape) < 0.1] = np.inf
    free = np.argwhere(np.isfinite(cost))
    start, goal = tuple(free[0]), tuple(free[-1])
    try:
        expected = _networkx_cost(cost, start, goal, corner_cut)
    except (nx.NetworkXNoPath, nx.NodeNotFound):
        with pytest.raises(PlanningError) as info:
            search.astar(cost, start, goal, corner_cut=corner_cut)
        assert info.value.code == "no_path"
        return
    found = search.astar(cost, start, goal, corner_cut=corner_cut)
    assert found.cost == pytest.approx(expected, rel=1e-9)
    steps = np.abs(np.diff(found.cells, axis=0))
    assert (steps.max(axis=1) == 1).all()  # 8-neighbour steps
    assert tuple(found.cells[0]) == start and tuple(found.cells[-1]) == goal


def test_bezier_matches_the_bernstein_formula_for_small_n():
    rng = np.random.default_rng(7)
    for n_points in range(1, 9):
        control = rng.normal(size=(n_points, 2))
        t = np.linspace(0, 1, 11)
        n = n_points - 1
        expected = np.array([sum(control[i] * math.comb(n, i) * x ** i * (1 - x) ** (n - i) for i in range(n + 1))
                             for x in t])
        assert np.allclose(bezier(control).points(t), expected, atol=1e-12)
        assert np.allclose([de_casteljau(control, x) for x in t], expected, atol=1e-12)


def test_bezier_of_500_nodes_is_finite_and_hits_its_endpoints():
    control = np.cumsum(np.random.default_rng(3).normal(size=(500, 2)), axis=0)
    points = bezier(control).points(np.linspace(0, 1, 101))
    assert np.isfinite(points).all()
    assert np.allclose(points[0], control[0]) and np.allclose(points[-1], control[-1])
    assert np.allclose(bernstein_matrix(499, np.linspace(0, 1, 17)).sum(axis=1), 1.0)


def test_cubic_chain_passes_through_waypoints_with_c2_continuity():
    waypoints = np.array([[0, 0], [1, 0.2], [1.5, 1.0], [2.5, 1.2], [3.0, 2.5]], dtype=float)
    curve = cubic_chain(waypoints)
    segments = len(curve.control)
    knots = np.arange(segments + 1) / segments
    assert np.allclose(curve.points(knots), waypoints)
    ctrl = curve.control
    # C1: control points collinear across a joint with equal spacing ratio to the chord lengths;
    # C2: second differences agree after scaling by chord length.
    chord = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    for k in range(segments - 1):
        d_left = 3 * (ctrl[k, 3] - ctrl[k, 2]) / chord[k]
        d_right = 3 * (ctrl[k + 1, 1] - ctrl[k + 1, 0]) / chord[k + 1]
        assert np.allclose(d_left, d_right)
        dd_left = 6 * (ctrl[k, 3] - 2 * ctrl[k, 2] + ctrl[k, 1]) / chord[k] ** 2
        dd_right = 6 * (ctrl[k + 1, 2] - 2 * ctrl[k + 1, 1] + ctrl[k + 1, 0]) / chord[k + 1] ** 2
        assert np.allclose(dd_left, dd_right)


def test_arc_length_timing_gives_constant_speed_within_one_percent():
    sc = load("thesis_experiment")
    plan = plan_scenario(sc, curve="bezier", any_angle=False)
    traj = plan.trajectory
    state = traj.sample(0.05)
    speed = np.linalg.norm(np.diff(state.position_m, axis=0), axis=1) / 0.05
    nominal = traj.length_m / traj.duration_s
    assert np.all(np.abs(speed - nominal) <= 0.01 * nominal)
    assert np.allclose(np.linalg.norm(state.velocity_m_s[:-1], axis=1), nominal, rtol=1e-9)
    assert np.allclose(traj.state(traj.duration_s + 5).position_m[0], traj.goal_m)


def test_trapezoid_time_law_respects_the_limits_and_arrives_on_time():
    curve = cubic_chain(np.array([[0.0, 0.0], [4.0, 0.0]]))
    traj = Trajectory(curve, 10.0, max_acc_m_s2=0.5, max_speed_m_s=1.0)
    state = traj.sample(0.01)
    assert np.abs(state.acceleration_m_s2).max() <= 0.5 + 1e-9
    assert np.linalg.norm(state.velocity_m_s, axis=1).max() <= 1.0
    assert np.allclose(state.position_m[-1], [4.0, 0.0])
    with pytest.raises(PlanningError) as info:
        Trajectory(curve, 10.0, max_speed_m_s=0.2)
    assert info.value.code == "desired_time_infeasible" and "20.00 s" in info.value.message


def test_turn_limited_time_law_slows_on_bends_and_arrives_on_time():
    # an L-shaped path: the bend's curvature limits the speed there; the straights make up the time
    curve = cubic_chain(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]]))
    free = Trajectory(curve, 12.0)
    limited = Trajectory(curve, 12.0, turn_acc_m_s2=0.2)
    state = limited.sample(0.01)
    speed = np.linalg.norm(state.velocity_m_s, axis=1)
    def lateral_of(st):
        return np.abs(st.tangent[:, 0] * st.acceleration_m_s2[:, 1] - st.tangent[:, 1] * st.acceleration_m_s2[:, 0])

    lateral = lateral_of(state)
    assert lateral.max() <= 0.2 * 1.05  # the bend limit, to the eased table's resolution
    assert lateral_of(free.sample(0.01)).max() > lateral.max()
    assert speed.max() > limited.length_m / 12.0  # faster than the mean on the straights
    assert np.allclose(state.position_m[-1], [2.0, 2.0]) and limited.time_law.duration_s == 12.0
    with pytest.raises(PlanningError) as info:
        Trajectory(curve, 2.0, turn_acc_m_s2=0.2, max_speed_m_s=1.0)
    assert info.value.code == "desired_time_infeasible" and info.value.details["shortest_time_s"] > 4.0


@pytest.mark.parametrize("law", [{}, {"max_acc_m_s2": 0.5}, {"turn_acc_m_s2": 0.2}],
                         ids=["constant", "trapezoid", "turn-limited"])
def test_one_point_lookups_of_a_control_tick_equal_the_array_ones(law):
    # The controller reads the trajectory one time at a time in plain floats (TimeLaw.at, point_at_s); they
    # must give what the array forms (evaluate, state) give, bit for bit, ends and knots included.
    traj = Trajectory(cubic_chain(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])), 12.0, **law)
    rng = np.random.default_rng(14)
    times = np.concatenate(([-1.0, 0.0, 12.0, 13.0], rng.uniform(-0.5, 12.5, 300)))
    if traj.time_law.table_t_s is not None:
        times = np.concatenate((times, traj.time_law.table_t_s[::97]))
    s, sd, sdd = traj.time_law.evaluate(times)
    state = traj.state(times)
    for k, t in enumerate(times.tolist()):
        assert traj.time_law.at(t) == (s[k], sd[k], sdd[k])
        assert traj.point_at_s(float(s[k])) == tuple(state.position_m[k])
    knots = np.linspace(0.0, traj.length_m, len(traj.curve_points()))  # the table's own arc lengths
    for s_m, point in zip(knots[::250].tolist(), traj.curve_points()[::250], strict=True):
        assert traj.point_at_s(s_m) == tuple(point)


def test_any_angle_leaves_fewer_waypoints_and_keeps_clearance():
    sc = load("thesis_experiment")
    # (`inflation`: the `herder` model refuses the grid path, whose zigzag swings the herder to 0.82 m
    # of a sheet; the any-angle shortcuts remove that zigzag)
    grid_path = plan_scenario(sc, any_angle=False, cost_model="inflation")
    shortcut = plan_scenario(sc, any_angle=True, cost_model="inflation")
    assert len(shortcut.waypoint_index) < len(grid_path.waypoint_index) / 3
    with pytest.raises(PlanningError) as refused:
        plan_scenario(sc, any_angle=False)
    assert refused.value.code == "no_herder_room" and refused.value.details["closest_m"] < 0.95
    any_angle = plan_scenario(sc, any_angle=True)
    assert any_angle.curve_clearance.ok and any_angle.herder_clearance.ok
    headings = np.degrees(np.arctan2(*np.diff(any_angle.waypoints_xy, axis=0).T[::-1])) % 45
    assert np.any((headings > 1) & (headings < 44))  # not confined to multiples of 45 degrees


def test_a_single_bezier_that_cuts_a_corner_falls_back_to_the_cubic_chain():
    # A wall with a gap at its far end: the path doubles back, and the single Bezier of its
    # waypoints cuts straight through the wall.
    occupancy = np.zeros((30, 30), dtype=bool)
    occupancy[14:16, :25] = True
    plan = plan_grid(occupancy, 0.1, (0.15, 0.15), (0.15, 2.85),
                     options=PlanOptions(herder=None, curve="bezier", desired_time_s=20))
    assert plan.curve.kind == "cubic"
    assert any("fell back to the cubic chain" in w for w in plan.warnings)
    assert plan.curve_clearance.ok
    cells = plan.grid.cells_of_points(plan.trajectory.curve_points())
    assert not occupancy[cells[:, 0], cells[:, 1]].any()


def test_plan_on_an_occupancy_grid_with_and_without_corner_cutting():
    occupancy = np.zeros((20, 20), dtype=bool)
    occupancy[5:15, 10] = True  # a wall with a gap at either end
    occupancy[10, 11] = True
    occupancy[9, 12] = True  # a diagonal pinch
    for corner_cut in (True, False):
        plan = plan_grid(occupancy, 0.1, (0.05, 0.95), (1.95, 0.95),
                         options=PlanOptions(herder=None, corner_cut=corner_cut, desired_time_s=10))
        cells = plan.node_cells
        assert not occupancy[cells[:, 0], cells[:, 1]].any()
        assert plan.curve_clearance.ok
        if not corner_cut:
            for a, b in zip(cells[:-1], cells[1:], strict=True):
                if abs(a - b).sum() == 2:
                    assert not occupancy[a[0], b[1]] and not occupancy[b[0], a[1]]


def test_plan_on_a_cost_grid_prefers_cheap_cells():
    cost = np.ones((10, 30))
    cost[:, 10:20] = 50.0
    cost[9, 10:20] = 1.0  # a cheap corridor along the top row
    plan = plan_grid(cost, 1.0, (0.5, 0.5), (29.5, 0.5), options=PlanOptions(herder=None, any_angle=False))
    inside = plan.node_cells[(plan.node_cells[:, 1] >= 10) & (plan.node_cells[:, 1] < 20)]
    assert (inside[:, 0] == 9).all()


@pytest.mark.parametrize(
    "change, code",
    [
        (dict(start=(5.0, 0.5)), "outside_arena"),
        (dict(goal=(1.45, 2.05)), "goal_in_obstacle"),
        (dict(start=(1.4, 2.2)), "start_in_obstacle"),
    ],
)
def test_endpoint_errors(change, code):
    sc = load("thesis_experiment")
    grid = Grid(3.0, 6.0, 0.1)
    obstacles = [Obstacle(o.x_m, o.y_m, o.radius_m, o.name) for o in sc.obstacles]
    start = change.get("start", (1.5, 0.5))
    goal = change.get("goal", (1.5, 5.5))
    with pytest.raises(PlanningError) as info:
        plan_obstacles(grid, obstacles, start, goal, PlanOptions())
    assert info.value.code == code
    assert "m" in info.value.message


def test_no_path_when_the_goal_is_walled_in():
    grid = Grid(3.0, 6.0, 0.1)
    ring = [Obstacle(1.5 + 0.5 * math.cos(a), 5.0 + 0.5 * math.sin(a), name=f"r{i}")
            for i, a in enumerate(np.linspace(0, 2 * math.pi, 24, endpoint=False))]
    with pytest.raises(PlanningError) as info:
        plan_obstacles(grid, ring, (1.5, 0.5), (1.5, 5.0),
                       PlanOptions(cost=costs.CostParams(model="inflation", d_corr_m=0.2)))
    assert info.value.code == "no_path" and "no path" in info.value.message
    with pytest.raises(PlanningError) as info:  # the herder model says why: the herder has no room
        plan_obstacles(grid, ring, (1.5, 0.5), (1.5, 5.0), PlanOptions(cost=costs.CostParams(d_corr_m=0.2)))
    assert info.value.code == "no_herder_room" and "keeps the herder" in info.value.message


def test_a_layout_with_no_room_for_the_herder_is_refused_up_front_with_the_reason():
    """Two sheets 1.4 m apart across a 3 m arena's only way through: the target fits between them,
    the herder behind it would blow on both."""
    grid = Grid(3.0, 6.0, 0.1)
    gate = [Obstacle(0.8, 3.0, name="left"), Obstacle(2.2, 3.0, name="right"),
            Obstacle(0.1, 3.0, name="wall-left"), Obstacle(2.9, 3.0, name="wall-right")]
    options = PlanOptions(cost=costs.CostParams(d_corr_m=0.4))
    with pytest.raises(PlanningError) as info:
        plan_obstacles(grid, gate, (1.5, 0.5), (1.5, 5.5), options)
    assert info.value.code == "no_herder_room"
    # The same gate is open to a plan that ignores the herder (it would move a sheet in flight).
    inflation = plan_obstacles(grid, gate, (1.5, 0.5), (1.5, 5.5),
                               PlanOptions(cost=costs.CostParams(model="inflation", d_corr_m=0.4)))
    assert inflation.curve_clearance.ok and not inflation.herder_clearance.ok


def _room_options(**herder) -> PlanOptions:
    return PlanOptions(herder=replace(HerderParams(), **herder))


def test_the_plan_keeps_the_most_room_the_layout_allows_within_its_detour_limit():
    """One sheet beside the straight line in a wide arena: every rung of the room ladder plans, so the
    largest one wins when the detour is free, and the plan's herder clearance keeps that room."""
    grid = Grid(6.0, 8.0, 0.1)
    sheet = [Obstacle(3.1, 4.0, name="sheet")]
    wide = plan_obstacles(grid, sheet, (2.0, 1.0), (2.0, 7.0), _room_options(room_detour_max_ratio=2.0))
    assert wide.options.herder.extra_room_m == 0.3
    assert wide.herder_clearance.min_distance_m >= 0.8 + 0.15 + 0.3 - 1e-6
    assert wide.herder_keep_out_radius_m(0.8) == pytest.approx(1.1)
    # Without the ladder the plan keeps only the minimum, and passes the sheet closer.
    least = plan_obstacles(grid, sheet, (2.0, 1.0), (2.0, 7.0), _room_options(preferred_extra_room_m=()))
    assert least.options.herder.extra_room_m == 0.0 and least.herder_keep_out_radius_m(0.8) == 0.8
    assert least.herder_clearance.min_distance_m < wide.herder_clearance.min_distance_m
    # A detour limit of 1 keeps the roomier plan only if it is no longer than the least-room one.
    strict = plan_obstacles(grid, sheet, (2.0, 1.0), (2.0, 7.0), _room_options(room_detour_max_ratio=1.0))
    assert strict.trajectory.length_m <= least.trajectory.length_m + 1e-9


def test_the_thesis_plan_takes_more_room_only_when_the_detour_is_allowed():
    sc = load("thesis_experiment")
    default = plan_scenario(sc)  # its roomier plans are 4 % longer or more: over the 3 % limit
    assert default.options.herder.extra_room_m == 0.0
    roomy = plan_scenario(sc, herder=replace(default.options.herder, room_detour_max_ratio=1.2))
    assert roomy.options.herder.extra_room_m > 0.0
    assert roomy.trajectory.length_m <= 1.2 * default.trajectory.length_m
    assert roomy.herder_clearance.min_distance_m > default.herder_clearance.min_distance_m


def test_a_refusal_reports_the_least_room_that_was_tried():
    grid = Grid(3.0, 6.0, 0.1)
    gate = [Obstacle(0.8, 3.0, name="left"), Obstacle(2.2, 3.0, name="right"),
            Obstacle(0.1, 3.0, name="wall-left"), Obstacle(2.9, 3.0, name="wall-right")]
    with pytest.raises(PlanningError) as info:
        plan_obstacles(grid, gate, (1.5, 0.5), (1.5, 5.5), PlanOptions(cost=costs.CostParams(d_corr_m=0.4)))
    assert info.value.code == "no_herder_room"
    assert info.value.details["keep_out_m"] == pytest.approx(0.8 + 0.15)


@pytest.mark.parametrize(
    "build, code",
    [
        (lambda: HerderParams(preferred_extra_room_m=(0.2, -0.1)), "bad_parameter"),
        (lambda: HerderParams(room_detour_max_ratio=0.9), "bad_parameter"),
        (lambda: Grid(3.0, 6.0, -0.1), "bad_parameter"),
        (lambda: Grid(3.0, float("nan"), 0.1), "bad_parameter"),
        (lambda: Grid(3.0, 6.0, 5.0), "bad_parameter"),
        (lambda: Grid(1000.0, 1000.0, 0.001), "grid_too_large"),
        (lambda: costs.CostParams(k_weight=0.0), "bad_parameter"),
        (lambda: costs.CostParams(k_weight=-3.0), "bad_parameter"),
        (lambda: costs.CostParams(model="magic"), "bad_parameter"),
        (lambda: costs.CostParams(d_corr_m=float("inf")), "bad_parameter"),
        (lambda: costs.CostParams(inflation_gain=-1.0), "bad_parameter"),
        (lambda: PlanOptions(curve="spline"), "bad_parameter"),
        (lambda: PlanOptions(desired_time_s=0.0), "bad_parameter"),
        (lambda: PlanOptions(goal_tolerance_m=-1.0), "bad_parameter"),
        (lambda: search.astar(np.zeros((4, 4)), (0, 0), (3, 3)), "bad_parameter"),
        (lambda: search.astar(np.ones((4, 4)), (0, 0), (9, 9)), "outside_arena"),
        (lambda: search.astar(np.where(np.eye(4, dtype=bool), np.inf, 1.0), (0, 0), (3, 2)), "start_blocked"),
    ],
)
def test_bad_parameters_raise_one_typed_error_that_says_what_to_change(build, code):
    with pytest.raises(PlanningError) as info:
        build()
    assert info.value.code == code
    assert len(info.value.message) > 20


def test_plan_to_dict_is_json_ready():
    import json

    plan = plan_scenario(load("thesis_experiment"))
    data = json.loads(json.dumps(plan.to_dict()))
    assert data["arena"]["n_total"] == 1800
    assert data["trajectory"]["t_s"][-1] == pytest.approx(15.0)
    assert data["herder_clearance"]["ok"] is True
    assert set(data["timings_ms"]) >= {"cost_map_ms", "search_ms", "curve_ms", "total_ms"}


@pytest.mark.parametrize("options", [dict(desired_time_s=1e308), dict(max_speed_m_s=0.0), dict(max_acc_m_s2=-1.0),
                                     dict(max_speed_m_s=float("nan"))])
def test_absurd_time_and_limits_are_refused_before_planning(options):
    with pytest.raises(PlanningError) as info:
        PlanOptions(**options)
    assert info.value.code == "bad_parameter"
