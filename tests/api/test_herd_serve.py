"""``herd serve --profile sim`` as a user runs it: one command brings up the simulator, the service, the
web client and, with ``--foxglove-port``, a Foxglove WebSocket server publishing the MCAP export's topics.

The Foxglove side is checked with a client written here with the ``websockets`` package, speaking
Foxglove's WebSocket protocol: the server's ``serverInfo`` and ``advertise``, a ``subscribe``, and a
binary message frame (opcode 1, subscription id, log time, the JSON payload). The protocol was named
``foxglove.websocket.v1``; foxglove-sdk 0.30 names it ``foxglove.sdk.v1`` (the same messages) and
refuses the old name in the handshake, so the client offers both, as the Foxglove app does.
"""
from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
import websockets

from sim.ports import free_loopback_ports
from telemetry.recording.foxglove_messages import SCHEMAS, topics

pytestmark = [pytest.mark.timeout(120), pytest.mark.integration]
ROOT = Path(__file__).resolve().parents[2]
TOKEN = "serve-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
SHEETS = ["sheet1", "sheet2", "sheet3"]
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


@pytest.fixture
def served(tmp_path):
    """``herd serve --profile sim`` in a subprocess; yields (process, URL, Foxglove port, output lines)."""
    # Both picked at once: picked one after the other they were once the same port (CI, stop 22).
    port, foxglove_port = free_loopback_ports(2, socket.SOCK_STREAM)
    env = {**os.environ, "HERD_DATA_DIR": str(tmp_path / "data"), "HERD_API_TOKEN": TOKEN}
    herd = Path(sys.executable).with_name("herd")
    proc = subprocess.Popen([str(herd), "serve", "--profile", "sim", "--port", str(port), "--foxglove-port",
                             str(foxglove_port)], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines: list[str] = []

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line.rstrip())

    import threading

    threading.Thread(target=read, daemon=True).start()
    try:
        yield proc, f"http://127.0.0.1:{port}", foxglove_port, lines
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)


def wait_ready(url: str, proc, lines, timeout_s: float) -> float:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        assert proc.poll() is None, "\n".join(lines)
        try:
            if httpx.get(f"{url}/api/v1/health", timeout=2).json()["ready"]:
                return time.monotonic() - t0
        except httpx.HTTPError:
            pass
        time.sleep(0.25)
    raise AssertionError(f"not ready within {timeout_s} s:\n" + "\n".join(lines))


def sim_pid(lines) -> int:
    said = next(line for line in lines if "started the embedded simulator" in line)
    return int(said.split("(pid ")[1].split(")")[0])


async def foxglove_session(port: int, topic: str) -> tuple[dict, dict, dict, int]:
    """(serverInfo, {topic: channel}, the first message on ``topic`` decoded, its log time)."""
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS,
                                  open_timeout=10) as ws:
        assert ws.subprotocol in SUBPROTOCOLS
        info, channels = None, {}
        while info is None or set(channels) < set(topics(SHEETS)):
            frame = json.loads(await asyncio.wait_for(ws.recv(), 10))
            if frame["op"] == "serverInfo":
                info = frame
            elif frame["op"] == "advertise":
                channels.update({c["topic"]: c for c in frame["channels"]})
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channels[topic]["id"]}]}))
        while True:
            frame = await asyncio.wait_for(ws.recv(), 10)
            if isinstance(frame, bytes) and frame[0] == 0x01:
                subscription, log_time_ns = struct.unpack_from("<IQ", frame, 1)
                assert subscription == 7
                return info, channels, json.loads(frame[13:]), log_time_ns


def test_herd_serve_sim_brings_up_the_simulator_and_foxglove(served):
    proc, url, foxglove_port, lines = served
    ready_after_s = wait_ready(url, proc, lines, 30)
    assert any("started the embedded simulator" in line for line in lines), lines
    assert any(f"Foxglove live on ws://127.0.0.1:{foxglove_port}" in line for line in lines), lines
    print(f"ready {ready_after_s:.1f} s after start")
    vehicle = httpx.get(f"{url}/api/v1/vehicle", headers=AUTH).json()
    assert vehicle["connected"] and not vehicle["armed"]
    assert httpx.post(f"{url}/api/v1/sim/reset", headers=AUTH).json()["reset"] is True

    info, channels, herder, log_time_ns = asyncio.run(foxglove_session(foxglove_port, "/herder"))
    assert info["name"] == "herding-gcs"
    for topic, (schema, _) in topics(SHEETS).items():  # the MCAP export's topics and schemas, live
        assert channels[topic]["schemaName"] == schema and channels[topic]["encoding"] == "json", topic
        assert json.loads(channels[topic]["schema"]) == SCHEMAS[schema]
    mocap = {b["name"]: b["position_ned"] for b in httpx.get(f"{url}/api/v1/mocap", headers=AUTH).json()["bodies"]}
    assert herder["frame_id"] == "ned"
    position = herder["pose"]["position"]
    assert [position["x"], position["y"], position["z"]] == pytest.approx(mocap["herder"], abs=0.02)
    assert abs(log_time_ns / 1e9 - time.time()) < 10

    pid = sim_pid(lines)
    proc.send_signal(signal.SIGINT)
    proc.wait(30)
    assert any("simulator stopped" in line for line in lines), lines
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_the_shipped_layout_is_the_one_the_code_makes():
    from herd.foxglove_live import layout

    assert json.loads((ROOT / "docs" / "foxglove-layout.json").read_text()) == json.loads(layout())


def children_of(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` now (Linux /proc)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # gone meanwhile
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def wait_gone(pids: list[int], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    for pid in pids:
        while True:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                break
            assert time.monotonic() < deadline, f"{what} (pid {pid}) outlived the killed herd serve"
            time.sleep(0.1)


def test_herd_serve_killed_alone_leaves_no_worker_nor_simulator_behind(served):
    """SIGKILL to herd serve's own pid (a crash, the OOM killer), not its process group: its plan workers
    held their own pool's pipes open and stayed behind, one per pool, 72 MB each."""
    proc, url, _, lines = served
    wait_ready(url, proc, lines, 30)
    made = httpx.post(f"{url}/api/v1/plans", headers=AUTH, json={}, timeout=60)
    assert made.status_code in (200, 201), made.text  # planned in a worker process
    children = children_of(proc.pid)
    simulator = sim_pid(lines)
    workers = [pid for pid in children if pid != simulator]
    assert simulator in children and workers, (children, simulator)
    proc.kill()
    proc.wait(10)
    wait_gone([simulator, *workers], 10, "a child")


def test_a_killed_herd_serve_leaves_no_simulator_behind(served):
    proc, url, _, lines = served
    wait_ready(url, proc, lines, 30)
    pid = sim_pid(lines)
    os.killpg(proc.pid, signal.SIGKILL)  # herd serve's own process group: the simulator runs in its own
    proc.wait(10)
    wait_gone([pid], 10, "the simulator")
