"""One herding mission on the model-level simulator, flown as a lab flies it: take-off, approach, herd, land.

The reusable unit of the controller's tests, tuning sweeps, evaluations and benchmarks::

    plan = plan_scenario(scenario)
    result = fly_model_mission(scenario, plan, seed=3, spread=0.3)          # physics="realistic"
    result.score.rms_m, result.score.completed, result.t_s, result.phase, result.target_xy

A plain function of picklable inputs (scenario, plan or trajectory, gains, numbers),
returning a picklable :class:`ModelMissionResult`, so a process pool can run
thousands of them. No sockets, no clock: ``sim.model.run_model`` steps the
herder's dynamics and the sheets (in the compiled kernel) in the world of a physics
profile (``physics``: ``"realistic"`` by default, or ``"nominal"``, :mod:`sim.physics`);
:class:`gcs.controller.HerdingController` is fed what the live service would give it:
mocap positions (noisy and late on ``realistic``) and velocities from the service's own
filter (:class:`telemetry.mocap.state.BodyTrack`; true velocities on ``nominal``).

The pilot's steps, as ``gcs/mission.py`` flies them (times ``t_s`` are herding time: 0
is the start of the trajectory; ``time_s`` runs from the take-off):

1. take-off: the herder stands on the floor at the scenario's ``herder.takeoff`` pad
   (``herder_start_ne`` overrides; unset: ``start_behind_m`` behind the target, opposite
   the path's first tangent, on the floor) and climbs as PX4's take-off does, to a
   position setpoint at the flight height above the pad; the take-off is done by the live
   mission's rule (:class:`gcs.rules.TakeoffDone`: in the air, the height settled within
   ``link.takeoff_tolerance_m`` of the flight height), then PX4 holds there while the
   setpoint stream starts (``prestream_s``, 1 s) and offboard flies the exact height;
2. approach (``gcs/mission.py`` positioning): offboard from where the herder is, the
   controller's :meth:`~gcs.controller.HerdingController.approach` (a route around every
   sheet to the waiting point, then the creep in); herding starts when
   :meth:`~gcs.controller.HerdingController.ready_to_herd` holds, or never:
   ``outcome = "approach_timeout"`` after ``approach_timeout_s`` (default: the live mission's
   ``timings.positioning_timeout_s``);
3. herding: the controller's ``update`` at the control rate, until
   - ``complete``: the trajectory is over (``t >= T``) and the target is within the
     goal tolerance,
   - ``stuck``: the controller reports a target it cannot move,
   - ``timeout``: ``t >= timeout_s`` (default ``2 T``);
4. landing: after a completed mission, an offboard flight along a route around every
   sheet to the landing spot (``landing_ne``, else the scenario's ``herder.landing``, else
   the point of the floor nearest the herder whose downwash reaches no sheet:
   :func:`gcs.rules.choose_landing_spot`), as the live mission flies it; then PX4's HOLD
   at the braking point (for ``hold_before_land_s`` after a failure), then LAND at
   ``MPC_LAND_SPEED``;
   on touch-down the motors idle (PX4's land detector) and the vehicle disarms after
   ``COM_DISARM_LAND`` (2 s): the run ends there.

Every setpoint of steps 2-4 passes the live mission's geofence
(:class:`gcs.geofence.FlightVolume` of the arena, ``clamp`` and ``clamp_velocity``).
The result carries every series from take-off to touch-down with its ``phase``
label, the sheets throughout, and the herder's largest excursions outside the floor
and outside the flight volume.

Score (:class:`MissionScore`, :func:`score_mission`): the live mission's score, by the same code
(``telemetry.recording.score``, defined in docs/telemetry.md): the clock from the instant the desired
point starts moving (``t = 0``); ``completed`` when the target is within the goal tolerance by the
desired time plus 20 %; the RMS over ``0..T`` and on until the completion (or the end of herding; a
mission stopped before ``T``, i.e. stuck, is scored as if the target stayed where it was until
``T``); every untargeted sheet's largest displacement from where it lay at take-off, over the whole
flight (take-off, approach, herding, landing). ``outcome`` is the mission's, with ``"late"`` for a
mission that reached the goal after the desired time plus 20 %. Positions scored are the simulator's
true ones; the controller sees only the observations.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gcs import rules
from gcs.config import VehicleLinkSettings
from gcs.controller import ApproachState, ControllerGains, ControllerState, HerdingController, RouteState
from gcs.geofence import FlightVolume, clamp_velocity
from gcs.rules import MissionTimings
from planning.planner import Plan
from planning.route import Bounds
from planning.scenario import Scenario
from planning.trajectory import Trajectory
from sim.model import Engine, Observation, physics_draw, run_model
from sim.physics import PhysicsDraw, PhysicsProfile
from sim.quadrotor import Setpoint
from sim.vehicle import braking_point, land_setpoint, vehicle_param_table
from sim.world import SheetParams
from telemetry.mocap.client import MocapSettings
from telemetry.mocap.state import BodyTrack
from telemetry.recording.score import DesiredAt, Score, ScoreAccumulator, desired_from_trajectory

PHASES = ("takeoff", "approach", "herding", "landing")
_NAN3 = (math.nan, math.nan, math.nan)
DEFAULT_LINK = VehicleLinkSettings(url="udpin://127.0.0.1:14540")  # the sim profile's link timings (prestream, hold)


def _nan(value: float | None) -> float:
    return math.nan if value is None else float(value)


@dataclass(frozen=True)
class MissionScore:
    """A model mission's score: the live score (:class:`telemetry.recording.score.Score`) of its series,
    with the mission's outcome, as plain floats (NaN where the live score has None)."""

    score: Score
    outcome: str  # "complete" | "late" | "stuck" | "timeout" | "approach_timeout"

    @property
    def rms_m(self) -> float:  # over 0..T and on until the completion
        return _nan(self.score.rms_error_m)

    @property
    def max_error_m(self) -> float:
        return _nan(self.score.max_error_m)

    @property
    def final_distance_m(self) -> float:  # target to goal at the end of the run
        return _nan(self.score.final_distance_to_goal_m)

    @property
    def time_to_goal_s(self) -> float:  # first herding time within the goal tolerance (nan: never)
        return _nan(self.score.time_to_goal_tolerance_s)

    @property
    def completion_time_s(self) -> float:  # first time at or after T within the tolerance (nan: never)
        return _nan(self.score.completion_time_s)

    @property
    def completed(self) -> bool:  # within the goal tolerance by T + 20 %
        return bool(self.score.complete)

    @property
    def stuck(self) -> bool:
        return self.outcome == "stuck"

    @property
    def desired_time_s(self) -> float:
        return _nan(self.score.desired_time_s)

    @property
    def obstacle_displacement_m(self) -> dict[str, float]:  # largest displacement per untargeted sheet
        return {s.name: s.displacement_m for s in self.score.sheets}

    @property
    def max_obstacle_displacement_m(self) -> float:
        return max(self.obstacle_displacement_m.values(), default=0.0)

    @property
    def herder_closest_sheet_m(self) -> float:
        return _nan(self.score.herder_closest_sheet_m)


