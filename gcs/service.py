# Over 600 lines: the one facade the API and the tools use (lifecycle, commands, snapshots, the record, the
# store's health); the mission, the plans and the control loop are modules of their own.
"""The herding service: one vehicle link, one mocap client, at most one mission at a time.

``HerdingService`` owns the long-lived parts and hands each mission to :class:`~gcs.mission.Mission`.
The REST API and ``herd demo`` are thin layers over it. The mocap client, the vehicle link and every
mission run on the service's control loop, an event loop in a thread of its own
(:class:`~gcs.control_loop.ControlLoop`): a caller's loop (uvicorn's) hands commands over and reads
snapshots, and no request it serves, however heavy, runs on the control loop. Lifecycle: ``await start()`` (mocap first,
then the vehicle, each with a clear error), missions, ``await stop()`` (a running mission is stopped:
hold, then land; every recorder is flushed).

What a caller may do, and all the REST API does:

* commands: :meth:`~HerdingService.plan`, :meth:`~HerdingService.start_planned`,
  :meth:`~HerdingService.plan_and_start` (or :meth:`~HerdingService.start_mission` with a request),
  :meth:`~HerdingService.stop_mission`, :meth:`~HerdingService.abort_mission`,
  :meth:`~HerdingService.land_now`, :meth:`~HerdingService.reset_sim` (with a simulator's
  :class:`~gcs.sim_control.SimControl` only); a refusal is a :class:`gcs.errors.ServiceError`;
* snapshots (:mod:`gcs.snapshots`): :meth:`~HerdingService.health`, :meth:`~HerdingService.vehicle_state`,
  :meth:`~HerdingService.mocap_view`, :meth:`~HerdingService.progress`, :meth:`~HerdingService.figures`,
  :meth:`~HerdingService.plan_summaries`, :meth:`~HerdingService.current_plan`;
* the record: :meth:`~HerdingService.mission_summaries`, :meth:`~HerdingService.mission_summary`,
  :meth:`~HerdingService.score`, :meth:`~HerdingService.export`, and :attr:`~HerdingService.site`,
  :meth:`~HerdingService.stored_plan`.

Recording: by default every mission is recorded into the telemetry store of the data directory
(``settings.data_dir / "herding.sqlite3"``, opened at construction, which also marks missions a
killed service left open as ``interrupted``) through a :class:`~telemetry.recording.recorder.StoreRecorder`;
mission ids are the store's. Pass ``store=`` to use another store, or ``recorder_factory=`` to
record elsewhere (ids then count from 1 in this process).

The store may fail; the vehicle never waits for it. A store that cannot be opened leaves the service
up (land works, health says why); :meth:`~HerdingService.store_status` is the store's condition
(health problems and metrics come from it); a mission is refused with
:class:`~gcs.errors.Unavailable` while the store is failing, has an ended mission's outcome still to
take, or has less free space than the mission's telemetry needs (the rule:
:func:`telemetry.recording.faults.space_needed_bytes`); and a mission whose outcome the store has not
taken yet is told from memory, never as running.
"""
from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import copy
import functools
import itertools
import logging
import sqlite3
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from gcs.config import Profile, ServiceSettings
from gcs.control_loop import ControlLoop, freeze_heap
from gcs.controller import ControllerGains
from gcs.errors import Conflict, Invalid, MissionConflict, NotFound, Unavailable
from gcs.forwarding import MocapForwarder
from gcs.link import VehicleLink, VehicleLinkError, VehicleState
from gcs.metrics import ControlHistograms
from gcs.mission import Mission, MissionOutcome, MissionRequest, MissionTimings, Phase
from gcs.plans import (
    MEDIA_TYPE,
    CostMapFormat,
    PlanBook,
    PlanCache,
    PlannerPool,
    PlanOptions,
    PlanSource,
    StoredPlan,
    cost_map_format,
    render_cost_map,
    render_plan_plot,
)
from gcs.sim_control import SimControl, SimControlError
from gcs.site import (
    SiteCheck,
    freshness_problems,
    live_scenario,
    load_site,
    missing_bodies,
    moved_sheets,
    planned_sheets,
    site_body_names,
    stale_bodies,
)
from gcs.snapshots import (
    ControlFigures,
    Health,
    MissionProgress,
    MissionSummary,
    MocapView,
    PlanSummary,
    ServiceFigures,
    StoreStatus,
    outcome_label,
    summary_of_row,
)
from gcs.workers import WorkerPool
from planning.planner import Plan, check_not_at_goal
from planning.scenario import Scenario
from telemetry.mocap.client import MocapClient
from telemetry.recording.exports import ExportFormat, export_mission, iter_json_document
from telemetry.recording.faults import FaultKind, StoreFault, free_bytes, space_needed_bytes
from telemetry.recording.recorder import StoreRecorder
from telemetry.recording.records import Event, Recorder
from telemetry.recording.score import Score, desired_from_trajectory, score_samples
from telemetry.recording.store import (
    MissionRow,
    StoreUnavailable,
    TelemetryStore,
    store_files_bytes,
    store_path,
)

log = logging.getLogger(__name__)
__all__ = ["HerdingService", "MissionConflict", "MissionRecord"]


