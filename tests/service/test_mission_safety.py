"""Missions against a vehicle that behaves as PX4 really does, and a site that changes, over real sockets
(issues 12 and 15): a take-off that stops short, a link that dies, a vehicle left airborne, failsafes
that say why before the landing and send one HOLD and one LAND, sheets the plan lacks or that move."""
from __future__ import annotations

import asyncio
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs.errors import Conflict
from gcs.mission import MissionRequest, Phase
from gcs.plans import PlanOptions
from sim.px4 import FlightMode

from service_helpers import load_scenario, wait_for

pytestmark = [pytest.mark.timeout(180), pytest.mark.integration]
HOLD_CMD, LAND_CMD = mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_NAV_LAND


def commands(sim) -> dict[int, int]:
    return dict(sim.call(lambda: dict(sim.runner.vehicle.counters.commands)))


async def herding(sim_factory, service_factory, **vehicle):
    sim, ports = sim_factory()
    service = await service_factory(ports, **vehicle)
    record = await service.start_mission(MissionRequest(load_scenario()))
    await wait_for(lambda: record.phase == Phase.HERDING or record.task.done(), 40, "herding to start")
    assert record.phase == Phase.HERDING, record.outcome
    return sim, service, record


@pytest.mark.parametrize("reports_done", [True, False], ids=["px4-says-complete", "hovers-short-in-takeoff"])
async def test_a_takeoff_that_stops_short_of_the_height_is_done_and_offboard_flies_the_rest(
        sim_factory, service_factory, reports_done):
    sim, ports = sim_factory()
    sim.call(sim.runner.vehicle.stop_takeoff_short, 0.14, reports_done)
    service = await service_factory(ports)
    scenario = load_scenario()
    record = await service.start_mission(MissionRequest(scenario))
    await wait_for(lambda: record.phase == Phase.HERDING or record.task.done(), 40, "herding to start")
    assert record.phase == Phase.HERDING, record.outcome
    done = next(e.message for e in record.recorder.events if e.message.startswith("take-off done"))
    print(f"\n{done}")
    assert ("PX4 reported" if reports_done else "settled within 0.3 m") in done
    height_m = scenario.herder.flight_height_m
    await wait_for(lambda: abs(-service.link.state.position_ned[2] - height_m) < 0.05, 10, "the exact height")
    record.mission.emergency_land()
    await asyncio.wait_for(record.task, 40)


@pytest.mark.realtime
async def test_a_link_that_dies_mid_mission_stops_every_command_and_says_link_lost(sim_factory, service_factory):
    sim, service, record = await herding(sim_factory, service_factory)
    cut_at = time.monotonic()
    sim.call(sim.runner.vehicle.cut_link, True)
    outcome = await asyncio.wait_for(record.task, 30)
    lost_after_s = service.link.state.lost_s - cut_at
    assert outcome.phase is Phase.ABORTED and outcome.reason.startswith("link_lost"), outcome.reason
    health = service.health()
    assert health.link_lost and not health.ready and any(p.startswith("link_lost") for p in health.problems)
    vehicle = service.vehicle_state()  # what it told is history: unknown, not stale
    assert not vehicle.known and vehicle.armed is None and vehicle.flight_mode == "UNKNOWN"
    # nothing the service sends can arrive, and nothing is sent: no command, and MAVSDK's re-sending of the
    # last setpoint is stopped (it would go on, and log each failure, for as long as the process lives)
    heard = sim.call(lambda: dict(sim.runner.vehicle.counters.received_while_cut))
    handed_to_mavsdk = service.link.setpoints_sent
    await asyncio.sleep(2.0)
    later = sim.call(lambda: dict(sim.runner.vehicle.counters.received_while_cut))
    for kind in ("COMMAND_LONG", "COMMAND_INT", "SET_POSITION_TARGET_LOCAL_NED"):
        assert later.get(kind, 0) == heard.get(kind, 0), (kind, heard, later)
    print(f"\nlink cut: lost after {lost_after_s:.2f} s; while cut the vehicle heard {later}")
    assert service.link.setpoints_sent == handed_to_mavsdk
    sim.call(sim.runner.vehicle.cut_link, False)
    await wait_for(lambda: service.link.state.known, 15, "the link and the vehicle's state to come back")
    assert not service.health().link_lost