@dataclass
class ModelMissionResult:
    """Time series at the control rate, take-off to touch-down (NED metres), and the score."""

    scenario_name: str
    seed: int
    spread: float
    gains: ControllerGains
    t_s: np.ndarray  # (k,) herding time; < 0 before herding started
    target_xy: np.ndarray  # (k, 2) true target position
    desired_target_xy: np.ndarray  # (k, 2) trajectory at max(t, 0)
    herder_xy: np.ndarray  # (k, 2) true herder position
    setpoint_xy: np.ndarray  # (k, 2) setpoint held at that sample (NaN where PX4 flies its own mode)
    obstacles_xy: np.ndarray  # (k, n_obstacles, 2)
    obstacle_names: list[str]
    standoff_m: np.ndarray  # (k,) commanded standoff (NaN outside herding)
    push_reach_m: np.ndarray  # (k,) the controller's estimate (NaN outside herding)
    herding_start_s: float  # simulator time at which herding started
    score: MissionScore
    sheet_params: list = field(default_factory=list)  # what the simulator drew (never shown to the controller)
    wall_time_s: float = 0.0
    time_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (k,) simulator time from the take-off
    phase: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U8"))  # (k,) one of PHASES
    herder_ned: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (k, 3) true herder position
    herder_on_ground: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))  # (k,)
    herding_end_s: float = math.nan  # simulator time the outcome was decided (landing begins)
    touchdown_s: float = math.nan  # simulator time of touch-down (nan: never)
    max_outside_floor_m: float = 0.0  # herder's largest horizontal distance outside the arena floor
    max_outside_volume_m: float = 0.0  # ... outside the flight volume (horizontally or above it)
    physics: str = "realistic"
    draw: PhysicsDraw | None = None  # the run's world: flow constants, thrust, latency, ...

    @property
    def simulated_s(self) -> float:
        return float(self.time_s[-1]) if len(self.time_s) else 0.0

    def phase_mask(self, name: str) -> np.ndarray:
        return self.phase == name

    def closest_sheet_distance_m(self) -> float:
        """The herder's closest horizontal distance to any untargeted sheet over the whole flight."""
        if not self.obstacle_names:
            return math.inf
        d = np.hypot(*(self.obstacles_xy - self.herder_xy[:, None, :]).transpose(2, 0, 1))
        return float(d.min())