@dataclass
class MissionRecord:
    id: int
    request: MissionRequest
    mission: Mission
    recorder: Recorder
    task: asyncio.Future  # the mission's end, awaitable on the loop that started it
    future: concurrent.futures.Future  # the same, as the control loop's task sees it (any thread may ask)
    started_wall: float = field(default_factory=time.time)
    ended_wall: float | None = None  # when the mission task ended

    @property
    def phase(self) -> Phase:
        return self.mission.phase

    @property
    def outcome(self) -> MissionOutcome | None:
        return self.mission.outcome

    @property
    def running(self) -> bool:
        return not self.future.done()

    @property
    def outcome_in_store(self) -> bool:
        """Whether the store has this mission's end; until then the record is what tells it (a recorder
        that writes no store: always)."""
        return bool(getattr(self.recorder, "outcome_stored", True))

    @property
    def told_from_memory(self) -> bool:
        """A running mission, or one whose outcome the store has not taken yet, is told from this record."""
        return self.running or not self.outcome_in_store

    def samples_not_stored(self) -> int:
        dropped = getattr(self.recorder, "dropped", None)  # a StoreRecorder's; a memory recorder keeps all
        return int(dropped()) if callable(dropped) else 0

    def store_fault(self) -> StoreFault | None:
        fault = getattr(self.recorder, "fault", None)
        return fault() if callable(fault) else None

    def write_errors_by_kind(self) -> dict[str, int]:
        by_kind = getattr(self.recorder, "write_errors_by_kind", None)
        return by_kind() if callable(by_kind) else {}

    @property
    def plan_id(self) -> int | None:
        """The plan store's id of the plan this mission flies (None: it planned for itself)."""
        return self.request.plan_id

    def _kept_events(self) -> Sequence[Event]:
        """The events the recorder keeps in memory, in order (a recorder without such a list: none)."""
        return getattr(self.recorder, "events", ())

    def summary(self, with_events: bool = False) -> MissionSummary:
        outcome = self.outcome  # the reason is the mission's from the moment it decided, before the landing
        return MissionSummary(id=self.id, name=self.request.scenario.name, phase=self.phase.value,
                              running=self.running, reason=self.mission.reason if outcome is None else outcome.reason,
                              plan_id=self.plan_id, started_wall=self.started_wall, ended_wall=self.ended_wall,
                              samples_dropped=self.samples_not_stored(),
                              events=tuple(self._kept_events()) if with_events else ())

    def progress(self, events_seen: int) -> MissionProgress:
        # one slice, then its length: the watchdog thread may add an event at any moment
        new_events = tuple(self._kept_events()[events_seen:])
        return MissionProgress(id=self.id, plan_id=self.plan_id, phase=self.phase.value, running=self.running,
                               last_sample=self.mission.last_sample, new_events=new_events,
                               events_seen=events_seen + len(new_events),
                               setpoints=self.mission.setpoint_timing.snapshot())

    def control_figures(self) -> ControlFigures:
        queue_depth = getattr(self.recorder, "queue_depth", None)  # a StoreRecorder's; a memory recorder has none
        return ControlFigures.measure(self.mission.latency_log, None if queue_depth is None else queue_depth(),
                                      self.mission.setpoint_timing.snapshot())