async def test_after_a_restart_with_the_vehicle_airborne_health_says_so_and_a_start_needs_an_acknowledgement(
        sim_factory, service_factory):
    sim, ports = sim_factory()
    first = await service_factory(ports)
    await wait_for(lambda: first.link.state.known, 15, "the vehicle's state")
    assert not first.health().vehicle_airborne
    await first.link.arm()
    await first.link.takeoff(1.0)
    await wait_for(lambda: first.link.state.in_air and sim.runner.vehicle.mode == FlightMode.HOLD, 20, "hover")
    await first.stop()  # the service goes (as a killed one would), the vehicle stays armed in the air, holding

    service = await service_factory(ports)  # the restart, on the same ports
    started = time.monotonic()
    told = []  # what /vehicle would have said, every 10 ms, until the vehicle's state is known
    while not service.link.state.known and time.monotonic() - started < 15:
        state = service.vehicle_state()
        told.append((state.known, state.armed, state.flight_mode))
        await asyncio.sleep(0.01)
    known_after_s = time.monotonic() - started
    assert service.link.state.known and service.link.state.armed is True
    assert all(armed is not False for _, armed, _ in told), told  # unknown until told, never the stale "disarmed"
    health = service.health()
    print(f"\nrestart: the vehicle's state known {known_after_s:.2f} s after the start; health: {health.problems}")
    assert health.vehicle_airborne and not health.ready
    assert any(p.startswith("vehicle airborne without a mission: land it") for p in health.problems), health
    with pytest.raises(Conflict) as refused:
        await service.start_mission(MissionRequest(load_scenario()))
    assert refused.value.code == "vehicle_airborne" and "acknowledge_airborne" in refused.value.message
    assert not service.missions
    with pytest.raises(Conflict, match="vehicle airborne"):
        await service.plan_and_start(PlanOptions())
    record = await service.start_mission(MissionRequest(load_scenario(), acknowledge_airborne=True))
    assert record.running and not service.health().vehicle_airborne  # a mission has it now
    record.mission.emergency_land()
    await asyncio.wait_for(record.task, 40)
    await wait_for(lambda: not sim.runner.vehicle.armed, 20, "landed and disarmed")


@pytest.mark.realtime
async def test_a_mocap_failsafe_says_why_before_the_landing_and_sends_one_hold_and_one_land(
        sim_factory, service_factory):
    sim, service, record = await herding(sim_factory, service_factory)
    before = commands(sim)

    async def stop_mocap() -> float:  # on the simulator's thread: no frame leaves after this instant
        lost_at = time.monotonic()
        await sim.runner.natnet.stop()
        return lost_at

    lost_at = await sim.call_async(stop_mocap)
    seen = None
    while not record.task.done():
        summary = record.summary()
        if seen is None and summary.phase == Phase.FAILSAFE.value:
            seen = (time.monotonic(), summary.reason, service.link.state.in_air, sim.runner.vehicle.mode)
        await asyncio.sleep(0.005)
    outcome = record.task.result()
    assert seen is not None, [e.message for e in record.recorder.events]
    seen_at, reason, in_air, mode = seen
    assert reason is not None and reason.startswith("mocap lost"), seen
    assert in_air and mode is not FlightMode.LAND, seen  # said while it still flies, before the landing
    failsafe = next(e for e in record.recorder.events if e.kind == "failsafe")
    decided_at = record.mission.t0 + failsafe.t_s
    history = sim.call(lambda: list(sim.runner.vehicle.history))
    hold = next(e for e in history if e.monotonic_s > decided_at - 1.0 and e.mode is FlightMode.HOLD)
    assert decided_at <= hold.monotonic_s, (decided_at, hold)  # decided and recorded, then commanded
    land = next(e for e in history if e.monotonic_s > hold.monotonic_s and e.mode is FlightMode.LAND)
    land_after_s = service.profile.staleness.land_after_s
    print(f"\nmocap failsafe: HOLD {hold.monotonic_s - lost_at:.2f} s, LAND {land.monotonic_s - lost_at:.2f} s "
          f"after the last frame (land_after_s {land_after_s:g} s)")
    assert land_after_s - 0.05 <= land.monotonic_s - lost_at < land_after_s + 3.0  # held until unseen land_after_s
    print(f"\nmocap failsafe: the API showed {reason!r} {(seen_at - decided_at) * 1e3:.0f} ms after the decision")
    assert seen_at - decided_at < 0.1
    phases = [e.phase for e in record.recorder.events if e.kind == "phase"]
    assert phases.index("failsafe") < phases.index("landing")
    assert outcome.phase is Phase.FAILSAFE and outcome.reason == reason
    after = commands(sim)
    sent = {cmd: after.get(cmd, 0) - before.get(cmd, 0) for cmd in (HOLD_CMD, LAND_CMD)}
    assert sent == {HOLD_CMD: 1, LAND_CMD: 1}, sent


