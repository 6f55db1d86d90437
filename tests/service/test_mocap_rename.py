"""A rigid body renamed in Motive's model definitions, end to end: reported by name, never re-mapped by id.

The simulator's NatNet server streams the new name (with the "models changed" flag, as Motive does);
the service's client re-reads MODELDEF by itself. Before a mission: preflight refuses, naming the
rename. Mid-mission: the mission fails safe (hold, then land) with the rename as its reason.
"""
from __future__ import annotations

import asyncio

import pytest

from gcs.mission import Mission, MissionRequest, Phase
from sim.px4 import FlightMode

from service_helpers import load_scenario, wait_for

pytestmark = [pytest.mark.timeout(180), pytest.mark.integration]
RENAMED = "sheet1 (copy)"


async def rename_sheet1(sim) -> None:
    def rename():
        sim.runner.world.sheet("sheet1").name = RENAMED

    await sim.call_async(rename)  # the service's loop runs on meanwhile (mid-flight its watchdog is armed)


async def test_a_body_renamed_before_the_mission_is_reported_by_preflight(sim_factory, service_factory):
    sim, ports = sim_factory()
    service = await service_factory(ports)
    assert "sheet1" in service.mocap.names
    await rename_sheet1(sim)
    await wait_for(lambda: RENAMED in service.mocap.names, 10, "the client to see the new MODELDEF")
    record = await service.start_mission(MissionRequest(load_scenario()))
    outcome = await asyncio.wait_for(record.task, 20)
    assert outcome.phase == Phase.ABORTED
    assert outcome.reason.startswith("preflight: mocap has no obstacle rigid body 'sheet1'")
    assert f"renamed from 'sheet1' to '{RENAMED}'" in outcome.reason
    assert not sim.runner.vehicle.armed  # nothing flew
    assert await sim.call_async(lambda: sim.runner.vehicle.counters.setpoints_accepted) == 0


async def test_a_body_renamed_mid_mission_fails_safe_and_says_which(sim_factory, service_factory):
    sim, ports = sim_factory()
    service = await service_factory(ports)
    record = await service.start_mission(MissionRequest(load_scenario()))
    await wait_for(lambda: record.phase == Phase.HERDING or record.task.done(), 40, "herding")
    assert record.phase == Phase.HERDING, f"{record.outcome}; service loop: {service_factory.lag}"
    await asyncio.sleep(1.0)
    await rename_sheet1(sim)
    outcome = await asyncio.wait_for(record.task, 40)
    assert outcome.phase == Phase.FAILSAFE, outcome.reason
    assert outcome.reason.startswith("mocap: mocap has no obstacle rigid body 'sheet1'"), \
        f"{outcome.reason}; service loop: {service_factory.lag}"
    assert f"renamed from 'sheet1' to '{RENAMED}'" in outcome.reason
    modes = [e.mode for e in await sim.call_async(lambda: list(sim.runner.vehicle.history))]
    after = modes[len(modes) - 1 - modes[::-1].index(FlightMode.OFFBOARD) + 1:]  # after offboard ended
    assert after[:1] == [FlightMode.HOLD] and FlightMode.LAND in after, after
    await wait_for(lambda: not sim.runner.vehicle.armed, 20, "landed and disarmed")


async def test_a_rename_landing_inside_a_tick_still_fails_safe_by_name(sim_factory, service_factory, monkeypatch):
    """The MODELDEF can land between a tick's health check and its record (a fresh CI run hit it): the reason
    still names the role and the rename, not an internal error. Here the tick is held at its hand-off until
    the client has read the new MODELDEF, so the rename lands in that window every time."""
    sim, ports = sim_factory()
    service = await service_factory(ports, watchdog_timeout_s=5.0)  # the held tick must not trip it
    hold_a_tick = asyncio.Event()
    hand_off_at = Mission._hand_off_at

    async def hand_off_once_renamed(instant_s: float) -> None:
        if hold_a_tick.is_set():
            hold_a_tick.clear()
            await rename_sheet1(sim)
            await wait_for(lambda: RENAMED in service.mocap.names, 4, "the client to see the new MODELDEF")
        await hand_off_at(instant_s)

    monkeypatch.setattr(Mission, "_hand_off_at", staticmethod(hand_off_once_renamed))
    record = await service.start_mission(MissionRequest(load_scenario()))
    await wait_for(lambda: record.phase == Phase.HERDING or record.task.done(), 40, "herding")
    assert record.phase == Phase.HERDING, f"{record.outcome}; service loop: {service_factory.lag}"
    await asyncio.sleep(0.5)
    hold_a_tick.set()
    outcome = await asyncio.wait_for(record.task, 40)
    assert outcome.phase == Phase.FAILSAFE, outcome.reason
    assert outcome.reason.startswith("mocap: mocap has no obstacle rigid body 'sheet1'"), outcome.reason
    assert f"renamed from 'sheet1' to '{RENAMED}'" in outcome.reason
    await wait_for(lambda: not sim.runner.vehicle.armed, 20, "landed and disarmed")
