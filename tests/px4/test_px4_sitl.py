"""The service against real PX4: PX4 SITL with SIH, the lab's parameters, the coupled herding world.

Each test boots PX4 (``$HERD_PX4_SITL``: a directory or a .tar.gz) in a private network namespace
(PX4's ports are fixed), with the herding world around it and the service in its ``sitl`` profile,
on mocap forwarded with Motive-like noise and latency (``tests/support/px4.py``). Without
``$HERD_PX4_SITL``, or without root for the namespace, every test skips and says why.

What is asserted is what PX4 itself decides: its modes (from its HEARTBEAT and the mode flags of
HIL_ACTUATOR_CONTROLS), its arming, and where SIH says the vehicle is (ground truth). How well PX4
herds, over seeds, is measured by ``bench/px4_sitl.py``, not asserted here.
"""
from __future__ import annotations

import asyncio
import os
import time

import pytest

from gcs.mission import MissionRequest, Phase
from gcs.rules import FAILSAFE_HOLD_S
from sim.px4_sitl import _instance_in_use

from support.px4 import (
    AUTH,
    HOW_TO_GET_PX4,
    NetnsUnavailable,
    Px4Stack,
    ServeProcess,
    TruthRecorder,
    kill_service_mid_herding,
    load_scenario,
    px4_installation,
    run_in_private_netns,
)

MAV_MODE_FLAG_AUTO_ENABLED = 4
pytestmark = [pytest.mark.integration, pytest.mark.px4, pytest.mark.timeout(420)]

INSTALLATION = px4_installation()
if INSTALLATION is None:
    pytestmark.append(pytest.mark.skip(reason=f"no PX4 SITL: {HOW_TO_GET_PX4}"))
elif os.geteuid() != 0:
    pytestmark.append(pytest.mark.skip(reason="PX4's ports are fixed: these tests need a private network namespace, "
                                              "which needs root"))


def fly(tmp_path, body, *, service: bool = True, **stack):
    """Run ``body(stack)`` against a started Px4Stack (with its service, unless not) in a private network namespace."""
    async def main():
        px4 = Px4Stack(INSTALLATION, tmp_path, **stack)
        try:
            await px4.start(service=service)
            return await body(px4)
        finally:
            await px4.stop()
    try:
        return run_in_private_netns(main)
    except NetnsUnavailable as exc:
        pytest.skip(str(exc))


async def until(predicate, timeout_s: float, what: str, px4: Px4Stack | None = None) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, \
            f"timed out after {timeout_s} s waiting for {what}" + ("" if px4 is None else f"; {px4.describe()}")
        await asyncio.sleep(0.05)


async def start_herding(px4: Px4Stack):
    record = await px4.service.start_mission(MissionRequest(px4.scenario))
    await until(lambda: record.mission.phase == Phase.HERDING or record.task.done(), 90, "herding")
    assert record.mission.phase == Phase.HERDING, record.mission.outcome
    return record


def test_the_thesis_experiment_herded_through_px4(tmp_path):
    async def body(px4: Px4Stack):
        recorder = TruthRecorder(px4)
        async with recorder:
            record = await px4.service.start_mission(MissionRequest(px4.scenario))
            outcome = await asyncio.wait_for(record.task, 150)
            await until(lambda: not px4.observer.armed, 30, "PX4 landed and disarmed", px4)
        await asyncio.to_thread(record.recorder.close)
        score = px4.service.store.score(record.id)
        phases = [e.message for e in px4.service.store.events(record.id) if e.kind == "phase"]
        target = px4.service.mocap.body(px4.scenario.target.name).position_ned
        moved = float(((target[0] - px4.scenario.target.x_m) ** 2 + (target[1] - px4.scenario.target.y_m) ** 2) ** 0.5)
        return outcome, score, phases, recorder, moved, px4.real_time_factor, px4.world_warnings()

    outcome, score, phases, recorder, target_moved_m, rtf, world_warnings = fly(tmp_path, body)
    print(f"\nPX4 herded the thesis experiment: {outcome.phase.value} ({outcome.reason}), "
          f"RMS {score.rms_error_m:.3f} m, "
          f"largest untargeted displacement {score.max_sheet_displacement_m:.3f} m, PX4 real time x{rtf:.2f}")
    # every step of a lab mission ran on PX4: take-off, offboard, herding, landing
    height_m = load_scenario().herder.flight_height_m
    assert phases[:3] == ["preflight", f"arming and climbing to {height_m:g} m", "positioning"], phases
    # the last phase: "done", or a failsafe's reason with how the vehicle came down ("...; landed and disarmed")
    assert any(p.startswith("herding for") for p in phases), (phases, world_warnings)
    assert phases[-1] == "done" or phases[-1].startswith(outcome.reason), (phases[-1], outcome)
    modes = [s.mode for s in recorder.mode_changes()]
    assert "TAKEOFF" in modes and "OFFBOARD" in modes and "LAND" in modes, modes
    # the herder pushed the target down the arena, and PX4 ended on the floor, disarmed. Not "most of the way":
    # a flight may end in a site-change failsafe part of the way (two of five in one bench run, docs/px4.md)
    assert target_moved_m > 1.0, target_moved_m
    assert outcome.phase in (Phase.DONE, Phase.FAILSAFE)
    assert not recorder.samples[-1].armed and -recorder.samples[-1].position_ned[2] < 0.05
    assert rtf is not None and rtf > 0.8  # PX4 kept (about) real time


