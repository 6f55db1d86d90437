"""Issue 13's failure, over real sockets: ``GET /plans/{id}/cost_map`` of a 4 M-cell plan (100 m x 100 m at
0.05 m), sent while a mission herds, once tripped the setpoint watchdog (the handler built the grid on the
event loop the control loop shared). Now the control loop has its own thread and the cost map is rendered
in a worker process: the mission keeps herding, and ``/health`` keeps answering.

The bound asserted is the safety deadline itself (the watchdog's 0.25 s, with room for a loaded machine);
the figures are printed (the setpoint interval at the hand-off and at the vehicle, ``/health``'s latency).
"""
from __future__ import annotations

import asyncio
import json
import time

import httpx
import pytest

from support.live import SCENARIO, LiveServer

pytestmark = [pytest.mark.timeout(300), pytest.mark.integration, pytest.mark.realtime]
TOKEN = "heavy-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def four_million_cells() -> dict:
    scenario = json.loads(SCENARIO.read_text())
    scenario["arena"] = {"width_m": 100.0, "length_m": 100.0, "resolution_m": 0.05}
    return scenario


async def phase_of(client: httpx.AsyncClient, mission_id: int) -> str:
    return (await client.get(f"/api/v1/missions/{mission_id}")).json()["phase"]


async def poll_health(client: httpx.AsyncClient, stop: asyncio.Event) -> list[float]:
    latencies_s = []
    while not stop.is_set():
        sent = time.monotonic()
        assert (await client.get("/api/v1/health")).status_code == 200
        latencies_s.append(time.monotonic() - sent)
        await asyncio.sleep(0.05)
    return latencies_s


async def test_a_4m_cell_cost_map_during_herding_does_not_trip_the_watchdog(tmp_path):
    live = await asyncio.to_thread(LiveServer(tmp_path / "data", token=TOKEN).start)
    try:
        async with httpx.AsyncClient(base_url=live.url, timeout=120, headers=AUTH) as client:
            # the setup, not what is tested: beside four CPU-bound processes the planner (at nice +10) took over
            # 120 s for these 4 M cells once
            big = await client.post("/api/v1/plans", json={"scenario": four_million_cells()}, timeout=600)
            assert big.status_code == 201, big.text
            big_id = big.json()["id"]
            plan = await client.post("/api/v1/plans", json={})
            assert plan.status_code == 201, plan.text
            started = await client.post("/api/v1/missions", json={"plan_id": plan.json()["id"]})
            assert started.status_code == 201, started.text
            mission_id = started.json()["id"]
            deadline = time.monotonic() + 90
            while (phase := await phase_of(client, mission_id)) != "herding":
                assert phase not in ("failsafe", "aborted", "done") and time.monotonic() < deadline, phase
                await asyncio.sleep(0.1)

            window_from_s = time.monotonic()
            stop = asyncio.Event()
            health = asyncio.create_task(poll_health(client, stop))
            sent = time.monotonic()
            cost_map = await client.get(f"/api/v1/plans/{big_id}/cost_map")
            cost_map_s = time.monotonic() - sent
            await asyncio.sleep(0.5)
            stop.set()
            health_s = await health
            window_to_s = time.monotonic()

            # the head only: parsing 21 MB of JSON here, in the server's process, would hold the interpreter lock
            # the control loop needs (a lab tool is a process of its own)
            assert cost_map.status_code == 200, cost_map.text[:300]
            head = json.loads(cost_map.content[:cost_map.content.index(b', "values_b64"')] + b"}")
            assert head["encoding"] == "base64" and head["rows"] * head["cols"] == 4_000_000
            assert len(cost_map.content) > 4_000_000 * 4 * 4 / 3
            mission = (await client.get(f"/api/v1/missions/{mission_id}")).json()
            assert mission["phase"] in ("herding", "complete", "landing", "done"), mission
            assert not [e for e in mission.get("events", []) if "watchdog" in e["message"]], mission

            record = live.app.state.service.missions[mission_id]
            at_handoff = record.mission.setpoint_timing.snapshot()
            at_vehicle = live.sim.call(lambda: live.sim.runner.vehicle.fresh_setpoints.summary(window_from_s,
                                                                                               window_to_s))
            print(f"\ncost map of 4 M cells: {cost_map_s:.2f} s, {len(cost_map.content) / 1e6:.1f} MB; /health "
                  f"max {max(health_s) * 1e3:.0f} ms over {len(health_s)}; setpoint interval max at the hand-off "
                  f"{at_handoff.max_interval_s * 1e3:.1f} ms (mission so far), at the vehicle during it {at_vehicle}")
            watchdog_s = live.app.state.service.profile.vehicle.watchdog_timeout_s
            assert at_handoff.max_interval_s < watchdog_s and at_vehicle["max_s"] < watchdog_s, at_vehicle
            assert max(health_s) < 2.0  # the API answers throughout (issue 13: stalled 0.9 s)
            await client.post(f"/api/v1/missions/{mission_id}/stop")
    finally:
        await asyncio.to_thread(live.stop)
