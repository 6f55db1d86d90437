# Over 600 lines: one mission's steps, failsafes and control clock, read top to bottom as a pilot would.
"""One herding mission, read top to bottom as the steps a pilot would name.

    preflight -> take-off -> positioning -> herding -> complete -> landing -> done

Preflight checks that the vehicle is connected and armable, that the mocap is fresh for the
herder, the target and every untargeted sheet, and makes the plan from live mocap (the target
where it lies, the obstacles where they lie now, the user's goal and desired time); a plan given
beforehand must still match the live site (:class:`~gcs.site.SiteCheck`), and a target already
inside the goal tolerance is not flown. Take-off climbs to the herding height until
:class:`gcs.rules.TakeoffDone` (settled near it, or PX4 says so). Positioning streams setpoints for
the required second, switches to offboard and flies to the approach point behind the target.
Herding runs the controller at the setpoint rate until the target is within the goal tolerance once
the trajectory has run out.

Any time: :meth:`Mission.stop` (hold, then land) and :meth:`Mission.emergency_land` (land now).
Failsafes: herder or target mocap stale beyond ``hold_after_s`` -> hold, land once unseen for
``land_after_s``; a sheet that moves or appears while the herder flies -> hold, then land; vehicle
link lost -> aborted, no command sent (PX4's own offboard-loss failsafe flies the vehicle); a stalled
control loop -> the :class:`~gcs.watchdog.SetpointWatchdog` holds and lands from its own thread.
A failsafe or an abort is said at once: the mission enters its phase (``failsafe``, ``aborted``) with
the reason and records a ``failsafe`` event before any command; the landing follows as its own phase,
and the last event says how it ended. Each failsafe has one owner (the watchdog or the mission), which
sends exactly one HOLD and one LAND. Every phase change is an
:class:`~telemetry.recording.records.Event`; every control tick a
:class:`~telemetry.recording.records.Sample`, and take-off, holds and landing (PX4 flying itself) are
sampled too, without a setpoint, so the score sees what the sheets do over the whole flight.
"""
from __future__ import annotations

import asyncio
import collections
import dataclasses
import enum
import json
import logging
import time
from dataclasses import dataclass

import numpy as np

from gcs import rules
from gcs.config import MocapStaleness, VehicleLinkSettings
from gcs.controller import ControllerGains, HerdingController
from gcs.errors import Invalid
from gcs.geofence import FlightVolume, clamp_velocity
from gcs.link import VehicleLink, VehicleLinkError
from gcs.metrics import ControlHistograms, SetpointTiming
from gcs.plans import PlanOptions
from gcs.rules import MissionTimings
from gcs.site import SiteCheck, freshness_problems, live_scenario, planned_sheets
from gcs.watchdog import SetpointWatchdog
from planning.errors import PlanningError
from planning.planner import Plan, check_not_at_goal, plan_scenario
from planning.route import Bounds
from planning.scenario import Scenario
from planning.trajectory import Trajectory
from telemetry.mocap.client import MocapClient
from telemetry.mocap.roles import MissingRigidBodyError, MocapRoles
from telemetry.mocap.state import BodyState
from telemetry.recording.records import Event, Recorder, Sample, now_wall
from telemetry.recording.store import NewMission

log = logging.getLogger(__name__)


class Phase(str, enum.Enum):
    IDLE = "idle"
    PREFLIGHT = "preflight"
    TAKEOFF = "takeoff"
    POSITIONING = "positioning"
    HERDING = "herding"
    COMPLETE = "complete"
    LANDING = "landing"
    DONE = "done"
    ABORTED = "aborted"
    FAILSAFE = "failsafe"


TERMINAL = {Phase.DONE, Phase.ABORTED, Phase.FAILSAFE}

# The reasons an operator's command leaves in the outcome (and the store); gcs.snapshots.outcome_label reads them.
STOPPED_BY_OPERATOR = "stopped by the operator"
EMERGENCY_LANDED = "emergency landed by the operator"
MAX_EXTRAPOLATION_S = 0.05  # a body's sample is moved on by its velocity for at most this long (6 frames at 120 Hz)
COMPUTE_LEAD_S = 0.004  # a setpoint is computed this long before its instant (the controller's p99 on 2 busy cores)