@pytest.mark.parametrize("how", ["stop", "emergency"])
def test_stop_holds_then_lands_and_emergency_lands_at_once(tmp_path, how):
    async def body(px4: Px4Stack):
        record = await start_herding(px4)
        await asyncio.sleep(2.0)
        recorder = TruthRecorder(px4)
        async with recorder:
            t_command = time.monotonic()
            record.mission.stop() if how == "stop" else record.mission.emergency_land()
            outcome = await asyncio.wait_for(record.task, 60)
            await until(lambda: not px4.observer.armed, 30, "PX4 disarmed after landing", px4)
        events = list(record.recorder.events)
        return outcome, recorder.mode_changes(t_command), t_command, events

    outcome, changes, t_command, events = fly(tmp_path, body)
    modes = [s.mode for s in changes]
    assert outcome.phase == Phase.ABORTED and (how in outcome.reason), outcome
    assert "LAND" in modes and not changes[-1].armed and -changes[-1].position_ned[2] < 0.05, changes
    # The service's own record of the command and of its LAND (the landing phase): PX4's 1 Hz heartbeat is too
    # coarse to time a hold by. Both ways leave offboard through HOLD first (MAVSDK's offboard stop is what ends
    # its re-sends of the last setpoint); a stop holds there FAILSAFE_HOLD_S, an emergency land not at all.
    commanded = next(e.t_s for e in events if e.kind == "command")
    landing = next(e.t_s for e in events if e.kind == "phase" and e.message == Phase.LANDING.value)
    print(f"\n{how}: the landing began {landing - commanded:.2f} s after the command; PX4's modes {modes}")
    if how == "stop":
        assert "HOLD" in modes and modes.index("HOLD") < modes.index("LAND"), modes
        assert landing - commanded >= FAILSAFE_HOLD_S - 0.05, (landing - commanded, events)
    else:
        land = next(s for s in changes if s.mode == "LAND")
        assert set(modes[1:modes.index("LAND")]) <= {"HOLD"}, modes  # at most the moment of leaving offboard
        assert landing - commanded < 0.5, (landing - commanded, events)
        assert land.t_s - t_command < 2.5  # PX4's 1 Hz heartbeat shows it within a second of the command


@pytest.mark.realtime
def test_a_killed_service_leaves_px4_landing_not_climbing_then_a_new_mission_switches_to_hold(tmp_path):
    """SIGKILL ``herd serve`` mid-herding: setpoints stop; with the lab's set-up (parameters, and ``herd relay``
    forwarding the mocap apart from the service) PX4 lands (COM_OBL_RC_ACT 4) within 5 s, never above the
    herding height + 0.3 m, and disarms on the floor by itself. After that failsafe PX4 shows OFFBOARD again
    and refuses to arm; the restarted service's next mission switches it to Hold first, and flies.

    Without the relay the mocap dies with the service: PX4 then lands on an estimate nothing feeds, goes on
    blind, and stays armed on the floor until the mocap comes back (docs/lab-setup.md, "When the ground
    station dies"). With PX4's default MPC_JERK_AUTO about one flight in twelve climbed more than 0.3 m as
    LAND took over; the lab set's 8 m/s^3 is meant to stop that (docs/px4.md): this test says so if not."""
    async def body(px4: Px4Stack):
        loss = await kill_service_mid_herding(px4)
        px4.service = await px4.start_service()
        await until(lambda: not px4.observer.armed, 60, "PX4 disarmed on the floor", px4)
        stuck_in = px4.observer.mode
        await px4.reset_world()  # the sheets back: the first mission left the target where no plan need exist
        await asyncio.sleep(2.0)  # the link's telemetry after the disarm
        shown = px4.service.link.state.flight_mode
        record = await px4.service.start_mission(MissionRequest(px4.scenario))
        await until(lambda: record.mission.phase in (Phase.POSITIONING, Phase.HERDING) or record.task.done(), 90,
                    "the new mission in the air")
        record.mission.emergency_land()
        outcome = await asyncio.wait_for(record.task, 60)
        events = [e.message for e in px4.service.store.events(record.id)]
        return loss, stuck_in, shown, outcome, events

    loss, stuck_in, shown, outcome, events = fly(tmp_path, body, service=False)
    modes = [s.mode for s in loss.mode_changes]
    disarmed = "not within the watch" if loss.disarmed_after_s is None else f"after {loss.disarmed_after_s:.1f} s"
    print(f"\nservice killed at {loss.herding_height_m:.2f} m: PX4 {modes}, "
          f"on the floor after {loss.landed_after_s:.1f} s, highest {loss.max_height_m:.2f} m, "
          f"disarmed on its own {disarmed}")
    assert "LAND" in modes and "RTL" not in modes, modes
    assert loss.landed_after_s is not None and loss.landed_after_s <= 5.0
    assert loss.max_height_m <= loss.herding_height_m + 0.3, (
        f"PX4 climbed to {loss.max_height_m:.2f} m as its LAND took over, its own target rising at the switch: "
        "seen in one SITL flight in twelve with MPC_JERK_AUTO 4, none in 12 with 8 (docs/px4.md, offboard loss)")
    assert loss.disarmed_after_s is not None  # PX4's land detector had a live position to go by
    assert stuck_in == "OFFBOARD" and shown == "OFFBOARD"  # PX4 went back to the user's mode, disarmed
    assert any("switching it to Hold before arming" in e for e in events), events
    assert "positioning" in events and outcome.phase == Phase.ABORTED, (outcome, events)