@dataclass
class _Progress:
    """What the mission's control and stop callbacks share while the model runs."""

    state: ControllerState
    approach: ApproachState
    landing_route: RouteState
    phase: str = "takeoff"
    takeoff_done_s: float | None = None  # the flight controller reported the height
    offboard_s: float | None = None  # offboard started: the approach
    t0: float | None = None  # simulator time herding started
    outcome: str | None = None
    stuck: bool = False
    herding_end_s: float | None = None
    landing_spot: np.ndarray | None = None  # where the herder flies to land (a completed mission)
    transit_start_s: float | None = None
    hold_ned: np.ndarray | None = None  # PX4 HOLD's braking point ...
    hold_start_s: float = 0.0  # ... held since
    land_ned: np.ndarray | None = None  # where LAND began
    touchdown_s: float | None = None
    done: bool = False
    labels: list[str] = field(default_factory=list)


class ServiceVelocity:
    """Velocities as the live service estimates them: a :class:`BodyTrack` per body, fed every frame.

    Only the bodies whose velocity the mission reads are tracked (``tracked``: the herder and the
    target, as in ``gcs/mission.py``); the others are reported as NaN, so that a controller that
    starts reading them fails loudly instead of reading a velocity nobody estimated.
    """

    def __init__(self, n_bodies: int, tracked: tuple[int, ...] = (0, 1), settings: MocapSettings | None = None):
        s = settings or MocapSettings()
        self._n = n_bodies
        self._tracked = [(j, BodyTrack(s.velocity_tau_s, s.velocity_max_gap_s)) for j in tracked]
        self._q = (1.0, 0.0, 0.0, 0.0)

    def update(self, mocap_time_s: float, positions_ned: np.ndarray) -> None:
        q = self._q
        rows = positions_ned.tolist()
        for j, track in self._tracked:
            x, y, z = rows[j]
            track.update_valid(j, "", (x, y, z), q, mocap_time_s, mocap_time_s, 0)

    def velocities(self) -> np.ndarray:
        rows = [_NAN3] * self._n
        for j, track in self._tracked:
            assert track.state is not None
            rows[j] = track.state.velocity
        return np.array(rows)


def start_behind(trajectory: Trajectory, target_xy, distance_m: float) -> np.ndarray:
    """``distance_m`` behind ``target_xy``, opposite the path's first tangent."""
    tangent = trajectory.state(0.0).tangent[0]
    return np.asarray(target_xy, dtype=float)[:2] - distance_m * tangent


