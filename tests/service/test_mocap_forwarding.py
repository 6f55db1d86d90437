"""The lab profile forwards the herder's mocap pose to PX4 (ODOMETRY or VISION_POSITION_ESTIMATE) at 30-50 Hz."""
from __future__ import annotations

import asyncio
import time

import pytest

pytestmark = [pytest.mark.timeout(60), pytest.mark.integration, pytest.mark.realtime]


@pytest.mark.parametrize("message, counter", [("odometry", "odometry"),
                                              ("vision_position_estimate", "vision_position_estimates")])
async def test_the_herders_pose_reaches_the_vehicle(sim_factory, service_factory, message, counter):
    sim, ports = sim_factory()
    await service_factory(ports, forward_mocap=True, mocap_forward_message=message, mocap_forward_rate_hz=40.0)
    await asyncio.sleep(0.5)  # let the forwarder start

    def count() -> tuple[int, float]:  # read on the vehicle's thread, with the instant it was read
        return getattr(sim.runner.vehicle.counters, counter), time.monotonic()

    before, t_before = await sim.call_async(count)
    await asyncio.sleep(2.0)
    after, t_after = await sim.call_async(count)
    rate_hz = (after - before) / (t_after - t_before)
    assert 30.0 <= rate_hz <= 50.0, rate_hz
    # what arrives is the herder's pose, in PX4's NED frame
    _, last = await sim.call_async(lambda: sim.runner.vehicle.last_vision)
    herder = await sim.call_async(lambda: sim.runner.vehicle.quadrotor.position_ned.copy())
    assert abs(last.x - herder[0]) < 0.05 and abs(last.y - herder[1]) < 0.05 and abs(last.z - herder[2]) < 0.05


async def test_herd_relay_forwards_the_herders_pose_from_a_process_of_its_own(sim_factory, tmp_path):
    """``herd relay`` (no service running) reads the simulator's NatNet and forwards ODOMETRY at 30-50 Hz over
    its own link, after giving the vehicle the global origin it lacks; SIGINT stops it cleanly."""
    import os
    import signal
    import subprocess
    import sys

    sim, ports = sim_factory()
    log_file = tmp_path / "relay.log"
    env = {k: v for k, v in os.environ.items() if not k.startswith("HERD_")}
    env.update(HERD_PROFILE="sitl", HERD_PROFILES__SITL__MOCAP__COMMAND_PORT=str(ports[2]),
               HERD_PROFILES__SITL__VEHICLE__RELAY_URL=f"udpin://127.0.0.1:{ports[1]}")
    with open(log_file, "w") as out:
        relay = subprocess.Popen([sys.executable, "-m", "herd.cli", "relay", "--report-period", "0.5"], env=env,
                                 stdout=out, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 30
        while await sim.call_async(lambda: sim.runner.vehicle.counters.odometry) < 40:
            assert relay.poll() is None and time.monotonic() < deadline, log_file.read_text()
            await asyncio.sleep(0.2)
        before, t_before = await sim.call_async(lambda: (sim.runner.vehicle.counters.odometry, time.monotonic()))
        await asyncio.sleep(2.0)
        after, t_after = await sim.call_async(lambda: (sim.runner.vehicle.counters.odometry, time.monotonic()))
        assert 30.0 <= (after - before) / (t_after - t_before) <= 50.0
        assert await sim.call_async(lambda: sim.runner.vehicle.global_origin) is not None
        _, last = await sim.call_async(lambda: sim.runner.vehicle.last_vision)
        herder = await sim.call_async(lambda: sim.runner.vehicle.quadrotor.position_ned.copy())
        assert abs(last.x - herder[0]) < 0.05 and abs(last.y - herder[1]) < 0.05
    finally:
        relay.send_signal(signal.SIGINT)
        code = relay.wait(20)
    assert code == 0, log_file.read_text()
    assert "herder tracked; vehicle link up" in log_file.read_text()