class HerdingService:
    def __init__(self, settings: ServiceSettings, *, profile: Profile | None = None,
                 recorder_factory: Callable[[int, MissionRequest], Recorder] | None = None,
                 gains: ControllerGains | None = None, store: TelemetryStore | None = None,
                 site: Scenario | None = None, sim_control: SimControl | None = None) -> None:
        self.settings = settings
        self.sim_control = sim_control  # the simulator's own controls, when the service flies against one
        self._site = site
        self.plan_cache = PlanCache(settings.plan_cache_root)
        self.plans = PlanBook(settings.plan_store_max_bytes, held=self._held_plan_ids)
        self.planner = PlannerPool(self.plan_cache)
        # Cost maps, plots, exports, replays and scores of running missions are made here, off the event loops
        # (seconds of numpy, matplotlib or row-by-row Python would hold the interpreter lock the control loop needs).
        self.renders = WorkerPool("renderer")
        self.profile = profile or settings.active
        # Mocap, the vehicle link and every mission run on the control loop's own thread (gcs.control_loop):
        # no request the API serves shares their event loop.
        self.control = ControlLoop(nice=settings.control_nice, realtime_priority=settings.control_realtime_priority)
        self.link = VehicleLink(self.profile.vehicle)
        self.mocap = MocapClient(self.profile.mocap)
        self.recorder_factory = recorder_factory
        self._store = store
        self._own_store = False
        self._store_fault: StoreFault | None = None  # opening the store or writing a mission row failed
        self._store_errors: collections.Counter[str] = collections.Counter()  # those failures, by kind
        self._forgotten_not_stored = 0  # samples not stored by missions no longer in self.missions
        self._forgotten_errors: collections.Counter[str] = collections.Counter()
        if recorder_factory is None and store is None:
            self._own_store = True
            try:
                self._store = self._open_store()
            except Unavailable as exc:  # the service still comes up: land works, health and 503s say why
                log.error("%s", exc.message)
            if self._store is not None and self._store.recovered:
                log.warning("missions %s were left open by a service that stopped without ending them: marked "
                            "interrupted", self._store.recovered)
        self.gains = gains
        self.histograms = ControlHistograms()  # every mission's setpoints, for /metrics
        self.missions: dict[int, MissionRecord] = {}
        self._ids = itertools.count(1)
        self._forward_task: asyncio.Task | None = None
        self.forwarder = MocapForwarder(self.link, self.mocap, self.profile.vehicle, self._forwarded_body)
        self._connector: asyncio.Task | None = None
        self._lock = asyncio.Lock()
        self._problems: dict[str, str] = {}
        # Service-level happenings a lab wants to see (link lost and back), newest last.
        self.events: collections.deque[tuple[float, str]] = collections.deque(maxlen=200)
        self.link.on_connection_change = self._on_link_change

    async def start(self) -> None:
        """Connect mocap, then the vehicle, on the control loop; raise (with a clear message) if either is not
        there (a mocap that did not answer is stopped again, so ``start()`` may simply be called again)."""
        await self.control.call(self._connect)

    async def start_mocap(self) -> None:
        """Connect the mocap alone, on the control loop (a service that flies nothing: tests, a site survey)."""
        await self.control.call(self._start_mocap)

    async def _connect(self) -> None:
        try:
            await self._start_mocap()
        except BaseException:
            await self.mocap.stop()
            raise
        await self._start_link()
        self._start_forwarding()

    async def start_in_background(self, retry_s: float = 2.0) -> None:
        """For a long-running server: keep trying to reach mocap and the vehicle; ``problems`` says why not yet."""
        def spawn() -> None:
            self._connector = asyncio.create_task(self._keep_connecting(retry_s), name="connector")

        await self.control.run(spawn)

    async def _keep_connecting(self, retry_s: float) -> None:
        """Mocap and the vehicle are tried independently: either may come up first."""
        mocap = asyncio.create_task(self._retry("mocap", self._start_mocap, lambda: self.mocap.started,
                                                self.mocap.stop, retry_s))
        link = asyncio.create_task(self._retry("vehicle", self._start_link, lambda: self.link.state.connected,
                                               self.link.close, retry_s))
        try:
            await asyncio.gather(mocap, link)
        finally:
            mocap.cancel()
            link.cancel()
        self._start_forwarding()

    async def _retry(self, what: str, start, is_up, clean_up, retry_s: float) -> None:
        while not is_up():
            try:
                await start()
                self._problems.pop(what, None)
            except Exception as exc:  # ConnectionError, VehicleLinkError: report, retry
                self._problems[what] = f"{what}: {exc}"
                log.warning("%s not connected yet: %s; retrying in %g s", what, exc, retry_s)
                await clean_up()
                await asyncio.sleep(retry_s)

    @property
    def problems(self) -> list[str]:
        return list(self._problems.values())

    async def _start_mocap(self) -> None:
        await self.mocap.start()

    @property
    def mocap_connected(self) -> bool:
        """Frames are arriving: the client is started and its latest frame is younger than ``hold_after_s``
        (not "the handshake once succeeded": a dead server turns this false within that time)."""
        return self.mocap.started and self.mocap.frame_age_s() <= self.profile.staleness.hold_after_s

    def _mocap_problems(self, now_s: float) -> list[str]:
        """The mocap link and the site's bodies, in words (empty: every site body is fresh)."""
        mocap = self.mocap
        if not mocap.started:
            return [] if "mocap" in self._problems else ["mocap not connected: no model definitions or frames yet"]
        problems = []
        if mocap.problem is not None:  # SERVERINFO and MODELDEF came, frames never did: the client says why
            problems.append(mocap.problem)
        elif not self.mocap_connected:
            s, age_s = mocap.settings, mocap.frame_age_s(now_s)
            since = f"for {age_s:.1f} s" if age_s < float("inf") else "yet"
            problems.append(f"mocap: no frame from {s.server_host}:{s.command_port} {since}")
        limit_s = self.profile.staleness.hold_after_s
        return problems + freshness_problems(site_body_names(self.site), mocap.bodies, limit_s, now_s)

    async def _start_link(self) -> None:
        await self.link.connect()

    def _start_forwarding(self) -> None:
        if self.profile.vehicle.forward_mocap and self._forward_task is None:
            self._forward_task = asyncio.create_task(self.forwarder.run(), name="mocap-forward")

    async def stop(self) -> None:
        active = self.active_mission()
        if active is not None:
            active.mission.stop()
            try:
                await asyncio.wait_for(asyncio.shield(active.task), 30.0)
            except (TimeoutError, Exception):
                active.task.cancel()
        await self._on_control(self._disconnect)
        self.control.close()
        self.planner.close()
        self.renders.close()
        self.plans.close()
        self.plan_cache.close()
        await self.close_recorders()

    async def _disconnect(self) -> None:
        for task in (self._forward_task, self._connector):
            if task is not None:
                task.cancel()
                try:
                    await task
                except (asyncio.CancelledError, Exception):
                    pass
        await self.link.close()
        await self.mocap.stop()

    async def _on_control(self, fn, *args):
        """``await fn(*args)`` on the control loop; on the caller's own loop when the control loop never ran
        (a caller that started a part itself, e.g. a test's mocap client alone)."""
        if self.control.running:
            return await self.control.call(fn, *args)
        return await fn(*args)

    def _open_store(self) -> TelemetryStore:
        """Open the data directory's store; :class:`~gcs.errors.Unavailable` (kept for health) if it cannot."""
        path = store_path(self.settings.data_dir)
        try:
            store = TelemetryStore(path)
        except StoreUnavailable as exc:
            self._note_store_fault(exc.fault)
            raise Unavailable("telemetry_store_unavailable", f"telemetry store: {exc}", kind=exc.fault.kind.value) \
                from None
        self._store_fault = None
        return store

    def _note_store_fault(self, fault: StoreFault) -> None:
        self._store_errors[fault.kind.value] += 1
        if self._store_fault is None or self._store_fault.kind is not fault.kind:
            self._store_fault = fault

    async def close_recorders(self) -> None:
        """Flush and close every mission's recorder (writer threads), then the service's own store."""
        for record in list(self.missions.values()):
            close = getattr(record.recorder, "close", None)
            if callable(close):
                await asyncio.to_thread(close)
        if self._own_store and self._store is not None:
            self._store.close()
            self._store = None

    @property
    def store(self) -> TelemetryStore | None:
        """The telemetry store missions are recorded into (None with a custom ``recorder_factory``);
        opened again when it was closed or could not be opened (:class:`~gcs.errors.Unavailable` if it
        still cannot)."""
        if self._store is None and self._own_store:
            self._store = self._open_store()
        return self._store

    def store_status(self, n_sheets: int | None = None) -> StoreStatus | None:
        """The store's condition now (None when recording elsewhere); the space rule for ``n_sheets``
        untargeted sheets (default: the site's)."""
        if not self._own_store and self._store is None:
            return None
        path = store_path(self.settings.data_dir) if self._store is None else self._store.path
        records = sorted(self.missions.values(), key=lambda r: r.id)
        fault, fault_mission = self._store_fault, None
        for record in records:  # the newest failing writer says most about the store now
            current = record.store_fault()
            if current is not None:
                fault, fault_mission = current, record.id
        shown = next((r for r in records if r.id == fault_mission), records[-1] if records else None)
        errors = collections.Counter(self._store_errors) + self._forgotten_errors
        for record in records:
            errors.update(record.write_errors_by_kind())
        rate_hz = self.profile.vehicle.setpoint_rate_hz
        # samples come at most at the setpoint rate until herding ends (by the time limit), then while landing
        time_limit_s = self.settings.mission_timeout_s + MissionTimings().landing_timeout_s
        if n_sheets is None:
            n_sheets = len(self.site.obstacles)
        try:
            free: int | None = free_bytes(path.parent)
        except OSError:
            free = None
        return StoreStatus(
            path=str(path), fault=fault, fault_mission=fault_mission,
            samples_not_stored=0 if shown is None else shown.samples_not_stored(),
            samples_not_stored_total=self._forgotten_not_stored + sum(r.samples_not_stored() for r in records),
            write_errors={kind.value: errors.get(kind.value, 0) for kind in FaultKind},
            # an ending writer takes a moment to store the outcome and score; pending is what the store refused
            outcomes_pending=tuple(r.id for r in records if not r.running and not r.outcome_in_store
                                   and r.store_fault() is not None),
            free_bytes=free, needed_bytes=space_needed_bytes(rate_hz, time_limit_s, n_sheets),
            wal_bytes=store_files_bytes(path)["wal"], rate_hz=rate_hz, time_limit_s=time_limit_s)

    def _refuse_without_store(self, scenario: Scenario) -> None:
        """:class:`~gcs.errors.Unavailable` when this mission's telemetry could not be stored: the store is
        failing now, still has an ended mission's outcome to take, or has less room than the rule asks."""
        if self._own_store and self._store is None:
            self._store = self._open_store()  # or Unavailable with the reason
        status = self.store_status(len(scenario.obstacles))
        if status is None:
            return
        if status.fault is not None and status.fault_mission is not None or status.outcomes_pending:
            raise Unavailable("telemetry_store_unavailable",
                              "; ".join(status.problems()) + ": no mission starts until the store takes writes "
                              "again (free space, or fix the data directory), then start again",
                              kind=None if status.fault is None else status.fault.kind.value,
                              mission_id=status.fault_mission, samples_not_stored=status.samples_not_stored,
                              outcomes_pending=list(status.outcomes_pending))
        if not status.room:
            raise Unavailable("telemetry_store_low_space",
                              "; ".join(status.problems()) + ": the mission is not started",
                              free_bytes=status.free_bytes, needed_bytes=status.needed_bytes)

    def _on_link_change(self, connected: bool) -> None:
        message = "vehicle link back (reconnected)" if connected else "vehicle link lost (no heartbeat)"
        if not connected:
            self.forwarder.link_lost()
        self.events.append((time.time(), message))
        log.warning("%s", message)
        active = self.active_mission()
        if active is not None:  # the mission records its own failsafe when it sees the loss
            active.mission.note("warning" if not connected else "info", message)

    def active_mission(self) -> MissionRecord | None:
        for record in self.missions.values():
            if record.running:
                return record
        return None

    async def start_mission(self, request: MissionRequest) -> MissionRecord:
        """Start a mission; :class:`MissionConflict` if one is running (exactly one wins a race); a vehicle
        already airborne is refused unless the request acknowledges it (:meth:`_refuse_airborne`)."""
        async with self._lock:
            self._refuse_while_running()
            self._refuse_without_store(request.scenario)
            await self._refuse_airborne(request.acknowledge_airborne)
            mission_id, recorder = self._new_recorder(request)
            mission = Mission(self.link, self.mocap, request, recorder, link_settings=self.profile.vehicle,
                              staleness=self.profile.staleness, timeout_s=self.settings.mission_timeout_s,
                              gains=self.gains, histograms=self.histograms, site=self.site_check)
            follow = getattr(recorder, "follow", None)
            if callable(follow):
                follow(mission)  # the recorder stores the plan once the mission has made it
            self._forget_old_missions()
            freeze_heap()  # on the ground, before the flight: no full collection pauses the control thread
            future = self.control.spawn(mission.run())  # the control loop's task, never this loop's
            record = MissionRecord(mission_id, request, mission, recorder, asyncio.wrap_future(future), future)
            future.add_done_callback(functools.partial(_finish_recording, record))
            self.missions[mission_id] = record
            return record

    def _new_recorder(self, request: MissionRequest) -> tuple[int, Recorder]:
        """A mission id and its recorder: a store row and a StoreRecorder, unless a factory was given.

        Opening the StoreRecorder waits for its writer thread to open the database (milliseconds),
        once per mission start; the recorder itself never blocks the control loop.
        """
        if self.recorder_factory is not None:
            mission_id = next(self._ids)
            return mission_id, self.recorder_factory(mission_id, request)
        store = self.store
        if store is None:
            raise RuntimeError("the service's telemetry store is closed: start a new service")
        try:
            mission_id = store.create_mission(request.store_entry())
        except StoreUnavailable as exc:
            self._note_store_fault(exc.fault)
            raise Unavailable("telemetry_store_unavailable", f"{exc}: the mission is not started; free space or "
                              "fix the data directory, then start again", kind=exc.fault.kind.value) from None
        try:
            recorder = StoreRecorder(store.path, mission_id)
        except StoreUnavailable as exc:
            self._note_store_fault(exc.fault)
            try:
                store.end_mission(mission_id, "aborted", f"not started: {exc}", score=False)
            except Exception:  # the same store: it may refuse this too; the next open marks it interrupted
                pass
            raise Unavailable("telemetry_store_unavailable", f"{exc}: the mission is not started",
                              kind=exc.fault.kind.value) from None
        self._store_fault = None  # the store took a mission row and opened for its writer
        return mission_id, recorder

    KEEP_FINISHED = 20  # finished missions kept in memory (all of them are in the store)

    def _forget_old_missions(self) -> None:
        """Keep the newest finished missions; never one whose outcome the store has not taken yet."""
        finished = [m for m in self.missions.values() if not m.told_from_memory]
        for record in finished[:-self.KEEP_FINISHED] if len(finished) > self.KEEP_FINISHED else []:
            self._forgotten_not_stored += record.samples_not_stored()
            self._forgotten_errors.update(record.write_errors_by_kind())
            del self.missions[record.id]

    def _refuse_while_running(self) -> None:
        active = self.active_mission()
        if active is not None:
            raise MissionConflict(active.id, f"mission {active.id} is running; stop it first")

    STATE_WAIT_S = 3.0  # a start right after the link came up waits this long for the vehicle's state

    async def _refuse_airborne(self, acknowledged: bool) -> None:
        """:class:`~gcs.errors.Conflict` ``vehicle_airborne`` when the vehicle is armed or in the air with no
        mission (a killed service left it so, or a pilot flies it), unless ``acknowledged``; and
        ``vehicle_state_unknown`` when the connected vehicle has not told its state within
        ``STATE_WAIT_S``. A vehicle that is not connected is left to the mission's preflight."""
        state = self.link.state
        deadline = time.monotonic() + self.STATE_WAIT_S
        while state.connected and not state.known and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
            state = self.link.state
        if not state.connected:
            return
        if not state.known:
            raise Conflict("vehicle_state_unknown", f"the vehicle has not told whether it is armed or in the air "
                                                    f"within {self.STATE_WAIT_S:g} s of connecting; try again")
        if state.airborne and not acknowledged:
            raise Conflict("vehicle_airborne", f"{AIRBORNE_PROBLEM} ({_vehicle_words(state)}); to fly a mission "
                                               "from where it is, start again with acknowledge_airborne: true",
                           armed=state.armed, landed_state=state.landed_state, flight_mode=state.flight_mode)

    def mission(self, mission_id: int) -> MissionRecord:
        """This run's mission; :class:`~gcs.errors.NotFound` (``mission_not_found``) if it has none by that id."""
        try:
            return self.missions[mission_id]
        except KeyError:
            raise NotFound("mission_not_found", f"no mission {mission_id}") from None

    # -- the site and its plans -----------------------------------------------------------------
    @property
    def site(self) -> Scenario:
        """The site scenario (``settings.scenario``, read once): arena, rigid-body names, default goal and time."""
        if self._site is None:
            self._site = load_site(self.settings.scenario)
        return self._site

    @property
    def site_check(self) -> SiteCheck:
        """What a mission is held against: the site's sheets, within ``plan_stale_after_m``."""
        return SiteCheck.of(self.site, self.settings.plan_stale_after_m, self.profile.staleness.hold_after_s)

    def _refuse_site_mismatch(self, scenario: Scenario, plan: Plan | None = None, plan_id: int | None = None) -> None:
        """:class:`~gcs.errors.Conflict` ``plan_stale`` unless the plan (or, before planning, its scenario)
        matches the live site: every sheet the mocap tracks is in it, each within the tolerance of where it
        has it (the target too); :class:`~planning.errors.PlanningError` ``already_at_goal`` when the target
        already lies inside the goal tolerance."""
        goal: tuple[float, float]
        if plan is not None:
            planned = planned_sheets(plan.obstacles)
            start, goal, tolerance = plan.start_xy, plan.goal_xy, plan.trajectory.goal_tolerance_m
        else:
            planned = planned_sheets(scenario.obstacles)
            start, goal = (scenario.target.x_m, scenario.target.y_m), (scenario.goal.x_m, scenario.goal.y_m)
            tolerance = scenario.goal.tolerance_m
        mismatch = self.site_check.mismatch(scenario.target.name, planned, self.mocap.bodies, time.monotonic(),
                                            target_xy=start)
        if mismatch:
            which = f"plan {plan_id}" if plan_id is not None else "the plan"
            raise Conflict("plan_stale", f"{which} does not match the live site: {mismatch.sentence()}; make a new "
                                         "plan (POST /plans without a scenario plans the site where the mocap sees "
                                         "it)", moved=list(mismatch.moved), absent=list(mismatch.absent),
                           plan_id=plan_id)
        target = self.mocap.bodies.get(scenario.target.name)
        if target is not None and target.has_pose:
            check_not_at_goal(target.position[:2], goal, tolerance)

    def _stale_site_bodies(self) -> list[str]:
        return stale_bodies(self.site, self.mocap.bodies, self.profile.staleness.hold_after_s, time.monotonic())

    async def plan(self, options: PlanOptions, scenario: Scenario | None = None) -> StoredPlan:
        """Plan ``scenario`` with ``options`` in the planner's worker process, and keep the plan in the plan store.

        Without a scenario, the site is planned with its target and sheets where the mocap sees them now
        (:class:`~gcs.errors.Invalid` ``mocap_not_fresh`` when it does not see them all). An infeasible
        scenario raises :class:`~planning.errors.PlanningError`.
        """
        if scenario is None:
            stale = self._stale_site_bodies()
            if stale:
                raise Invalid("mocap_not_fresh", f"cannot plan from live mocap: no fresh pose for {', '.join(stale)}",
                              stale=stale)
            scenario = options.applied_to(live_scenario(self.site, self.mocap.bodies))
            source: PlanSource = "mocap"
        else:
            scenario, source = options.applied_to(scenario), "scenario"
        self.plans.refuse_too_large(scenario)
        plan, body_json, files = await self.planner.plan(scenario, options)
        return self.plans.add(plan, scenario, source, body_json, files)

    def stored_plan(self, plan_id: int) -> StoredPlan:
        """A plan from the plan store; :class:`~gcs.errors.NotFound` ``plan_not_found``."""
        return self.plans.get(plan_id)

    def _held_plan_ids(self) -> set[int]:
        """The plans the plan store must keep: the running mission's."""
        return {r.plan_id for r in tuple(self.missions.values()) if r.running and r.plan_id is not None}

    async def plan_cost_map(self, plan_id: int, fmt: CostMapFormat | str = "auto") -> tuple[Path, str]:
        """(the file of the plan's cost map response in ``fmt``, its media type): rendered once in the renderer
        process from the plan's files, then served from them (:func:`gcs.plans.render_cost_map`)."""
        stored = self.plans.get(plan_id)
        chosen = cost_map_format(fmt, stored.plan.grid.n_total)  # type: ignore[arg-type]
        path = await self._rendered(stored, render_cost_map, chosen, plan_id)
        return path, MEDIA_TYPE[chosen]

    async def plan_plot_png(self, plan_id: int) -> Path:
        """The plan's figure (cost map, sheets, nodes, curve) as a PNG file, drawn once in the renderer process."""
        return await self._rendered(self.plans.get(plan_id), render_plan_plot)

    async def _rendered(self, stored: StoredPlan, render, *args) -> Path:
        if stored.files is None:
            raise NotFound("plan_not_found", f"plan {stored.id} has no files to render from")
        path = Path(await self.renders.run(render, str(stored.files.directory), *args))
        self.plans.account(stored)
        return path

    async def start_planned(self, plan_id: int, *, acknowledge_airborne: bool = False) -> MissionRecord:
        """Fly a plan from the plan store. Refused while a mission runs (:class:`MissionConflict`), when it
        does not match the live site (:class:`~gcs.errors.Conflict` ``plan_stale``: a sheet the mocap tracks
        that it lacks, or its target or a sheet moved more than ``settings.plan_stale_after_m``), when the
        target is already at the goal (``already_at_goal``), and with the vehicle airborne unless
        acknowledged (``vehicle_airborne``)."""
        self._refuse_while_running()
        stored = self.plans.get(plan_id)
        self._refuse_without_store(stored.scenario)
        self._refuse_missing_bodies(stored.scenario)
        self._refuse_site_mismatch(stored.scenario, stored.plan, stored.id)
        return await self._fly(stored, acknowledge_airborne)

    async def plan_and_start(self, options: PlanOptions, scenario: Scenario | None = None, *,
                             acknowledge_airborne: bool = False) -> MissionRecord:
        """:meth:`plan`, then fly that plan (it is in the plan store too); a scenario given inline must match
        the live site (refused before planning, as :meth:`start_planned` refuses)."""
        self._refuse_while_running()  # before planning: no worker time for a start that cannot happen
        self._refuse_without_store(scenario or self.site)
        await self._refuse_airborne(acknowledge_airborne)
        if scenario is not None:
            self._refuse_missing_bodies(scenario)
            self._refuse_site_mismatch(options.applied_to(scenario))
        return await self._fly(await self.plan(options, scenario), acknowledge_airborne)

    def _refuse_missing_bodies(self, scenario: Scenario) -> None:
        """:class:`~gcs.errors.Invalid` ``rigid_bodies_missing`` when the mocap knows none of the scenario's
        rigid bodies by one of its names: the mission could only abort at preflight."""
        available = sorted(set(self.mocap.names) | set(self.mocap.bodies))
        missing = missing_bodies(scenario, available)
        if missing:
            listing = ", ".join(available) if available else "none (is the mocap streaming?)"
            raise Invalid("rigid_bodies_missing", f"the mocap has no rigid body named {', '.join(missing)}; "
                                                  f"it has: {listing}", missing=missing, available=available)

    async def _fly(self, stored: StoredPlan, acknowledge_airborne: bool = False) -> MissionRecord:
        return await self.start_mission(MissionRequest(stored.scenario, plan=stored.plan, plan_id=stored.id,
                                                       acknowledge_airborne=acknowledge_airborne))

    # -- operator commands ----------------------------------------------------------------------
    async def stop_mission(self, mission_id: int) -> MissionRecord:
        """Hold, then land. :class:`~gcs.errors.Conflict` ``mission_finished`` once it has ended (this run's
        or an earlier one's), :class:`~gcs.errors.NotFound` when there is no such mission."""
        record = await self._running(mission_id, "stop")
        record.mission.stop()
        return record

    async def abort_mission(self, mission_id: int) -> MissionRecord:
        """Land now (refused as :meth:`stop_mission` is)."""
        record = await self._running(mission_id, "abort")
        record.mission.emergency_land()
        return record

    async def _running(self, mission_id: int, verb: str) -> MissionRecord:
        """This run's mission ``mission_id`` while it runs; else why not, with the mission's id."""
        record = self.missions.get(mission_id)
        if record is not None and record.running:
            return record
        if record is not None:
            outcome = record.summary().outcome or record.phase.value
        else:
            _, row = await self._stored(mission_id)
            if row.running:
                raise Conflict("mission_elsewhere", f"mission {mission_id} is being flown by another process "
                                                    f"(pid {row.writer_pid} on {row.writer_host}): {verb} it there",
                               mission_id=mission_id)
            outcome = outcome_label(row.status, row.reason)
        raise Conflict("mission_finished", f"mission {mission_id} has already ended ({outcome}): there is nothing "
                                           f"to {verb}", mission_id=mission_id, outcome=outcome)

    async def land_now(self) -> None:
        """Land the vehicle now, mission or not (a running mission is emergency-landed). A refusal is a
        :class:`~gcs.errors.Conflict` ``vehicle_<kind>`` (:data:`gcs.link.RefusalKind`) in words, with
        what the vehicle said in ``details``."""
        if not self.link.state.connected:
            raise Conflict("vehicle_not_connected", "the vehicle is not connected")
        active = self.active_mission()
        if active is not None:
            active.mission.emergency_land()
            return
        try:
            await self._on_control(self.link.land)
        except VehicleLinkError as exc:
            state = self.link.state
            sentence = exc.sentence
            if exc.kind == "denied" and not state.armed and not state.in_air:
                sentence += ": it is disarmed on the ground, so there is nothing to land"
            raise Conflict(f"vehicle_{exc.kind}", sentence, step=exc.step, vehicle_said=exc.vehicle_said) from None

    async def reset_sim(self) -> str:
        """Put the simulator's sheets and herder back where the site scenario has them (the ``sim`` profile
        with a simulator the service was given). Refused while a mission runs, or when the simulator says no."""
        if self.sim_control is None:
            raise NotFound("no_simulator", "this service flies no simulator it can reset (the sim profile "
                                           "of `herd serve` starts one)")
        self._refuse_while_running()
        try:
            message = await self.sim_control.reset()
        except SimControlError as exc:
            raise Conflict("sim_reset_refused", f"the simulator did not reset: {exc}") from None
        # Answer once the mocap shows it, so a plan made right after is made for where the sheets lie now.
        deadline = time.monotonic() + 2.0
        while moved_sheets(self.site, self.mocap.bodies, 0.02) and time.monotonic() < deadline:
            await asyncio.sleep(0.02)
        return message

    # -- snapshots ------------------------------------------------------------------------------
    def health(self) -> Health:
        stale = self._stale_site_bodies()
        state = self.link.state
        problems = self.problems + self._mocap_problems(time.monotonic())
        if state.link_lost:
            problems.append(self.link.lost_sentence())
        elif not state.connected:
            problems.append("vehicle not connected")
        elif not state.known:
            problems.append("vehicle state unknown: waiting for its telemetry (armed? in the air?)")
        store = self.store_status()
        if store is not None:
            problems += store.problems()
        active = self.active_mission()
        airborne = active is None and state.known and state.airborne
        if airborne:
            problems.append(f"{AIRBORNE_PROBLEM} ({_vehicle_words(state)})")
        return Health(vehicle_connected=state.connected, mocap_connected=self.mocap_connected,
                      stale_bodies=tuple(stale), active_mission=None if active is None else active.id,
                      problems=tuple(problems), link_lost=state.link_lost, vehicle_known=state.known,
                      vehicle_airborne=airborne, store_ok=store is None or store.ok)

    def vehicle_state(self) -> VehicleState:
        return copy.deepcopy(self.link.state)

    def mocap_view(self) -> MocapView:
        return MocapView(connected=self.mocap_connected, bodies=dict(self.mocap.bodies),
                         counts=self.mocap.stats.to_dict(), frame_paths=tuple(self.mocap.frame_paths()),
                         listening=dict(self.mocap.listening), problem=self.mocap.problem)

    def progress(self, events_seen: Mapping[int, int]) -> MissionProgress | None:
        """The running mission, else this run's latest; its events after the first ``events_seen[id]``."""
        record = self.active_mission() or (self.missions[max(self.missions)] if self.missions else None)
        return None if record is None else record.progress(events_seen.get(record.id, 0))

    def figures(self) -> ServiceFigures:
        active = self.active_mission()
        return ServiceFigures(vehicle_connected=self.link.state.connected, setpoints_sent=self.link.setpoints_sent,
                              mocap=self.mocap_view(), control=None if active is None else active.control_figures(),
                              setpoint_interval=self.histograms.setpoint_interval.snapshot(),
                              control_latency=self.histograms.control_latency.snapshot(),
                              store=self.store_status())

    def plan_summaries(self) -> list[PlanSummary]:
        """This run's plans, newest first: which missions flew each, and which sheets have moved since."""
        flown: dict[int, list[int]] = {}
        for record in self.missions.values():
            if record.plan_id is not None:
                flown.setdefault(record.plan_id, []).append(record.id)
        bodies = self.mocap.bodies
        return [PlanSummary(id=p.id, name=p.scenario.name, source=p.source, created_wall=p.created_wall,
                            flown_by=tuple(flown.get(p.id, ())),
                            moved=tuple(moved_sheets(p.scenario, bodies, self.settings.plan_stale_after_m)))
                for p in sorted(self.plans.plans.values(), key=lambda p: -p.id)]

    def current_plan(self) -> Plan | None:
        """The plan a live view shows: the running mission's (else this run's latest mission's), else the
        newest plan in the plan store; None before any."""
        record = self.active_mission() or (self.missions[max(self.missions)] if self.missions else None)
        if record is not None and record.mission.plan is not None:
            return record.mission.plan
        return self.plans.plans[max(self.plans.plans)].plan if self.plans.plans else None

    # -- the record -----------------------------------------------------------------------------
    async def mission_summaries(self, limit: int) -> list[MissionSummary]:
        """Newest first: this run's missions (live) and the ``limit`` newest in the store, with scores."""
        live = dict(self.missions)
        store = self.store
        rows = await self._read_store(store.missions, limit) if store is not None else []
        out = [live[row.id].summary() if row.id in live and live[row.id].told_from_memory
               else summary_of_row(row, _plan_id(live, row.id)) for row in rows]
        known = {m.id for m in out}
        out += [r.summary() for r in live.values() if r.id not in known]
        return sorted(out, key=lambda m: -m.id)

    async def mission_summary(self, mission_id: int) -> MissionSummary:
        """A running mission live; an ended one (or one of an earlier run) from the store, with its events."""
        record = self.missions.get(mission_id)
        if record is not None and record.told_from_memory:
            return record.summary(with_events=True)
        store, row = await self._stored(mission_id)
        events = await self._read_store(store.events, mission_id)
        return summary_of_row(row, _plan_id(self.missions, mission_id), events)

    async def score(self, mission_id: int) -> Score:
        """The score, streamed from the store (a running mission: as far as it got); a service recording
        elsewhere scores what the mission's recorder holds. :class:`~gcs.errors.Conflict` ``no_plan_yet``
        while there is no goal to score against."""
        store = self.store
        score: Score | None
        if store is None:
            record = self.mission(mission_id)
            plan = record.mission.plan
            if plan is None:
                raise Conflict("no_plan_yet", f"mission {mission_id} has no plan yet", mission_id=mission_id)
            trajectory = plan.trajectory

            def score_recorded() -> Score:
                # a recorder_factory's recorder keeps its samples (MemoryRecorder); read off the event loop
                samples = record.recorder.samples  # type: ignore[attr-defined]
                ended = record.task.done()
                return score_samples(samples, trajectory.goal_m, trajectory.goal_tolerance_m,
                                     desired_time_s=trajectory.duration_s,
                                     desired_at=desired_from_trajectory(trajectory) if ended else None)

            score = await asyncio.to_thread(score_recorded)
        else:
            _, row = await self._stored(mission_id)
            # a stored score is one row; scoring a running mission streams its samples: the renderer's work
            score = row.score if row.score is not None and not row.running else await self._read_store(
                self.renders.run, score_in_worker, str(store.path), mission_id)
        if score is None:
            raise Conflict("no_plan_yet", f"mission {mission_id} has no goal on record yet (no plan)",
                           mission_id=mission_id)
        return score

    async def export(self, mission_id: int, format: ExportFormat, path: Path) -> Path:
        """The mission's samples into ``path``, exported from the store in batches (bounded memory) in the
        renderer process."""
        store, _ = await self._stored(mission_id)
        await self._read_store(self.renders.run, export_in_worker, str(store.path), mission_id, format.value,
                               str(path))
        return path

    async def samples_document(self, mission_id: int, path: Path, every_s: float = 0.0) -> Path:
        """The mission's JSON document (summary and samples, decimated to one per ``every_s``) into ``path``,
        written in the renderer process as it is read from the store (bounded memory)."""
        store, _ = await self._stored(mission_id)
        await self._read_store(self.renders.run, samples_document_in_worker, str(store.path), mission_id, every_s,
                               str(path))
        return path

    async def mission_plot_png(self, mission_id: int) -> bytes:
        """The thesis' Figure 7 of a recorded mission (actual against desired path, errors over time), as PNG,
        drawn in the renderer process."""
        store, _ = await self._stored(mission_id)
        return await self._read_store(self.renders.run, mission_png, str(store.path), mission_id)

    async def _read_store(self, read, *args):
        """``read(*args)`` off the event loop (a thread; or a coroutine function such as ``self.renders.run``,
        awaited); a store that fails it is :class:`~gcs.errors.Unavailable` (503 with the kind), never an
        internal error."""
        try:
            if asyncio.iscoroutinefunction(read):
                return await read(*args)
            return await asyncio.to_thread(read, *args)
        except sqlite3.Error as exc:
            fault = StoreFault.of(exc, "read")
            raise Unavailable("telemetry_store_unavailable", f"telemetry store: {fault.kind.words} ({fault.error})",
                              kind=fault.kind.value) from None

    async def _stored(self, mission_id: int) -> tuple[TelemetryStore, MissionRow]:
        """The store and the mission's row in it; :class:`~gcs.errors.NotFound` without either."""
        store = self.store
        if store is None:
            raise NotFound("mission_not_found", f"no mission {mission_id}")
        try:
            return store, await self._read_store(store.mission, mission_id)
        except KeyError:
            raise NotFound("mission_not_found", f"no mission {mission_id}") from None

    def _forwarded_body(self) -> str:
        """The rigid body PX4 flies on: the active mission's herder, else the site's (``herder_body``)."""
        active = self.active_mission()
        return active.request.scenario.herder.name if active is not None else self.settings.herder_body


