"""SIGKILL of the service mid-mission, all real processes: the simulator (``python -m sim.cli``) and the
service (``herd serve``, driven through its REST API) each in their own process, over loopback.

After the kill the setpoints stop, so the simulator's offboard-loss failsafe takes over (its log says
so, after the kill: with the lab's parameters it lands, COM_OBL_RC_ACT 4); a restarted service finds the
killed mission in the store, marked interrupted, with its telemetry up to at most 1 s before the kill.
"""
from __future__ import annotations

import asyncio
import csv
import io
import os
import signal
import time
from datetime import datetime
from pathlib import Path

import httpx
import pytest

from herd.simulator import start_simulator, stop_simulator
from sim.ports import SimPorts

from support.serve import SCENARIOS, serve, until

pytestmark = [pytest.mark.timeout(180), pytest.mark.integration, pytest.mark.realtime]
TOKEN = "kill-test-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def log_lines_after(log_file: Path, text: str, after_wall: float) -> list[tuple[float, str]]:
    """Lines of the simulator's log (``%(asctime)s`` = local time, ms) containing ``text``, at or after a time."""
    found = []
    for line in log_file.read_text().splitlines():
        if text in line:
            stamp = datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f").timestamp()
            if stamp >= after_wall - 0.001:  # the log stamps are truncated to the millisecond
                found.append((stamp, line))
    return found


async def test_sigkill_mid_mission_failsafe_at_the_vehicle_and_telemetry_kept_and_marked(tmp_path):
    ports = SimPorts.free()
    sim_log = tmp_path / "sim.log"
    sim = start_simulator(SCENARIOS / "thesis_experiment.json", ports, sim_log)
    service = restarted = None
    try:
        service, url = serve(tmp_path, ports, "serve-1.log", TOKEN)
        async with httpx.AsyncClient(base_url=url, timeout=20, headers=AUTH) as client:
            await until(client, "/api/v1/health", lambda h: h["ready"], 60, "the service to be ready")
            plan = await client.post("/api/v1/plans", json={}, headers=AUTH)
            assert plan.status_code == 201, plan.text
            started = await client.post("/api/v1/missions", json={"plan_id": plan.json()["id"]}, headers=AUTH)
            assert started.status_code == 201, started.text
            mission_id = started.json()["id"]
            await until(client, f"/api/v1/missions/{mission_id}", lambda m: m["phase"] == "herding", 60, "herding")
            await asyncio.sleep(2.5)  # a few of the store's commits behind us, one in flight
            assert (await client.get(f"/api/v1/missions/{mission_id}")).json()["phase"] == "herding"

        killed_wall = time.time()
        os.kill(service.pid, signal.SIGKILL)
        assert service.wait(10) == -signal.SIGKILL

        # the setpoints stopped: the simulator's offboard-loss failsafe takes over, after the kill
        deadline = time.monotonic() + 15
        while not (failsafe := log_lines_after(sim_log, "mode=LAND (offboard lost", killed_wall)):
            assert time.monotonic() < deadline, (
                f"no offboard-loss failsafe in {sim_log}:\n{sim_log.read_text()[-3000:]}")
            await asyncio.sleep(0.1)
        left_offboard = log_lines_after(sim_log, "mode=", killed_wall)[0]
        assert left_offboard == failsafe[0], left_offboard  # nothing else moved the vehicle before it
        assert log_lines_after(sim_log, "statustext: Offboard lost", killed_wall)

        # a restarted service finds the mission interrupted, with its telemetry
        restarted, url = serve(tmp_path, ports, "serve-2.log", TOKEN)
        async with httpx.AsyncClient(base_url=url, timeout=20, headers=AUTH) as client:
            row = await until(client, f"/api/v1/missions/{mission_id}", lambda m: True, 60, "the restarted service")
            assert row["phase"] == "interrupted" and row["running"] is False, row
            assert "killed or crashed" in row["reason"]
            exported = await client.get(f"/api/v1/missions/{mission_id}/telemetry", params={"format": "csv"})
            assert exported.status_code == 200
        samples = list(csv.DictReader(io.StringIO(exported.text)))
        assert samples and {s["phase"] for s in samples} >= {"positioning", "herding"}
        # the mission clock's zero in wall time, from the events' (t_s, wall_time) pairs
        offsets = sorted(e["wall_time"] - e["t_s"] for e in row["events"])
        zero_wall = offsets[len(offsets) // 2]
        last_wall = zero_wall + float(samples[-1]["t_s"])
        lost_s = killed_wall - last_wall
        print(f"\nSIGKILL {killed_wall - zero_wall:.2f} s into mission {mission_id}: {len(samples)} samples kept, "
              f"the last {lost_s * 1e3:.0f} ms before the kill lost; offboard-loss failsafe "
              f"{failsafe[0][0] - killed_wall:.2f} s after the kill")
        assert 0.0 <= lost_s <= 1.0
    finally:
        for proc in (service, restarted, sim):  # SIGTERM, then SIGKILL if it lingers
            if proc is not None:
                stop_simulator(proc)