@pytest.mark.realtime
async def test_the_watchdog_records_its_trip_when_it_fires_and_owns_the_one_hold_and_land(
        sim_factory, service_factory):
    sim, service, record = await herding(sim_factory, service_factory)
    await asyncio.sleep(0.5)
    before = commands(sim)
    # the control loop (its own thread) stalls: the watchdog's thread must act, and say so, alone
    service.control.loop.call_soon_threadsafe(time.sleep, 1.0)
    await asyncio.sleep(1.0)
    outcome = await asyncio.wait_for(record.task, 40)
    watchdog = record.mission.watchdog
    failsafe = [e for e in record.recorder.events if e.kind == "failsafe"]
    assert len(failsafe) == 1 and failsafe[0].message.startswith("watchdog: no fresh setpoint"), failsafe
    stamped_at = record.mission.t0 + failsafe[0].t_s
    print(f"\nwatchdog: failsafe stamped {(stamped_at - watchdog.tripped_at) * 1e3:+.1f} ms from the trip; "
          f"HOLD sent {(watchdog.hold_sent_at - watchdog.tripped_at) * 1e3:.1f} ms after it")
    assert abs(stamped_at - watchdog.tripped_at) < 0.1 and stamped_at <= watchdog.hold_sent_at + 0.05
    assert outcome.phase is Phase.FAILSAFE and outcome.reason.startswith("watchdog")
    after = commands(sim)
    sent = {cmd: after.get(cmd, 0) - before.get(cmd, 0) for cmd in (HOLD_CMD, LAND_CMD)}
    assert sent == {HOLD_CMD: 1, LAND_CMD: 1}, sent


async def test_a_scenario_that_lacks_the_sites_sheets_is_refused_naming_them(sim_factory, service_factory):
    sim, ports = sim_factory()
    service = await service_factory(ports)
    await wait_for(lambda: all(n in service.mocap.bodies for n in ("sheet1", "sheet2", "sheet3")), 10, "mocap")
    bare = load_scenario().model_copy(update={"obstacles": []})
    with pytest.raises(Conflict) as refused:
        await service.plan_and_start(PlanOptions(), bare)
    assert refused.value.code == "plan_stale", refused.value
    assert refused.value.details["absent"] == ["sheet1", "sheet2", "sheet3"]
    assert "sheet1" in refused.value.message and "not in the plan" in refused.value.message
    assert not service.missions


async def test_a_sheet_moved_while_the_herder_flies_holds_and_lands_saying_which(sim_factory, service_factory):
    sim, service, record = await herding(sim_factory, service_factory)
    sheet = sim.runner.world.sheet("sheet3")
    moved_to = np.array(sheet.position_ned) + np.array([0.0, 0.4, 0.0])  # a hand puts it 0.4 m along
    sim.call(sim.runner.world.set_sheet_state, "sheet3", moved_to)
    outcome = await asyncio.wait_for(record.task, 40)
    assert outcome.phase is Phase.FAILSAFE and outcome.reason.startswith("site changed"), outcome.reason
    assert "sheet3" in outcome.reason
    await wait_for(lambda: not sim.runner.vehicle.armed, 20, "landed and disarmed")