AIRBORNE_PROBLEM = "vehicle airborne without a mission: land it"


def _vehicle_words(state: VehicleState) -> str:
    return f"{'armed' if state.armed else 'disarmed'}, {state.landed_state}, {state.flight_mode}"


def mission_png(store_path: str, mission_id: int) -> bytes:
    """Figure 7 of a stored mission as PNG bytes (run in the renderer process)."""
    from gcs.plots import mission_figure_from_store  # matplotlib: only in the worker

    with TelemetryStore(store_path, create=False, recover=False) as store, \
            tempfile.TemporaryDirectory(prefix="herd-plot-") as tmp:
        return mission_figure_from_store(store, mission_id, Path(tmp) / "mission.png").read_bytes()


def export_in_worker(store_path: str, mission_id: int, fmt: str, path: str) -> None:
    """:func:`~telemetry.recording.exports.export_mission` in the renderer process, from its own connection."""
    with TelemetryStore(store_path, create=False, recover=False) as store:
        export_mission(store, mission_id, fmt, path)


def samples_document_in_worker(store_path: str, mission_id: int, every_s: float, path: str) -> None:
    """The replay's JSON document (:func:`~telemetry.recording.exports.iter_json_document`) into ``path``."""
    with TelemetryStore(store_path, create=False, recover=False) as store, open(path, "w", encoding="utf-8") as f:
        for piece in iter_json_document(store, store.mission(mission_id), every_s=every_s):
            f.write(piece)


def score_in_worker(store_path: str, mission_id: int) -> Score | None:
    """The mission's score from its samples (a running one: as far as it got), in the renderer process."""
    with TelemetryStore(store_path, create=False, recover=False) as store:
        return store.score(mission_id)


def _plan_id(live: Mapping[int, MissionRecord], mission_id: int) -> int | None:
    """This run's missions remember the plan they flew; an earlier run's plan ids mean nothing now."""
    record = live.get(mission_id)
    return None if record is None else record.plan_id


def _finish_recording(record: MissionRecord, task: concurrent.futures.Future) -> None:
    """Done-callback of a mission task: note the end, tell the recorder the outcome (non-blocking; the
    writer thread flushes, stores outcome and plan, and scores the mission)."""
    record.ended_wall = time.time()
    finish = getattr(record.recorder, "finish", None)
    if not callable(finish):
        return
    outcome = record.mission.outcome
    if outcome is not None:
        finish(outcome.phase.value, outcome.reason)
    elif task.cancelled():
        finish(Phase.ABORTED.value, "mission task cancelled")
    else:
        exc = task.exception()
        finish(Phase.FAILSAFE.value, f"mission task failed: {exc!r}" if exc else "mission task ended without outcome")
