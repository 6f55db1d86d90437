"""The embedded simulator as the offline tools use it: a subprocess on free loopback ports, and the
service's ``sim`` profile pointed at it (``herd demo``, ``herd serve --profile sim``, the benchmarks,
the tests' live stack); and :class:`UdpSimControl`, the service's :class:`~gcs.sim_control.SimControl`
over the simulator's own control port (:mod:`sim.control`)."""
from __future__ import annotations

import asyncio
import itertools
import signal
import subprocess
import sys
import time
from pathlib import Path

from gcs.config import Profile, ServiceSettings, VehicleLinkSettings
from gcs.service import HerdingService
from gcs.sim_control import SimControlError
from sim import control
from sim.ports import SimPorts, free_loopback_ports
from telemetry.mocap.client import MocapSettings


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing is bound to right now (e.g. for the simulator's control port)."""
    return free_loopback_ports(1)[0]


def _die_with_parent() -> None:
    """In the simulator's process, before it runs: SIGTERM when its parent dies (Linux ``prctl``
    PR_SET_PDEATHSIG), so a ``herd serve`` that is killed leaves no simulator behind."""
    import ctypes

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass  # not Linux: stop_simulator is the only way down


def start_simulator(scenario_path: Path, ports: SimPorts, log_file: Path, *, seed: int = 0,
                    control_port: int | None = None, extra: list[str] | None = None,
                    die_with_parent: bool = False) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "sim.cli", str(scenario_path), "--mavlink-port", str(ports.mavlink),
           "--gcs-port", str(ports.gcs), "--natnet-command-port", str(ports.natnet_command),
           "--natnet-data-port", str(ports.natnet_data), "--seed", str(seed), "--log-file", str(log_file),
           *([] if control_port is None else ["--control-port", str(control_port)]), *(extra or [])]
    return _spawn(cmd, log_file, die_with_parent)


def start_px4_world(scenario_path: Path, installation: Path, natnet_command_port: int, log_file: Path, *,
                    seed: int = 0, control_port: int | None = None) -> subprocess.Popen:
    """``herd sim --vehicle px4``: PX4 SITL from ``installation`` (on PX4's own ports) and the herding world
    around it, NatNet on ``natnet_command_port`` (the sitl profile's mocap); it dies with this process."""
    cmd = [sys.executable, "-m", "sim.cli", str(scenario_path), "--vehicle", "px4", "--px4", str(installation),
           "--natnet-command-port", str(natnet_command_port), "--natnet-data-port", str(natnet_command_port + 1),
           "--seed", str(seed), "--log-file", str(log_file),
           *([] if control_port is None else ["--control-port", str(control_port)])]
    return _spawn(cmd, log_file, die_with_parent=True)


def _spawn(cmd: list[str], log_file: Path, die_with_parent: bool) -> subprocess.Popen:
    log_file.parent.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=open(log_file.with_suffix(".stderr"), "w"),
                            start_new_session=True, preexec_fn=_die_with_parent if die_with_parent else None)


def stop_simulator(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def sim_profile(ports: SimPorts, base: Profile | None = None, **vehicle) -> Profile:
    """The ``sim`` profile pointed at a simulator on ``ports``; ``vehicle`` overrides link settings."""
    base = base or ServiceSettings().profiles["sim"]
    link = base.vehicle.model_dump() | {"url": f"udpin://127.0.0.1:{ports.gcs}"} | vehicle
    mocap = base.mocap.model_dump() | {"command_port": ports.natnet_command}
    return base.model_copy(update={"vehicle": VehicleLinkSettings.model_validate(link),
                                   "mocap": MocapSettings.model_validate(mocap)})


async def connect_when_ready(service: HerdingService, sim: subprocess.Popen, timeout_s: float = 20.0) -> None:
    """The simulator takes a moment to bind its ports: retry the mocap handshake until it answers."""
    deadline = time.monotonic() + timeout_s
    while True:
        if sim.poll() is not None:
            raise RuntimeError(f"the simulator exited with code {sim.returncode}; see its log")
        try:
            await service.start()
            return
        except ConnectionError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)  # start() stopped the mocap client again: it may simply be called again


class _Replies(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.replies: asyncio.Queue[bytes] = asyncio.Queue()

    def datagram_received(self, data: bytes, addr) -> None:
        self.replies.put_nowait(data)


class UdpSimControl:
    """:class:`gcs.sim_control.SimControl` over the simulator's control port on 127.0.0.1 (:mod:`sim.control`)."""

    def __init__(self, port: int, timeout_s: float = 5.0) -> None:
        self.port = port
        self.timeout_s = timeout_s
        self._ids = itertools.count(1)

    async def command(self, name: str, **arguments) -> str:
        """Send one command and wait for its answer; :class:`~gcs.sim_control.SimControlError` when refused
        or unanswered."""
        return str((await self._ask(name, arguments)).get("message", ""))

    async def setpoint_timing(self, from_s: float | None = None, to_s: float | None = None,
                              nominal_s: float | None = None) -> dict:
        """The fresh setpoints' intervals at the simulated vehicle (:mod:`sim.setpoint_timing`) in a window of
        this host's monotonic clock: ``n``, ``p50_s``, ``p99_s``, ``p999_s``, ``max_s``, ``gaps`` (and, given the
        period ``nominal_s``, ``deviation_p50_s`` and ``deviation_p99_s``)."""
        window = {k: v for k, v in (("from_s", from_s), ("to_s", to_s), ("nominal_s", nominal_s)) if v is not None}
        return dict((await self._ask("setpoint_timing", window)).get("result") or {})

    async def _ask(self, name: str, arguments: dict) -> dict:
        loop = asyncio.get_running_loop()
        transport, protocol = await loop.create_datagram_endpoint(_Replies, remote_addr=("127.0.0.1", self.port))
        request_id = next(self._ids)
        try:
            transport.sendto(control.encode({"id": request_id, "command": name, **arguments}))
            deadline = loop.time() + self.timeout_s
            while True:
                try:
                    reply = control.decode(await asyncio.wait_for(protocol.replies.get(),
                                                                  max(0.0, deadline - loop.time())))
                except TimeoutError:
                    raise SimControlError(f"no answer from the simulator's control port 127.0.0.1:{self.port} "
                                          f"within {self.timeout_s:g} s: is the simulator running?") from None
                except ValueError:
                    continue
                if reply.get("id") == request_id:
                    break
        finally:
            transport.close()
        if not reply.get("ok"):
            raise SimControlError(str(reply.get("error", "refused")))
        return reply

    async def reset(self) -> str:
        return await self.command("reset")