class MissionAborted(Exception):
    """The mission cannot go on; ``reason`` says why (the mission's reason and its ``failsafe`` event).

    ``hold_s``: how long to hold before landing (None: a failsafe holds ``rules.FAILSAFE_HOLD_S``, an
    abort lands at once)."""

    def __init__(self, reason: str, phase: Phase = Phase.ABORTED, hold_s: float | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.phase = phase
        self.hold_s = hold_s


@dataclass(frozen=True)
class MissionRequest:
    """What the user asks: herd the scenario's target to ``goal`` (default: the scenario's) in ``desired_time_s``."""

    scenario: Scenario
    goal_xy_m: tuple[float, float] | None = None
    desired_time_s: float | None = None
    cost_model: str | None = None
    any_angle: bool | None = None
    curve: str | None = None
    plan: Plan | None = None  # a plan made beforehand (POST /plans) instead of one from live mocap
    plan_id: int | None = None  # that plan's id in the service's plan store (gcs.plans.PlanBook)
    acknowledge_airborne: bool = False  # fly although the vehicle is armed or in the air already

    @property
    def options(self) -> PlanOptions:
        """The operator's choices the mission plans with when it is given no plan."""
        return PlanOptions(goal_xy_m=self.goal_xy_m, desired_time_s=self.desired_time_s,
                           cost_model=self.cost_model, any_angle=self.any_angle, curve=self.curve)

    def store_entry(self) -> NewMission:
        """The telemetry store's row for a mission started with this request."""
        sc = self.scenario
        goal = self.goal_xy_m or (sc.goal.x_m, sc.goal.y_m)
        parameters = {"goal_xy_m": None if self.goal_xy_m is None else list(self.goal_xy_m),
                      "desired_time_s": self.desired_time_s, "cost_model": self.cost_model,
                      "any_angle": self.any_angle, "curve": self.curve, "plan_given": self.plan is not None}
        return NewMission(
            name=sc.name, scenario=json.loads(sc.model_dump_json()), parameters=parameters,
            goal_ne=(float(goal[0]), float(goal[1])), goal_tolerance_m=float(sc.goal.tolerance_m),
            desired_time_s=float(self.desired_time_s or sc.desired_time_s),
            obstacle_names=[o.name for o in sc.obstacles],
            plan=None if self.plan is None else self.plan.to_dict())


@dataclass
class MissionOutcome:
    phase: Phase
    reason: str
    plan: Plan | None
    herding_started_s: float | None = None
    herding_ended_s: float | None = None
    stuck: bool = False


class Mission:
    def __init__(self, link: VehicleLink, mocap: MocapClient, request: MissionRequest, recorder: Recorder, *,
                 link_settings: VehicleLinkSettings, staleness: MocapStaleness, timeout_s: float = 120.0,
                 gains: ControllerGains | None = None, timings: MissionTimings | None = None,
                 histograms: ControlHistograms | None = None, site: SiteCheck | None = None) -> None:
        self.link = link
        self.mocap = mocap
        self.request = request
        self.scenario = request.scenario
        self.recorder = recorder
        self.link_settings = link_settings
        self.staleness = staleness
        self.timeout_s = timeout_s
        self.gains = gains
        self.timings = timings or MissionTimings()
        # The live site the plan must match, at the start and while the herder flies (default: the
        # scenario's own sheets, within the plan-freshness default).
        self.site = site or SiteCheck.of(self.scenario, fresh_s=staleness.hold_after_s)
        self.roles = MocapRoles.from_scenario(self.scenario)
        arena = self.scenario.arena
        self.volume = FlightVolume(arena.width_m, arena.length_m)
        self.height_m = self.scenario.herder.flight_height_m
        self.phase = Phase.IDLE
        self.reason: str | None = None  # why it failed or was stopped, from the moment that was decided
        self.plan: Plan | None = None
        self.t0 = time.monotonic()
        self._stop_requested: str | None = None  # "stop" | "emergency"
        self._stop_event = asyncio.Event()
        self._loop: asyncio.AbstractEventLoop | None = None  # the loop the mission runs on (set by run())
        self.watchdog = SetpointWatchdog(link, timeout_s=link_settings.watchdog_timeout_s,
                                         hold_before_land_s=link_settings.hold_before_land_s,
                                         on_trip=self._on_watchdog_trip, on_land=self._on_watchdog_land)
        self.outcome: MissionOutcome | None = None
        self.last_sample: Sample | None = None
        self.samples_recorded = 0  # handed to the recorder: what the store holds plus what it counts as not stored
        self.latency_log: collections.deque[tuple[float, float]] = collections.deque(maxlen=100_000)
        # (setpoint instant, age of a body's latest sample then) at each tick, per body: the extrapolation's lead
        self.frame_age_log: collections.deque[tuple[float, float]] = collections.deque(maxlen=100_000)
        self.histograms = histograms  # the service's, cumulative over its missions (None: not kept)
        self._last_sent_s: float | None = None
        self.setpoint_timing = SetpointTiming()  # this mission's stream, for the live stream and the gauges
        self._stall_recorded = False

    # -- what the operator can do at any time --------------------------------------------------
    def stop(self) -> None:
        """Hold, then land."""
        self._request_stop("stop")

    def emergency_land(self) -> None:
        """Land now (also cuts short the hold of a failsafe or a stop)."""
        self._request_stop("emergency")

    def _request_stop(self, how: str) -> None:
        if self.outcome is not None:
            return
        if self._stop_requested != "emergency":
            self._stop_requested = how
        self._on_own_loop(self._stop_event.set)
        self._event("command", f"{'emergency land' if how == 'emergency' else 'stop'} requested")

    def _on_own_loop(self, fn) -> None:
        """``fn()`` on the mission's loop: the operator's commands come from the API's thread."""
        loop = self._loop
        try:
            here = asyncio.get_running_loop()
        except RuntimeError:
            here = None
        if loop is None or loop is here or loop.is_closed():
            fn()
        else:
            loop.call_soon_threadsafe(fn)

    # -- recording ---------------------------------------------------------------------------
    def now_s(self) -> float:
        return time.monotonic() - self.t0

    def _event(self, kind: str, message: str) -> None:
        event = Event(self.now_s(), now_wall(), self.phase.value, kind, message)
        self.recorder.event(event)
        log.info("[%s] %s: %s", self.phase.value, kind, message)

    def note(self, kind: str, message: str) -> None:
        """Record an event from outside the mission (the service: link lost or back)."""
        self._event(kind, message)

    def _enter(self, phase: Phase, message: str = "") -> None:
        self.phase = phase
        self._event("phase", message or phase.value)

    def _decide(self, phase: Phase, reason: str, *, failsafe_event: bool = True) -> None:
        """A failsafe or an abort is decided: its phase and reason now, and a ``failsafe`` event with the
        cause, before any command (the watchdog's comes from its own thread; it is told once)."""
        if self.reason == reason and self.phase == phase:
            return
        if self.reason is None:
            self.reason = reason
        self._enter(phase, reason)
        if failsafe_event:
            self._event("failsafe", reason)

    def _on_watchdog_trip(self, reason: str) -> None:
        # The watchdog's thread, before its HOLD: the API shows the reason at once, even with the loop stalled.
        self._decide(Phase.FAILSAFE, f"watchdog: {reason}")

    def _on_watchdog_land(self, error: str | None) -> None:
        if error:
            self._event("warning", f"watchdog: land failed: {error}")
        else:
            self._event("info", "watchdog: LAND sent")

    # -- the flight ------------------------------------------------------------------------
    async def run(self) -> MissionOutcome:
        self._loop = asyncio.get_running_loop()
        self.watchdog.start()
        try:
            await self._preflight()
            await self._take_off()
            await self._position()
            started = self.now_s()
            stuck = await self._herd()
            ended = self.now_s()
            self._enter(Phase.COMPLETE, "target within the goal tolerance")
            await self._fly_to_landing_spot()
            try:
                await self._land_and_disarm(hold_first=True)
            except VehicleLinkError as exc:
                raise MissionAborted(f"landing: {exc}", Phase.FAILSAFE, hold_s=0.0) from None
            self._enter(Phase.DONE)
            self.outcome = MissionOutcome(Phase.DONE, "completed", self.plan, started, ended, stuck)
        except _StopRequested:
            how = self._stop_requested
            reason = STOPPED_BY_OPERATOR if how == "stop" else EMERGENCY_LANDED
            await self._fail_safe(Phase.ABORTED, reason, rules.FAILSAFE_HOLD_S if how == "stop" else 0.0,
                                  failsafe_event=False)
        except MissionAborted as exc:
            hold_s = exc.hold_s if exc.hold_s is not None else (
                rules.FAILSAFE_HOLD_S if exc.phase == Phase.FAILSAFE else 0.0)
            await self._fail_safe(exc.phase, exc.reason, hold_s)
        except asyncio.CancelledError:
            self._decide(Phase.ABORTED, "mission task cancelled")
            if self.link.state.airborne:
                self.watchdog.trip("mission task cancelled")  # its thread holds, then lands: this task cannot
            self.outcome = MissionOutcome(Phase.ABORTED, "cancelled", self.plan)
            raise
        except MissingRigidBodyError as exc:  # renamed after the tick's health check (a MODELDEF lands any time)
            await self._fail_safe(Phase.FAILSAFE, f"mocap: {self._roles_problem() or exc}", rules.FAILSAFE_HOLD_S)
        except Exception as exc:  # a bug in the control path: fail safe, say what happened
            log.exception("mission failed")
            await self._fail_safe(Phase.FAILSAFE, f"internal error: {exc!r}", 0.0)
        finally:
            self.watchdog.stop()
        assert self.outcome is not None  # every way out of the flight above sets it
        return self.outcome

    def _check_stop(self) -> None:
        if self._stop_requested is not None:
            raise _StopRequested()

    async def _preflight(self) -> None:
        self._enter(Phase.PREFLIGHT)
        if not self.link.state.connected:
            raise MissionAborted(f"preflight: {self.link.lost_sentence()}")
        try:
            await self.mocap.wait_for_roles(self.roles, timeout_s=2.0)
        except (MissingRigidBodyError, TimeoutError) as exc:  # not defined / defined but never tracked
            raise MissionAborted(f"preflight: {exc}") from None
        stale = freshness_problems([name for _, name in self.roles.items()], self.mocap.bodies,
                                   self.staleness.hold_after_s, time.monotonic())
        if stale:
            raise MissionAborted(f"preflight: {'; '.join(stale)}")
        await self._hold_before_arming()
        deadline = time.monotonic() + 5.0
        while not self.link.state.armable:
            if time.monotonic() > deadline:
                raise MissionAborted("preflight: the vehicle reports it is not armable (check its health)")
            await asyncio.sleep(0.05)
        await self._learn_position_gains()
        try:
            self.plan = self.request.plan or self._plan_from_mocap()
        except (PlanningError, Invalid) as exc:
            raise MissionAborted(f"preflight: no plan: {exc.code}: {exc.message}") from None
        plan = self.plan
        try:
            check_not_at_goal(self.mocap.body(self.scenario.target.name).position_ned[:2], plan.trajectory.goal_m,
                              plan.trajectory.goal_tolerance_m)
        except PlanningError as exc:
            raise MissionAborted(f"preflight: {exc.code}: {exc.message}") from None
        mismatch = self.site.mismatch(self.scenario.target.name, planned_sheets(plan.obstacles),
                                      self.mocap.bodies, time.monotonic(), target_xy=plan.start_xy)
        if mismatch:
            raise MissionAborted(f"preflight: plan_stale: the plan does not match the live site: {mismatch.sentence()}")
        self._event("info", f"plan: {plan.trajectory.length_m:.2f} m in {plan.trajectory.duration_s:g} s, "
                            f"herder clearance {plan.herder_clearance.min_distance_m:.2f} m"
                    if plan.herder_clearance else "plan made")
        for warning in plan.warnings:
            self._event("warning", warning)

    async def _hold_before_arming(self) -> None:
        """A disarmed PX4 left in another mode (OFFBOARD after an offboard-loss failsafe, LAND) refuses to arm
        until it is switched to Hold (docs/vehicle-link.md, section 7): switch it."""
        state = self.link.state
        if state.armed or state.flight_mode in ("HOLD", "UNKNOWN"):
            return
        self._event("info", f"the vehicle is in {state.flight_mode}: switching it to Hold before arming")
        try:
            await self.link.hold()
        except VehicleLinkError as exc:
            raise MissionAborted(f"preflight: {exc}") from None
        await self._until(lambda: self.link.state.flight_mode == "HOLD", 3.0, "the vehicle did not switch to Hold")

    async def _learn_position_gains(self) -> None:
        """The herding law's feed-forward models the vehicle's position controller: take its gains from PX4.

        A vehicle tuned stiffer than PX4's defaults (MPC_XY_P 0.95, MPC_XY_VEL_P_ACC 1.8) would otherwise be
        fed forward too much acceleration and overshoot every correction (docs/vehicle-link.md, section 7).
        """
        position = await self.link.float_parameter("MPC_XY_P")
        velocity = await self.link.float_parameter("MPC_XY_VEL_P_ACC")
        if position is None or velocity is None or position <= 0 or velocity <= 0:
            return
        base = self.gains or ControllerGains()
        if (position, velocity) != (base.vehicle_position_gain_1_s, base.vehicle_velocity_gain_1_s):
            self.gains = dataclasses.replace(base, vehicle_position_gain_1_s=position,
                                             vehicle_velocity_gain_1_s=velocity)
            self._event("info", f"the vehicle's position controller: MPC_XY_P {position:g}, "
                                f"MPC_XY_VEL_P_ACC {velocity:g} (the herding law's feed-forward follows)")

    def _plan_from_mocap(self) -> Plan:
        """The scenario with the target and the obstacles where the mocap sees them now."""
        options = self.request.options
        scenario = options.applied_to(live_scenario(self.scenario, self.mocap.bodies))
        return plan_scenario(scenario, **options.planner_overrides())

    async def _take_off(self) -> None:
        """Arm and let PX4 climb to the herding height; done by :class:`gcs.rules.TakeoffDone` (offboard then
        flies the exact height)."""
        self._check_stop()
        self._enter(Phase.TAKEOFF, f"arming and climbing to {self.height_m:g} m")
        self._record_pose()  # where the sheets lay before the propellers turned
        try:
            await self.link.arm()
            await self.link.takeoff(self.height_m)
        except VehicleLinkError as exc:
            raise MissionAborted(f"take-off: {exc}") from None
        done = rules.TakeoffDone(self.height_m, self.link_settings.takeoff_tolerance_m)
        deadline = time.monotonic() + self.timings.takeoff_timeout_s
        while True:
            state = self.link.state
            height_m, climb_m_s = -float(state.position_ned[2]), -float(state.velocity_ned[2])
            in_air = state.landed_state in ("IN_AIR", "TAKING_OFF")  # PX4 says TAKING_OFF until its take-off ends
            if done.update(time.monotonic(), height_m, climb_m_s, in_air, state.flight_mode):
                self._event("info", f"take-off done at {height_m:.2f} m ({done.how}); offboard flies "
                                    f"the last {self.height_m - height_m:+.2f} m")
                return
            self._record_pose()
            self._check_stop()
            self._check_link()
            if time.monotonic() > deadline:
                raise MissionAborted(f"take-off: the herding height {self.height_m:g} m was not reached within "
                                     f"{self.timings.takeoff_timeout_s:g} s (at {height_m:.2f} m, "
                                     f"{state.flight_mode}, {state.landed_state})", Phase.FAILSAFE)
            await asyncio.sleep(0.02)

    async def _position(self) -> None:
        """Offboard, then fly to the approach point behind the target without disturbing it."""
        self._check_stop()
        self._enter(Phase.POSITIONING)
        here = self.link.state.position_ned.copy()
        try:
            await self.link.start_offboard(here)
        except VehicleLinkError as exc:
            self._check_link()
            raise MissionAborted(f"positioning: {exc}") from None
        self.watchdog.arm()
        controller = self._controller()
        deadline = time.monotonic() + self.timings.positioning_timeout_s
        approach = controller.initial_approach_state()
        async for tick_s in self._control_ticks():
            self._check_stop()
            self._check_health()
            target = self.mocap.body(self.scenario.target.name)
            herder = self.mocap.body(self.scenario.herder.name)
            target_ne, herder_ne = self._at_tick(target, tick_s), self._at_tick(herder, tick_s)
            obstacles = [self.mocap.body(o.name).position_ned[:2] for o in self.scenario.obstacles]
            # The controller routes the approach around every sheet (and the target) to the waiting
            # point at its approach speed, then creeps in along the approach line.
            approach, command = controller.approach(approach, tick_s - self.t0, herder_ne, target_ne, obstacles)
            await self._hand_off_at(tick_s)
            self._send(command.position_ned, command.velocity_ned, target, herder, None, state_at_s=tick_s)
            if controller.ready_to_herd(herder_ne, herder.velocity_ned[:2], target_ne):
                return
            if time.monotonic() > deadline:
                raise MissionAborted("positioning: the herder did not reach the approach point in time", Phase.FAILSAFE)
    async def _herd(self) -> bool:
        self._check_stop()
        controller = self._controller()
        state = controller.initial_state()
        trajectory = self._trajectory
        duration = trajectory.duration_s
        tolerance = trajectory.goal_tolerance_m
        goal = np.asarray(trajectory.goal_m)
        give_up = duration * self.timings.overtime_factor + 5.0
        self._enter(Phase.HERDING, f"herding for {duration:g} s along {trajectory.length_m:.2f} m")
        start = time.monotonic()
        stuck_reported = False
        end = rules.HerdingEnd(duration, (float(goal[0]), float(goal[1])), tolerance)
        async for tick_s in self._control_ticks():
            self._check_stop()
            self._check_health()
            t = tick_s - start
            target = self.mocap.body(self.scenario.target.name)
            herder = self.mocap.body(self.scenario.herder.name)
            target_ne, herder_ne = self._at_tick(target, tick_s), self._at_tick(herder, tick_s)
            obstacles = [self.mocap.body(o.name).position_ned[:2] for o in self.scenario.obstacles]
            state, command = controller.update(state, t, target_ne, target.velocity_ned[:2], herder_ne, obstacles)
            await self._hand_off_at(tick_s)
            self._send(command.position_ned, command.velocity_ned, target, herder, t, command, state_at_s=tick_s)
            if command.stuck and not stuck_reported:
                stuck_reported = True
                raise MissionAborted("herding: the target does not move even at breakaway distance "
                                     "(a sheet that cannot be started)", Phase.FAILSAFE)
            if end.done(t, target_ne, target.velocity_ned[:2]):
                return stuck_reported
            if t > give_up:
                raise MissionAborted(f"herding: the target is not within {tolerance:g} m of the goal "
                                     f"after {t:.0f} s", Phase.FAILSAFE)
            if self.now_s() > self.timeout_s:
                raise MissionAborted(f"mission timeout ({self.timeout_s:g} s)", Phase.FAILSAFE)
        raise MissionAborted("herding: the control ticks ended", Phase.FAILSAFE)

    async def _fly_to_landing_spot(self) -> None:
        """Offboard still, along a route around every sheet to a spot whose downwash reaches none of them
        (the target included): the scenario's ``herder.landing``, else the nearest such point of the floor."""
        sc = self.scenario
        controller = self._controller()
        # Chosen from where the herder would stop (it ends herding in motion, up to ~0.6 m/s), and with the
        # routes' margin (keep-out + route_margin_m), not the bare keep-out.
        herder_body = self.mocap.body(sc.herder.name)
        herder = controller.stop_point(herder_body.position_ned[:2], herder_body.velocity_ned[:2])
        sheets = [self.mocap.body(name).position_ned[:2] for name in (sc.target.name, *(o.name for o in sc.obstacles))]
        requested = None if sc.herder.landing is None else (sc.herder.landing.x_m, sc.herder.landing.y_m)
        spot, warning = rules.choose_landing_spot(herder, sheets, controller.route_clearance_m,
                                                  sc.arena.width_m, sc.arena.length_m, requested)
        if warning:
            self._event("warning", warning)
        self._event("info", f"flying to the landing spot ({spot[0]:.2f}, {spot[1]:.2f}) m")
        route = controller.initial_route_state()
        deadline = time.monotonic() + self.timings.landing_transit_timeout_s
        target_disk = [controller.sheet_disk(self.mocap.body(sc.target.name).position_ned[:2], "the target")]
        async for tick_s in self._control_ticks():
            self._check_stop()
            self._check_health(site=False)  # herding is over; the route keeps clear of the sheets where they lie
            target = self.mocap.body(sc.target.name)
            herder_body = self.mocap.body(sc.herder.name)
            herder_ne = self._at_tick(herder_body, tick_s)
            obstacles = [self.mocap.body(o.name).position_ned[:2] for o in sc.obstacles]
            route, command = controller.transit(route, tick_s - self.t0, herder_ne, spot, obstacles, target_disk)
            await self._hand_off_at(tick_s)
            self._send(command.position_ned, command.velocity_ned, target, herder_body, None, state_at_s=tick_s)
            arrived = rules.at_landing_spot(command.phase == "arrived", herder_ne, herder_body.velocity_ned[:2], spot)
            if arrived or time.monotonic() > deadline:
                if not arrived:
                    self._event("warning", "the herder did not reach the landing spot in time: landing where it is")
                return

    async def _control_ticks(self):
        """Yield the instant of each setpoint, on a fixed-rate clock of the control loop's own.

        Setpoints do not follow mocap frames: at 120 Hz mocap and 50 Hz setpoints, a frame-driven
        interval could only be 16.7 or 25 ms (p99 deviation 6 ms, measured in issue 13). Due times advance
        by exactly one period. Each is yielded :data:`COMPUTE_LEAD_S` ahead of time: the loop body reads
        the bodies extrapolated to the due instant (:meth:`_at_tick`), computes the setpoint, waits for the
        instant (:meth:`_hand_off_at`) and hands it over, so neither the latest frame's age (up to one mocap
        period) nor the controller's own time costs accuracy or shifts the interval. A tick more than a
        period late is not made up (the next one is due a period after it): a stall never becomes a burst.
        The loop body's :meth:`_check_health` says when the mocap is lost.
        """
        period = 1.0 / self.link_settings.setpoint_rate_hz
        due = time.monotonic() + COMPUTE_LEAD_S
        while True:
            delay = due - COMPUTE_LEAD_S - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
            now = time.monotonic()
            if now - due > period:  # late by more than a period: the clock starts again from now, once the
                await asyncio.sleep(0)  # loop has read what arrived meanwhile (the mocap's frames)
                due = time.monotonic() + COMPUTE_LEAD_S
            yield due
            due += period

    @staticmethod
    async def _hand_off_at(instant_s: float) -> None:
        """Wait for ``instant_s``: on the loop's timer to within a millisecond of it, then the rest in a
        plain sleep (the loop's timer is only as fine as a millisecond; nothing on this loop is more urgent
        than the setpoint it is about to send)."""
        remaining = instant_s - time.monotonic()
        if remaining > 0.0015:
            await asyncio.sleep(remaining - 0.001)
            remaining = instant_s - time.monotonic()
        if remaining > 0:
            time.sleep(remaining)

    def _at_tick(self, body: BodyState, tick_s: float) -> np.ndarray:
        """The body's horizontal position at ``tick_s``: its latest sample moved on by its velocity estimate
        for the sample's age (at most :data:`MAX_EXTRAPOLATION_S`: beyond it the mocap is late, and the
        staleness rules, not a guess, decide). The age is kept for the benchmarks (``frame_age_log``)."""
        age_s = tick_s - body.stamp_s
        self.frame_age_log.append((tick_s, age_s))
        lead_s = min(max(age_s, 0.0), MAX_EXTRAPOLATION_S)
        return np.array([body.position[0] + body.velocity[0] * lead_s, body.position[1] + body.velocity[1] * lead_s])

    @property
    def _trajectory(self) -> Trajectory:
        if self.plan is None:
            raise RuntimeError("no plan yet: the planning step comes before positioning and herding")
        return self.plan.trajectory

    def _controller(self) -> HerdingController:
        lower, upper = self.volume.lower_ned, self.volume.upper_ned  # routes stay over the flight volume
        bounds = Bounds(float(lower[0]), float(lower[1]), float(upper[0]), float(upper[1]))
        radius = self.scenario.herder.disturbance_radius_m  # and the extra room the plan found
        radius = radius if self.plan is None else self.plan.herder_keep_out_radius_m(radius)
        return HerdingController(self._trajectory, flight_height_m=self.height_m, gains=self.gains,
                                 route_bounds=bounds, disturbance_radius_m=radius)

    def _send(self, position_ned, velocity_ned, target, herder, herding_t, command=None, *,
              state_at_s: float | None = None) -> None:
        """Hand one setpoint to MAVSDK, feed the watchdog, record it. ``state_at_s``: the instant the controller's
        inputs were extrapolated to (its tick); the control latency is from it to the hand-off."""
        position, clamped = self.volume.clamp(position_ned)
        if clamped:
            log.debug("setpoint %s clamped to the flight volume", position_ned)
        velocity = clamp_velocity(velocity_ned, rules.MAX_FEEDFORWARD_M_S)
        try:
            sent = self.link.send_setpoint(position, velocity)
        except VehicleLinkError:
            self._check_link()
            raise
        self.watchdog.feed()
        if state_at_s is not None:
            # the state's instant -> setpoint handed to MAVSDK, for bench/control_loop.py and /metrics
            self.latency_log.append((state_at_s, sent.sent_s))
        if self.histograms is not None:
            self.histograms.observe_setpoint(sent.sent_s, self._last_sent_s, state_at_s)
        interval = None if self._last_sent_s is None else sent.sent_s - self._last_sent_s
        self.setpoint_timing.observe(sent.sent_s, interval)
        self._last_sent_s = sent.sent_s
        self._record(target, herder, position, herding_t, command, setpoint_interval_s=interval)

    def _record_stall(self) -> None:
        """Once the watchdog has cut the stream short: the interval that ended it (last setpoint to the trip),
        into the record, the histograms and the mission's timing, so the stall shows where it happened."""
        tripped_at = self.watchdog.tripped_at
        if tripped_at is None or self._last_sent_s is None or self._stall_recorded:
            return
        self._stall_recorded = True
        stall = max(0.0, tripped_at - self._last_sent_s)
        if self.histograms is not None:
            self.histograms.observe_stall(stall)
        self.setpoint_timing.observe(None, stall)
        self._record_pose(setpoint_interval_s=stall)

    def _record(self, target, herder, setpoint_ned, herding_t, command=None, *,
                setpoint_interval_s: float | None = None) -> None:
        state = self.link.state
        sample = Sample(
            t_s=self.now_s(), herding_t_s=herding_t, phase=self.phase.value,
            target_ned=_floats3(target.position_ned),
            desired_target_ne=None if command is None else _floats2(command.desired_target_xy),
            herder_ned=_floats3(herder.position_ned),
            setpoint_ned=None if setpoint_ned is None else _floats3(setpoint_ned),
            flight_mode=state.flight_mode, armed=bool(state.armed),
            obstacles_ned={o.name: _floats3(self.mocap.body(o.name).position_ned) for o in self.scenario.obstacles},
            target_tracked=target.tracking_valid, herder_tracked=herder.tracking_valid,
            standoff_m=None if command is None else float(command.standoff_m),
            push_gain=None if command is None else float(command.push_gain), setpoint_interval_s=setpoint_interval_s)
        self.last_sample = sample
        self.samples_recorded += 1
        self.recorder.sample(sample)

    def _record_pose(self, setpoint_interval_s: float | None = None) -> None:
        """A sample without a setpoint, while PX4 flies itself (take-off, landing); none if a body is gone."""
        try:
            self._record(self.mocap.body(self.scenario.target.name), self.mocap.body(self.scenario.herder.name),
                         None, None, setpoint_interval_s=setpoint_interval_s)
        except MissingRigidBodyError:
            pass

    async def _until(self, predicate, timeout_s: float, failure: str) -> None:
        """Wait (sampling the flight) until ``predicate()``; a stop, a lost link or ``timeout_s`` ends it."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            self._check_stop()
            self._check_link()
            if time.monotonic() > deadline:
                raise MissionAborted(f"{failure} within {timeout_s:g} s", Phase.FAILSAFE)
            self._record_pose()
            await asyncio.sleep(0.02)

    def _check_link(self) -> None:
        """The link is lost: nothing the mission sends can arrive (PX4's offboard-loss failsafe flies it)."""
        if not self.link.state.connected:
            raise MissionAborted(self.link.lost_sentence())

    def _roles_problem(self) -> str | None:
        """A body renamed or removed in Motive mid-flight, by its role: say which, never re-map it by id."""
        try:
            self.mocap.resolve_roles(self.roles)
        except MissingRigidBodyError as exc:
            return str(exc)
        return None

    def _check_health(self, *, site: bool = True) -> None:
        """Raise :class:`MissionAborted` on a watchdog trip, a lost link, a body renamed or unseen, and (with
        ``site``) a sheet moved from where the plan has it or one the plan lacks."""
        if self.watchdog.tripped_at is not None:
            raise MissionAborted(f"watchdog: {self.watchdog.trip_reason}", Phase.FAILSAFE)
        self._check_link()
        frame_age_s = self.mocap.frame_age_s()
        if frame_age_s > self.staleness.hold_after_s:  # land once unseen land_after_s
            raise MissionAborted(f"mocap lost: no frame for {self.staleness.hold_after_s:g} s", Phase.FAILSAFE,
                                 hold_s=max(0.0, self.staleness.land_after_s - frame_age_s))
        problem = self._roles_problem()
        if problem:
            raise MissionAborted(f"mocap: {problem}", Phase.FAILSAFE)
        now = time.monotonic()
        for name in (self.scenario.herder.name, self.scenario.target.name):
            body = self.mocap.body(name)
            age = body.age_s(now)
            if age > self.staleness.hold_after_s:
                raise MissionAborted(f"mocap lost {name} for {age:.2f} s ({body.why_stale()})", Phase.FAILSAFE,
                                     hold_s=max(0.0, self.staleness.land_after_s - age))
        if site and self.plan is not None:  # a sheet moved (by the herder, a draught, a hand) or put down
            changed = self.site.mismatch(self.scenario.target.name, planned_sheets(self.plan.obstacles),
                                         self.mocap.bodies, now)
            if changed:
                raise MissionAborted(f"site changed: {changed.sentence()} (limit {self.site.tolerance_m:g} m): "
                                     "held, then landed; make a new plan for the site as it is", Phase.FAILSAFE)

    # -- getting down ----------------------------------------------------------------------
    async def _land_and_disarm(self, hold_first: bool = False, send_land: bool = True) -> str:
        """The landing as its own phase: (HOLD first,) LAND (unless the watchdog sent it), then wait for the
        disarm, sampling the flight down. Says how it ended; a refused or unanswered LAND raises."""
        self._enter(Phase.LANDING)
        self.watchdog.disarm()
        if hold_first:
            try:
                await self.link.stop_offboard()
            except VehicleLinkError as exc:
                self._event("warning", f"hold before landing: {exc}")
        if send_land:
            await self.link.land()
        deadline = time.monotonic() + self.timings.landing_timeout_s
        while time.monotonic() < deadline:
            state = self.link.state
            if not state.connected:
                return f"the link was lost while landing ({self.link.lost_sentence()})"
            if state.armed is False:
                return "landed and disarmed"
            self._record_pose()
            await asyncio.sleep(0.05)
        self._event("warning", "still armed after landing; disarming")
        try:
            await self.link.disarm()
        except VehicleLinkError as exc:
            self._event("warning", f"disarm: {exc}")
            return f"still armed after landing: {exc}"
        return "landed; disarmed by the mission"

    async def _fail_safe(self, phase: Phase, reason: str, hold_s: float, *, failsafe_event: bool = True) -> None:
        """Say why at once (phase, reason, ``failsafe`` event), then get the vehicle down: the mission's own
        HOLD and LAND, or the watchdog's when the watchdog tripped first (one owner per failsafe)."""
        self._decide(phase, reason, failsafe_event=failsafe_event)
        self._record_stall()
        if self.watchdog.disarm():
            down = await self._hold_then_land(hold_s)
        else:
            down = await self._follow_watchdog_landing()
        self.outcome = MissionOutcome(phase, self.reason or reason, self.plan)
        if down is not None:
            self._enter(phase, f"{self.reason}; {down}")

    async def _hold_then_land(self, hold_s: float) -> str | None:
        """HOLD (leave offboard: PX4 brakes and holds, MAVSDK stops re-sending), hold ``hold_s`` (an emergency
        land cuts it short), then the landing. None when there is nothing to bring down."""
        state = self.link.state
        if not state.connected:
            return None if state.lost_s is None else "no command sent: the link is lost"
        if not state.airborne:
            return None
        try:
            await self.link.stop_offboard()
        except VehicleLinkError as exc:
            self._event("warning", f"hold: {exc}")
        deadline = time.monotonic() + hold_s
        while time.monotonic() < deadline and self._stop_requested != "emergency" and self.link.state.connected:
            self._record_pose()
            await asyncio.sleep(0.05)
        try:
            return await self._land_and_disarm()
        except VehicleLinkError as exc:
            self._event("warning", f"landing: {exc}")
            return f"not landed: {exc}"

    async def _follow_watchdog_landing(self) -> str:
        """The watchdog tripped first: its thread holds and lands; record the hold, then the landing phase."""
        deadline = time.monotonic() + self.watchdog.hold_before_land_s + self.link_settings.command_timeout_s + 1.0
        while self.watchdog.land_sent_at is None and time.monotonic() < deadline:
            self._record_pose()
            await asyncio.sleep(0.05)
        if self.watchdog.land_sent_at is None:
            return "the watchdog did not send LAND in time"
        return await self._land_and_disarm(send_land=False)


class _StopRequested(Exception):
    pass


def _floats2(v) -> tuple[float, float]:
    return (float(v[0]), float(v[1]))


def _floats3(v) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))