def test_px4_refuses_to_arm_and_the_mission_stops_on_the_ground(tmp_path):
    """COM_ARM_MIS_REQ = 1: PX4 itself refuses to arm without a mission plan; nothing flies."""
    async def body(px4: Px4Stack):
        px4.service = await px4.start_service()
        await asyncio.sleep(8.0)  # as long as PX4 takes to be armable otherwise
        record = await px4.service.start_mission(MissionRequest(px4.scenario))
        outcome = await asyncio.wait_for(record.task, 60)
        return outcome, px4.observer.armed, px4.herder_position()[2], px4.service.link.state.status_texts[-10:]

    outcome, armed, down_m, texts = fly(tmp_path, body, service=False, parameters={"COM_ARM_MIS_REQ": 1})
    assert outcome.phase == Phase.ABORTED and ("not armable" in outcome.reason or "arm refused" in outcome.reason), \
        outcome
    assert not armed and down_m > -0.05  # never armed, never left the floor
    print(f"\nPX4 refused: {outcome.reason}; it said {texts}")


@pytest.mark.realtime
def test_a_stalled_control_loop_takes_px4_out_of_offboard_within_half_a_second(tmp_path):
    async def body(px4: Px4Stack):
        record = await start_herding(px4)
        await asyncio.sleep(1.0)
        reader = px4.observer
        assert not reader.mode_flag_changes[-1][1] & MAV_MODE_FLAG_AUTO_ENABLED  # offboard
        stalled_at = time.monotonic()
        # the control loop (its own thread) stalls for 1.2 s; MAVSDK keeps re-sending the last setpoint meanwhile
        assert px4.service is not None
        px4.service.control.loop.call_soon_threadsafe(time.sleep, 1.2)
        await asyncio.sleep(1.2)
        left = [t for t, flags in list(reader.mode_flag_changes)
                if t >= stalled_at and flags & MAV_MODE_FLAG_AUTO_ENABLED]
        outcome = await asyncio.wait_for(record.task, 60)
        return left, stalled_at, outcome

    left, stalled_at, outcome = fly(tmp_path, body)
    assert left, "PX4 never left offboard during the stall"
    print(f"\nPX4 left offboard {left[0] - stalled_at:.3f} s into the stall")
    assert left[0] - stalled_at <= 0.5
    assert outcome.phase == Phase.FAILSAFE and "watchdog" in outcome.reason


def test_herd_serve_starts_px4_and_the_world_itself_and_flies(tmp_path):
    """``herd serve --profile sitl --px4 PATH``: one command, PX4 instance 0 and the world around it on the
    profile's own ports; the service gets ready on its mocap and PX4, and a mission reaches herding."""
    import httpx

    if _instance_in_use(0):  # PX4's UNIX socket is shared by every network namespace
        pytest.skip("another PX4 SITL instance 0 runs on this machine")

    async def main():
        serve = ServeProcess(Px4Stack(INSTALLATION, tmp_path), args=("--profile", "sitl", "--px4", str(INSTALLATION)))
        serve.start()
        try:
            async with httpx.AsyncClient(base_url=serve.url, timeout=20, headers=AUTH) as client:
                health = await serve.until(client, "/api/v1/health", lambda h: h["ready"], 90, "the service ready")
                started = await client.post("/api/v1/missions", json={"request": {}}, headers=AUTH)
                assert started.status_code == 201, started.text
                mission = started.json()["id"]
                await serve.until(client, f"/api/v1/missions/{mission}", lambda m: m["phase"] == "herding", 90,
                                  "herding")
                aborted = await client.post(f"/api/v1/missions/{mission}/abort", headers=AUTH)
                assert aborted.status_code in (200, 202), aborted.text
                ended = await serve.until(client, f"/api/v1/missions/{mission}", lambda m: m["outcome"] is not None,
                                          60, "the mission's end")
            return health, ended, (tmp_path / "data" / "world.log").read_text()
        finally:
            serve.stop()

    try:
        health, ended, world_log = run_in_private_netns(main)
    except NetnsUnavailable as exc:
        pytest.skip(str(exc))
    assert health["vehicle_connected"] and health["mocap_connected"], health
    assert "herder pose from PX4's ground truth" in world_log  # the world said which
    assert ended["phase"] == "aborted", ended