def takeoff_pad_ne(scenario: Scenario, trajectory: Trajectory, start_behind_m: float = 1.0) -> np.ndarray:
    """Where the herder stands before take-off: the scenario's pad, else behind the target (module docstring)."""
    pad = scenario.herder.takeoff
    if pad is not None:
        return np.array([pad.x_m, pad.y_m])
    return start_behind(trajectory, (scenario.target.x_m, scenario.target.y_m), start_behind_m)


def _outside_box_m(points: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """Largest distance of ``points`` (k, d) outside the box [lower, upper] (0 inside)."""
    if len(points) == 0:
        return 0.0
    gap = np.maximum(lower - points, 0.0) + np.maximum(points - upper, 0.0)
    return float(np.sqrt((gap * gap).sum(axis=1)).max())


def fly_model_mission(
    scenario: Scenario,
    plan: Plan | Trajectory,
    *,
    gains: ControllerGains | None = None,
    seed: int = 0,
    spread: float = 0.0,
    physics: str | PhysicsProfile | PhysicsDraw = "realistic",
    herder_start_ne=None,
    start_behind_m: float = 1.0,
    landing_ne=None,
    approach_timeout_s: float | None = None,
    timeout_s: float | None = None,
    dt_s: float = 0.002,
    control_rate_hz: float = 50.0,
    mocap_noise_m: float | None = None,
    mocap_latency_s: float | None = None,
    velocity_noise_m_s: float = 0.0,
    sheet_params: SheetParams | None = None,
    engine: Engine = "kernel",
    timings: MissionTimings | None = None,
    link: VehicleLinkSettings | None = None,
) -> ModelMissionResult:
    """Take off, approach, herd, land and score one mission (module docstring); deterministic for given inputs."""
    trajectory = plan.trajectory if isinstance(plan, Plan) else plan
    gains = gains or ControllerGains()
    timings = timings or MissionTimings()
    link = link or DEFAULT_LINK
    if approach_timeout_s is None:  # the live mission's rule: a long route round the sheets is not a failure
        approach_timeout_s = timings.positioning_timeout_s
    draw = physics_draw(physics, seed, scenario)
    px4 = {p.name: float(p.default) for p in vehicle_param_table(draw.quadrotor)}
    T = trajectory.duration_s
    timeout = 2.0 * T if timeout_s is None else timeout_s
    height = scenario.herder.flight_height_m
    site_radius = scenario.herder.disturbance_radius_m
    pad = takeoff_pad_ne(scenario, trajectory, start_behind_m) if herder_start_ne is None \
        else np.asarray(herder_start_ne, dtype=float)
    requested = landing_ne if landing_ne is not None else (
        None if scenario.herder.landing is None else (scenario.herder.landing.x_m, scenario.herder.landing.y_m))
    landing_spot = None if requested is None else np.asarray(requested, dtype=float)[:2]
    goal = np.array([scenario.goal.x_m, scenario.goal.y_m])
    tolerance = scenario.goal.tolerance_m
    volume = FlightVolume(scenario.arena.width_m, scenario.arena.length_m)
    lower, upper = volume.lower_ned, volume.upper_ned  # routes stay over the flight volume, as live
    ctl = HerdingController(trajectory, flight_height_m=height, gains=gains,
                            route_bounds=Bounds(float(lower[0]), float(lower[1]), float(upper[0]), float(upper[1])),
                            disturbance_radius_m=site_radius if not isinstance(plan, Plan)
                            else plan.herder_keep_out_radius_m(site_radius))
    takeoff_sp = Setpoint(np.array([pad[0], pad[1], -height]))  # PX4 TAKEOFF: MIS_TAKEOFF_ALT above home
    takeoff_done = rules.TakeoffDone(height, link.takeoff_tolerance_m)

    herding_end = rules.HerdingEnd(T, (float(goal[0]), float(goal[1])), tolerance)
    mission = _Progress(ctl.initial_state(), ctl.initial_approach_state(), ctl.initial_route_state())
    diag_t: list[float] = []
    diag: list[tuple[float, float]] = []

    def offboard(position_ned, velocity_ned=(0.0, 0.0, 0.0)) -> Setpoint:
        """What the live mission sends: the setpoint inside the flight volume, a bounded feed-forward."""
        position, _ = volume.clamp(position_ned)
        return Setpoint(position, clamp_velocity(velocity_ned, rules.MAX_FEEDFORWARD_M_S))

    def begin_landing(now: float, outcome: str) -> None:
        mission.outcome = outcome
        mission.phase = "landing"
        mission.herding_end_s = now

    def takeoff(obs: Observation) -> Setpoint | None:
        """PX4's take-off over the pad; then PX4 holds while the setpoint stream starts; then offboard."""
        now, vehicle = obs.time_s, obs.vehicle_position_ned
        if mission.takeoff_done_s is None:
            if takeoff_done.update(now, -vehicle[2], -obs.vehicle_velocity_ned[2], not obs.herder_on_ground):
                mission.takeoff_done_s = now
            elif now >= timings.takeoff_timeout_s:
                begin_landing(now, "takeoff_timeout")
            return takeoff_sp
        if now - mission.takeoff_done_s < link.prestream_s:
            return takeoff_sp
        mission.phase = "approach"
        mission.offboard_s = now
        return None

    def approach(obs: Observation) -> Setpoint | None:
        """The controller's approach until it is ready to herd (gcs/mission.py positioning)."""
        assert mission.offboard_s is not None
        # (The controller reads the horizontal part of 3-D positions and velocities itself.)
        herder, target = obs.herder.position_ned, obs.target.position_ned
        if ctl.ready_to_herd(herder, obs.herder.velocity_ned, target):
            mission.phase = "herding"
            mission.t0 = obs.time_s
            return None
        if obs.time_s - mission.offboard_s >= approach_timeout_s:
            begin_landing(obs.time_s, "approach_timeout")
            return None
        mission.approach, command = ctl.approach(mission.approach, obs.time_s, herder, target,
                                                 [o.position_ned for o in obs.obstacles])
        return offboard(command.position_ned, command.velocity_ned)

    def herding(obs: Observation) -> Setpoint | None:
        """The controller's update until the outcome: complete, stuck or timeout."""
        assert mission.t0 is not None
        now = obs.time_s
        t = now - mission.t0
        target = obs.target.position_ned
        if mission.stuck:
            begin_landing(now, "stuck")
        elif herding_end.done(t, target, obs.target.velocity_ned):
            begin_landing(now, "complete")
        elif t >= timeout:
            begin_landing(now, "timeout")
        else:
            state, cmd = ctl.update(mission.state, t, target, obs.target.velocity_ned, obs.herder.position_ned,
                                    [o.position_ned for o in obs.obstacles])
            mission.state = state
            diag_t.append(now)
            diag.append((cmd.standoff_m, cmd.push_reach_m))
            if cmd.stuck:
                mission.stuck = True
            return offboard(cmd.position_ned, cmd.velocity_ned)
        return None

    def landing(obs: Observation) -> Setpoint | None:
        """PX4's HOLD at the braking point, LAND (after a flight to the landing spot, if any), disarm."""
        now = obs.time_s
        vehicle, velocity = obs.vehicle_position_ned, obs.vehicle_velocity_ned
        if mission.touchdown_s is not None or (mission.land_ned is not None and obs.herder_on_ground):
            if mission.touchdown_s is None:
                mission.touchdown_s = now
            if now - mission.touchdown_s >= px4["COM_DISARM_LAND"]:
                mission.done = True
            return None  # landed: PX4's land detector idles the motors until it disarms
        if mission.outcome == "complete" and mission.hold_ned is None:
            # As the live mission: offboard, along a route round every sheet, to a spot whose downwash
            # reaches none of them (gcs/mission.py _fly_to_landing_spot).
            sheets = [obs.target.position_ned[:2], *(o.position_ned[:2] for o in obs.obstacles)]
            if mission.landing_spot is None:
                mission.landing_spot, _ = rules.choose_landing_spot(
                    ctl.stop_point(obs.herder.position_ned[:2], obs.herder.velocity_ned[:2]), sheets,
                    ctl.route_clearance_m, scenario.arena.width_m,
                    scenario.arena.length_m, landing_spot)
                mission.transit_start_s = now
            assert mission.transit_start_s is not None
            mission.landing_route, command = ctl.transit(
                mission.landing_route, now, obs.herder.position_ned[:2], mission.landing_spot,
                [o.position_ned[:2] for o in obs.obstacles], [ctl.sheet_disk(sheets[0], "the target")])
            arrived = rules.at_landing_spot(command.phase == "arrived", vehicle[:2], velocity[:2], mission.landing_spot)
            if not arrived and now - mission.transit_start_s < timings.landing_transit_timeout_s:
                return offboard(command.position_ned, command.velocity_ned)
        if mission.hold_ned is None:  # stop offboard: PX4 holds at its braking point
            mission.hold_ned = braking_point(vehicle, velocity, draw.quadrotor.max_acc_xy_m_s2)
            mission.hold_start_s = now
        # gcs/mission.py: a completed mission lands at once; a failed one holds first (_safe_landing).
        hold_s = 0.0 if mission.outcome == "complete" else min(1.0, link.hold_before_land_s)
        if mission.land_ned is None:
            if now - mission.hold_start_s < hold_s:
                return Setpoint(mission.hold_ned.copy())
            mission.land_ned = vehicle.copy()
        return land_setpoint(mission.land_ned, px4["MPC_LAND_SPEED"])

    steps = {"takeoff": takeoff, "approach": approach, "herding": herding, "landing": landing}

    def control(obs: Observation) -> Setpoint | None:
        """One tick: the current phase's step; a phase that ends hands the tick on to the next one."""
        while True:
            phase = mission.phase
            setpoint = steps[phase](obs)
            if mission.phase == phase:
                mission.labels.append(phase)
                return setpoint

    def stop(obs: Observation) -> bool:
        if mission.done:
            mission.labels.append(mission.phase)  # the last sample
        return mission.done

    estimator = ServiceVelocity(1 + len(scenario.obstacles) + 1) if draw.estimated_velocity else None
    duration = (timings.takeoff_timeout_s + link.prestream_s + approach_timeout_s + timeout
                + timings.landing_timeout_s + 30.0)
    run = run_model(scenario, control, seed=seed, spread=spread, dt_s=dt_s, control_rate_hz=control_rate_hz,
                    duration_s=duration, stop_when=stop, herder_start_ne=pad, takeoff=False, physics=draw,
                    mocap_noise_m=mocap_noise_m, mocap_latency_s=mocap_latency_s,
                    velocity_noise_m_s=velocity_noise_m_s, velocity_estimator=estimator, sheet_params=sheet_params,
                    engine=engine, start_on_ground=True)
    labels = np.array(mission.labels[:len(run.time_s)], dtype="<U8")
    if len(labels) < len(run.time_s):  # ran out of time before touch-down
        labels = np.concatenate((labels, np.full(len(run.time_s) - len(labels), mission.phase, dtype="<U8")))
    outcome = mission.outcome or "timeout"
    end = mission.herding_end_s if mission.herding_end_s is not None else float(run.time_s[-1])
    if mission.t0 is not None:  # the tick that ended herding was handed on to the landing: it is herding's last
        labels[(run.time_s >= mission.t0 - 1e-9) & (run.time_s <= end + 1e-9)] = "herding"
    t0 = mission.t0 if mission.t0 is not None else end
    t = run.time_s - t0
    target = run.target_position_ned[:, :2]
    desired = trajectory.state(np.clip(t, 0.0, None)).position_m
    obstacle_names = run.sheet_names[1:]
    obstacles = run.sheet_position_ned[:, 1:, :2]
    standoff = np.full(len(t), np.nan)
    reach = np.full(len(t), np.nan)
    if diag_t:
        idx = np.searchsorted(np.asarray(diag_t), run.time_s + 1e-9, side="right") - 1
        ok = (idx >= 0) & (labels == "herding")
        d = np.asarray(diag)
        standoff[ok], reach[ok] = d[idx[ok], 0], d[idx[ok], 1]
    herded = mission.t0 is not None
    herder_ned = run.herder_position_ned
    # The score's series: the whole flight (the sheets are watched throughout); herding samples are the
    # ones labelled so, and a mission stopped before T is scored as if the target stayed put until T.
    score = score_mission(t, target, desired, obstacles, obstacle_names, goal, tolerance, T, outcome=outcome,
                          herded=herded, herder_xy=herder_ned[:, :2], desired_at=desired_from_trajectory(trajectory),
                          phase=labels)
    floor_out = _outside_box_m(herder_ned[:, :2], np.zeros(2), np.array([scenario.arena.width_m,
                                                                          scenario.arena.length_m]))
    upper = volume.upper_ned.copy()
    upper[2] = 0.0  # take-off and landing pass below the volume's floor by design: not an excursion
    volume_out = _outside_box_m(herder_ned, volume.lower_ned, upper)
    return ModelMissionResult(
        scenario_name=scenario.name, seed=seed, spread=spread, gains=gains, t_s=t, target_xy=target,
        desired_target_xy=desired, herder_xy=herder_ned[:, :2], setpoint_xy=run.setpoint_position_ned[:, :2],
        obstacles_xy=obstacles, obstacle_names=obstacle_names, standoff_m=standoff, push_reach_m=reach,
        herding_start_s=float(t0), score=score, sheet_params=list(run.sheet_params), wall_time_s=run.wall_time_s,
        time_s=run.time_s, phase=labels, herder_ned=herder_ned,
        herder_on_ground=np.zeros(len(run.time_s), bool) if run.herder_on_ground is None else run.herder_on_ground,
        herding_end_s=float(end), touchdown_s=math.nan if mission.touchdown_s is None else mission.touchdown_s,
        max_outside_floor_m=floor_out, max_outside_volume_m=volume_out, physics=draw.profile, draw=draw)


def score_mission(t_s: np.ndarray, target_xy: np.ndarray, desired_xy: np.ndarray, obstacles_xy: np.ndarray,
                  obstacle_names: list[str], goal_xy: np.ndarray, tolerance_m: float, duration_s: float, *,
                  outcome: str, herded: bool = True, herder_xy: np.ndarray | None = None,
                  desired_at: DesiredAt | None = None, phase=None) -> MissionScore:
    """The score of one mission from its series: each sample fed to the live score's
    :class:`~telemetry.recording.score.ScoreAccumulator` (``t_s`` is the herding clock; the samples at
    ``t_s >= 0`` of a ``herded`` mission carry the desired point, or, given ``phase`` (one label per
    sample), those labelled ``"herding"``). ``desired_at``: the desired point at a herding time, so that a
    mission stopped before ``duration_s`` is scored until then (target held)."""
    acc = ScoreAccumulator(goal_xy, tolerance_m, desired_time_s=duration_s, desired_at=desired_at)
    herder = np.full((len(t_s), 2), np.nan) if herder_xy is None else np.asarray(herder_xy, dtype=float)
    t_list = np.asarray(t_s, dtype=float).tolist()
    labels = [None] * len(t_list) if phase is None else list(phase)
    rows = zip(t_list, np.asarray(target_xy, dtype=float).tolist(), np.asarray(desired_xy, dtype=float).tolist(),
               herder.tolist(), np.asarray(obstacles_xy, dtype=float).tolist(), labels, strict=True)
    for t, (tn, te), (dn, de), (hn, he), sheets_xy, label in rows:
        herding = herded and t >= 0.0 and (label is None or label == "herding")
        sheets = [(name, p[0], p[1]) for name, p in zip(obstacle_names, sheets_xy, strict=True)]
        acc.add_values(t, t if herding else None, tn, te, dn if herding else None, de if herding else None, hn, he,
                       False, True, True, sheets)
    score = acc.result()
    if outcome == "complete" and not score.complete:
        outcome = "late"  # the mission reached the goal, but after the desired time plus 20 %
    return MissionScore(score, outcome)
