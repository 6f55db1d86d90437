"""Real PX4 SITL in a private network namespace: the harness of tests/px4/ and bench/px4_sitl.py.

PX4 SITL's UDP ports are fixed (14540/14580, 18570/14550, 19410/19450, ...), so each flight runs in a
network namespace of its own, with only a loopback: nothing collides with another engineer's tests or
another PX4 on the machine. :func:`run_in_private_netns` runs a coroutine on a thread that has
unshared its network namespace (Linux, root); every socket, thread and process the coroutine starts
(the service, MAVSDK, the coupled world's thread, PX4 itself) lives in that namespace.

:func:`px4_installation` is ``$HERD_PX4_SITL`` (a directory or a .tar.gz), or None (tests skip, with
HOW_TO_GET_PX4). :class:`Px4Stack` is the lab in a box: the coupled world (``herd sim --vehicle px4``, a
process, which runs PX4 with the lab's parameters) and the service in its ``sitl`` profile.
"""
from __future__ import annotations

import asyncio
import contextlib
import ctypes
import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Awaitable, Callable

import numpy as np

from gcs.config import ServiceSettings
from gcs.mission import MissionRequest
from gcs.service import HerdingService
from gcs.sim_control import SimControlError
from herd.simulator import UdpSimControl, free_udp_port
from planning.scenario import Scenario
from sim.px4_sitl import ALREADY_RUNNING_LINE, GroundTruthReader, Px4Ports, _die_with_parent, _instance_in_use
from sim.runner import herder_start_ned

ROOT = Path(__file__).resolve().parents[2]
PX4_ENV = "HERD_PX4_SITL"
HOW_TO_GET_PX4 = (f"set {PX4_ENV} to a PX4 SITL with SIH (a directory holding bin/px4 and etc/, or its .tar.gz): "
                  "PX4's prebuilt SITL package (the px4 .deb installs /opt/px4), the px4io/px4-sitl image's "
                  "/opt/px4, or a build with docs/px4/herd.px4board; docs/px4.md, 'Getting PX4'")
CLONE_NEWNET = 0x40000000


class NetnsUnavailable(RuntimeError):
    """No private network namespace here (not root, or the kernel or container forbids it)."""


def px4_installation() -> Path | None:
    """``$HERD_PX4_SITL`` as a path, or None when it is unset (the caller skips, with HOW_TO_GET_PX4)."""
    value = os.environ.get(PX4_ENV)
    if not value:
        return None
    path = Path(value)
    return path if path.is_absolute() else (ROOT / path).resolve()


def run_in_private_netns(coro_fn: Callable[[], Awaitable[Any]], timeout_s: float = 600.0) -> Any:
    """``asyncio.run(coro_fn())`` on a thread in a new network namespace with its loopback up.

    Raises :class:`NetnsUnavailable` when the namespace cannot be made, and re-raises what the
    coroutine raised.
    """
    if os.geteuid() != 0:
        raise NetnsUnavailable("a private network namespace needs root (PX4's ports are fixed)")
    box: dict[str, Any] = {}

    def main() -> None:
        try:
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            if libc.unshare(CLONE_NEWNET) != 0:
                raise NetnsUnavailable(f"unshare(CLONE_NEWNET) failed: {os.strerror(ctypes.get_errno())}")
            subprocess.run(["ip", "link", "set", "lo", "up"], check=True, capture_output=True)
            box["value"] = asyncio.run(coro_fn())
        except BaseException as exc:  # handed to the caller's thread
            box["error"] = exc

    thread = threading.Thread(target=main, name="px4-netns", daemon=True)
    thread.start()
    thread.join(timeout_s)
    if thread.is_alive():
        raise TimeoutError(f"the PX4 flight did not finish within {timeout_s:g} s")
    if "error" in box:
        raise box["error"]
    return box.get("value")


class _LoopThread:
    """An event loop on a daemon thread; ``run(coro)`` runs a coroutine there and returns its result."""

    def __init__(self, name: str) -> None:
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, name=name, daemon=True)
        self.thread.start()

    def run(self, coro, timeout_s: float = 10.0):
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout_s)

    def close(self) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5)


def load_scenario(name: str = "thesis_experiment") -> Scenario:
    return Scenario.model_validate_json((ROOT / "scenarios" / f"{name}.json").read_text())


@dataclass
class Px4Stack:
    """PX4 SITL + the coupled world + the service (``sitl`` profile), in the current network namespace.

    As in a lab, each is its own program: the coupled world is ``herd sim --vehicle px4`` (a process: it
    starts PX4 with the lab's parameters, reads its ground truth, streams NatNet), PX4 is the world's
    child, and the service runs in this process (``start_service``) or as ``herd serve``
    (:class:`ServeProcess`). :attr:`observer` watches PX4 on its GCS link (ground truth, modes, arming,
    real-time factor) for the test. ``work_dir`` holds the consoles (world.log, px4.log) and the data.
    """

    installation: Path
    work_dir: Path
    scenario: Scenario = field(default_factory=load_scenario)
    seed: int = 0
    parameters: dict[str, float] = field(default_factory=dict)  # PX4 parameters on top of the lab set
    # the mocap PX4 flies on; None: the realistic profile's (1 mm, 5-15 ms drawn for the seed), as herd sim's
    mocap_noise_m: float | None = None
    mocap_noise_rad: float = 0.0
    mocap_latency_s: float | None = None
    scenario_path: Path = ROOT / "scenarios" / "thesis_experiment.json"
    world: subprocess.Popen | None = None
    observer: GroundTruthReader | None = None
    service: HerdingService | None = None
    ports: Px4Ports = field(default_factory=Px4Ports)
    control_port: int = 0  # the world's own control port (sim.control), drawn when it starts
    _observer_thread: "_LoopThread" = field(init=False, repr=False)

    @property
    def herder_start_ned(self) -> np.ndarray:
        """Where SIH's origin sits in the arena (the world puts it there)."""
        return herder_start_ned(self.scenario)[0]

    @property
    def world_log(self) -> Path:
        return self.work_dir / "world.log"

    def herder_position(self) -> np.ndarray:
        """The herder's true position now, arena NED (PX4's ground truth through the observer)."""
        assert self.observer is not None and self.observer.truth is not None
        return self.observer.truth.position_ned + self.herder_start_ned

    @property
    def real_time_factor(self) -> float | None:
        return None if self.observer is None else self.observer.real_time_factor

    def service_settings(self) -> ServiceSettings:
        return ServiceSettings(profile="sitl", data_dir=self.work_dir / "data", scenario=self.scenario_path)

    async def start(self, armable_timeout_s: float = 60.0, *, service: bool = True) -> "Px4Stack":
        self.work_dir.mkdir(parents=True, exist_ok=True)
        for instance in range(10):
            if _instance_in_use(instance):
                continue
            self.ports = Px4Ports(instance)
            if await self._start_world(instance):
                break
        else:
            raise AssertionError(f"no PX4 instance started; the world said:\n{self.world_log.read_text()[-3000:]}")
        # On a thread of its own, like the world: the observer keeps time while a test stalls this loop.
        self.observer = GroundTruthReader(self.ports, link="gcs", truth_rate_hz=100.0, estimate_fallback_after_s=None)
        self._observer_thread = _LoopThread("px4-observer")
        self._observer_thread.run(self.observer.start())
        await asyncio.to_thread(self._observer_thread.run, self.observer.wait_for_truth(), 30.0)
        if service:
            self.service = await self.start_service()
            await self.wait_armable(armable_timeout_s)
        return self

    async def _start_world(self, instance: int, timeout_s: float = 60.0) -> bool:
        """``herd sim --vehicle px4`` for this instance; True once it is up, False if the instance was taken."""
        self.control_port = free_udp_port()
        cmd = [sys.executable, "-m", "sim.cli", str(self.scenario_path), "--vehicle", "px4",
               "--px4", str(self.installation), "--px4-instance", str(instance), "--seed", str(self.seed),
               "--noise-rad", repr(self.mocap_noise_rad), "--log-file", str(self.world_log),
               "--status-period-s", "1.0", "--control-port", str(self.control_port)]
        if self.mocap_noise_m is not None:
            cmd += ["--noise-m", repr(self.mocap_noise_m)]
        if self.mocap_latency_s is not None:
            cmd += ["--latency-s", repr(self.mocap_latency_s)]
        for name, value in self.parameters.items():
            cmd += ["--px4-param", f"{name}={value}"]
        stdout = self.work_dir / "world.out"
        env = {k: v for k, v in os.environ.items() if not k.startswith(("HERD_", "PX4_"))}
        env["PYTHONPATH"] = str(ROOT)
        self.world = subprocess.Popen(cmd, cwd=self.work_dir, env=env, stdout=open(stdout, "w"),
                                      stderr=subprocess.STDOUT, start_new_session=True, preexec_fn=_die_with_parent)
        deadline = time.monotonic() + timeout_s
        while "simulator up:" not in stdout.read_text():
            if self.world.poll() is not None:
                if ALREADY_RUNNING_LINE in stdout.read_text() or ALREADY_RUNNING_LINE in self._px4_console():
                    return False
                raise AssertionError(f"herd sim --vehicle px4 exited ({self.world.returncode}):\n"
                                     f"{stdout.read_text()[-3000:]}")
            if time.monotonic() > deadline:
                raise AssertionError(f"herd sim --vehicle px4 not up within {timeout_s:g} s:\n"
                                     f"{stdout.read_text()[-3000:]}")
            await asyncio.sleep(0.1)
        return True

    async def reset_world(self, timeout_s: float = 20.0) -> str:
        """The sheets back where the scenario has them (the world's own command; refused while PX4 is armed).

        The world refuses while it still sees PX4 armed: the observer may have seen the disarm a moment
        before it (two MAVLink readers), so a refusal for that reason is retried until ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                return await UdpSimControl(self.control_port).command("reset")
            except SimControlError as exc:
                if "armed" not in str(exc) or time.monotonic() > deadline:
                    raise
            await asyncio.sleep(0.5)

    def describe(self) -> str:
        """PX4 as the observer sees it, and the end of its console: for a test that timed out waiting on it."""
        if self.observer is None:
            return "PX4 not observed"
        truth = self.observer.truth
        height = "unknown" if truth is None else f"{-truth.position_ned[2]:.2f} m"
        console = "\n".join(self._px4_console().splitlines()[-12:])
        return (f"PX4 {self.observer.mode}, {'armed' if self.observer.armed else 'disarmed'}, height {height}, "
                f"real time x{self.real_time_factor}; its console ends:\n{console}")

    def world_warnings(self) -> list[str]:
        """The coupled world's warnings so far (PX4 silences, a slow real-time factor): for a failed flight."""
        log = self.world_log.read_text(errors="replace") if self.world_log.is_file() else ""
        return [line for line in log.splitlines() if "WARNING" in line or "ERROR" in line][-20:]

    def _px4_console(self) -> str:
        path = self.work_dir / "px4.log"
        return path.read_text(errors="replace") if path.is_file() else ""

    async def start_service(self) -> HerdingService:
        """The service as a lab runs it: the ``sitl`` profile, MAVSDK where this PX4 instance sends."""
        settings = self.service_settings()
        base = settings.profiles["sitl"]
        profile = base.model_copy(update={
            "vehicle": base.vehicle.model_copy(update={"url": self.ports.service_url})})
        service = HerdingService(settings, profile=profile, site=self.scenario)
        await service.start()
        return service

    async def wait_armable(self, timeout_s: float) -> None:
        assert self.service is not None
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not self.service.link.state.armable:
            if loop.time() > deadline:
                said = self.service.link.state.status_texts[-5:]
                raise AssertionError(f"PX4 not armable within {timeout_s:g} s; it said: {said}; "
                                     f"console {self.work_dir / 'px4.log'}")
            await asyncio.sleep(0.1)

    def sheet_displacements(self) -> dict[str, float]:
        """Each untargeted sheet's distance from where the scenario put it, as the service's mocap sees it."""
        assert self.service is not None
        out = {}
        for sheet in self.scenario.obstacles:
            p = self.service.mocap.body(sheet.name).position_ned
            out[sheet.name] = float(np.hypot(p[0] - sheet.x_m, p[1] - sheet.y_m))
        return out

    async def stop(self) -> None:
        if self.service is not None:
            await self.service.stop()
            self.service = None
        if self.observer is not None:
            self._observer_thread.run(self.observer.stop())
            self._observer_thread.close()
            self.observer = None
        if self.world is not None:
            if self.world.poll() is None:
                self.world.send_signal(signal.SIGTERM)
                try:
                    await asyncio.to_thread(self.world.wait, 20)
                except subprocess.TimeoutExpired:
                    self.world.kill()
                    self.world.wait(5)
            self.world = None


# -- flights --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TruthSample:
    t_s: float  # time.monotonic()
    position_ned: tuple[float, float, float]  # the herder's true position, arena frame
    mode: str  # PX4's flight mode (its HEARTBEAT)
    armed: bool


class TruthRecorder:
    """Samples the herder's ground truth and PX4's mode at ``rate_hz`` until stopped: ``async with``."""

    def __init__(self, stack: Px4Stack, rate_hz: float = 50.0) -> None:
        self.stack = stack
        self.period_s = 1.0 / rate_hz
        self.samples: list[TruthSample] = []
        self._task: asyncio.Task | None = None

    def now(self) -> TruthSample:
        observer = self.stack.observer
        assert observer is not None
        p = self.stack.herder_position()
        return TruthSample(time.monotonic(), (float(p[0]), float(p[1]), float(p[2])), observer.mode, observer.armed)

    async def _run(self) -> None:
        while True:
            self.samples.append(self.now())
            await asyncio.sleep(self.period_s)

    async def __aenter__(self) -> "TruthRecorder":
        self._task = asyncio.create_task(self._run())
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        # The last sample is the state when recording stopped: a wait on the observer that ended just now
        # (PX4 disarmed) may have seen a change the 50 Hz loop had not sampled yet.
        if exc[0] is None:
            self.samples.append(self.now())

    def after(self, t_s: float) -> list[TruthSample]:
        return [s for s in self.samples if s.t_s >= t_s]

    def mode_changes(self, after_s: float = 0.0) -> list[TruthSample]:
        out: list[TruthSample] = []
        for s in self.after(after_s):
            if not out or (s.mode, s.armed) != (out[-1].mode, out[-1].armed):
                out.append(s)
        return out


@dataclass(frozen=True)
class MissionResult:
    phase: str
    reason: str
    score: Any  # telemetry.recording.score.Score
    sheet_moved_m: dict[str, float]  # each untargeted sheet's displacement at the end (mocap)
    events: list[Any]
    last_herder_xy: tuple[float, float] | None = None  # where the herder came to rest (mocap)


async def fly_mission(stack: Px4Stack, timeout_s: float = 150.0) -> MissionResult:
    """One whole mission on the stack's site (the thesis experiment by default), to its end."""
    assert stack.service is not None
    record = await stack.service.start_mission(MissionRequest(stack.scenario))
    outcome = await asyncio.wait_for(record.task, timeout_s)
    await asyncio.to_thread(record.recorder.close)
    store = stack.service.store
    assert store is not None
    herder = stack.service.mocap.body(stack.scenario.herder.name).position_ned
    return MissionResult(outcome.phase.value, outcome.reason, store.score(record.id), stack.sheet_displacements(),
                         list(store.events(record.id)), (float(herder[0]), float(herder[1])))


@dataclass(frozen=True)
class HoldResult:
    errors: np.ndarray  # true position - setpoint (arena NED, m) at 50 Hz over the measuring window
    setpoint: np.ndarray
    landing_offset_m: float  # how far from the held point (horizontally) PX4 touched down after Hold, Land
    landing_excursion_m: float  # the farthest it went from the held point on the way (horizontally)


async def hold_position(stack: Px4Stack, height_m: float = 1.0, settle_s: float = 8.0,
                        measure_s: float = 20.0, hold_before_land_s: float = 2.0) -> HoldResult:
    """Arm, take off, then hold the start point at ``height_m`` in offboard through the service's link.

    Measures the true position minus the setpoint at 50 Hz over ``measure_s`` after ``settle_s``; then
    leaves offboard (PX4 holds), lands after ``hold_before_land_s``, and measures where PX4 went meanwhile.
    Run it on the service's control loop (``stack.service.control.call``), where the vehicle link lives.
    """
    assert stack.service is not None
    link = stack.service.link
    await link.arm()
    await link.takeoff(height_m)
    await asyncio.sleep(10.0)
    setpoint = np.array([stack.herder_start_ned[0], stack.herder_start_ned[1], -height_m])
    await link.start_offboard(setpoint)
    period = 1.0 / link.settings.setpoint_rate_hz
    recorder = TruthRecorder(stack)
    async with recorder:
        t0 = time.monotonic()
        while time.monotonic() - t0 < settle_s + measure_s:
            link.send_setpoint(setpoint)
            await asyncio.sleep(period)
        errors = np.array([s.position_ned for s in recorder.after(t0 + settle_s)]) - setpoint
        t_leave = time.monotonic()
        await link.stop_offboard()
        await asyncio.sleep(hold_before_land_s)
        await link.land()
        deadline = time.monotonic() + 30.0
        while stack.observer is not None and stack.observer.armed and time.monotonic() < deadline:
            await asyncio.sleep(0.1)
    way = np.array([s.position_ned[:2] for s in recorder.after(t_leave)]) - setpoint[:2]
    offsets = np.hypot(way[:, 0], way[:, 1])
    return HoldResult(errors, setpoint, float(offsets[-1]), float(offsets.max()))


# -- the service as its own process (to kill it) ------------------------------------------------------

TOKEN = "px4-test-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


class ServeProcess:
    """``herd serve --profile sitl`` as a process of its own, pointed at the stack's PX4 and NatNet server
    (``args``: more of its options, e.g. ``--px4 PATH`` to have it start PX4 and the world itself)."""

    def __init__(self, stack: Px4Stack, log_name: str = "serve.log", args: tuple[str, ...] = (),
                 forward_mocap: bool = True) -> None:
        self.stack = stack
        self.args = args
        self.forward_mocap = forward_mocap  # False: a RelayProcess forwards it
        self.log_file = stack.work_dir / log_name
        self.proc: subprocess.Popen | None = None
        self.url = ""

    def start(self, timeout_s: float = 60.0) -> "ServeProcess":
        env = herd_env(self.stack)
        env.update(HERD_API_TOKEN=TOKEN, HERD_DATA_DIR=str(self.stack.work_dir / "data"),
                   HERD_PROFILES__SITL__VEHICLE__FORWARD_MOCAP=str(self.forward_mocap).lower())
        self.proc = subprocess.Popen([sys.executable, "-m", "herd.cli", "serve", "--port", "0", *self.args],
                                     cwd=self.stack.work_dir, env=env, stdout=open(self.log_file, "w"),
                                     stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + timeout_s
        while not (found := re.search(r"Uvicorn running on (http://127\.0\.0\.1:\d+)", self.log_file.read_text())):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"herd serve did not start:\n{self.log_file.read_text()[-3000:]}")
            time.sleep(0.1)
        self.url = found.group(1)
        return self

    async def until(self, client, path: str, ok, timeout_s: float, what: str) -> dict:
        """GET ``path`` of this service until ``ok(body)`` (:func:`support.serve.until`)."""
        from support.serve import until

        return await until(client, path, ok, timeout_s, what)

    def kill(self) -> None:
        assert self.proc is not None
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)

    def stop(self) -> None:
        stop_process(self.proc, signal.SIGTERM)


def stop_process(proc: subprocess.Popen | None, sig: int) -> None:
    """Stop ``proc`` with ``sig`` if it still runs; kill it if it has not stopped 20 s later."""
    if proc is not None and proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def herd_env(stack: Px4Stack) -> dict[str, str]:
    """The environment of a ``herd`` command in the ``sitl`` profile, pointed at the stack's PX4 instance."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("HERD_")}
    env.update(PYTHONPATH=str(ROOT), HERD_PROFILE="sitl",
               HERD_SCENARIO=str(ROOT / "scenarios" / "thesis_experiment.json"),
               HERD_PROFILES__SITL__VEHICLE__URL=stack.ports.service_url,
               HERD_PROFILES__SITL__VEHICLE__RELAY_URL=stack.ports.relay_url)
    stack.work_dir.mkdir(parents=True, exist_ok=True)
    return env


class RelayProcess:
    """``herd relay --profile sitl`` as a process of its own: the mocap forwarded to PX4 apart from the service."""

    def __init__(self, stack: Px4Stack, log_name: str = "relay.log") -> None:
        self.stack = stack
        self.log_file = stack.work_dir / log_name
        self.proc: subprocess.Popen | None = None

    def start(self, timeout_s: float = 60.0) -> "RelayProcess":
        self.proc = subprocess.Popen([sys.executable, "-m", "herd.cli", "relay", "--report-period", "1"],
                                     cwd=self.stack.work_dir, env=herd_env(self.stack),
                                     stdout=open(self.log_file, "w"), stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + timeout_s
        while not any(int(n) > 0 for n in re.findall(r"(\d+) poses forwarded", self.log_file.read_text())):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"herd relay did not start forwarding:\n{self.log_file.read_text()[-3000:]}")
            time.sleep(0.1)
        return self

    def stop(self) -> None:
        stop_process(self.proc, signal.SIGINT)


@dataclass(frozen=True)
class OffboardLoss:
    herding_height_m: float  # the herder's true height when the service was killed
    max_height_m: float  # the highest it flew after the kill
    mode_changes: list[TruthSample]  # PX4's modes after the kill (time relative: t_s - killed_s)
    killed_s: float
    landed_after_s: float | None  # on the floor (true height below 5 cm), after the kill
    disarmed_after_s: float | None


async def kill_service_mid_herding(stack: Px4Stack, herding_s: float = 4.0, watch_s: float = 25.0, *,
                                   relay: bool = True) -> OffboardLoss:
    """``herd serve`` flies a mission until ``herding_s`` into herding, is SIGKILLed; PX4 is watched after.

    With ``relay``, ``herd relay`` forwards the mocap and lives on (the lab set-up of docs/lab-setup.md);
    without, the service forwards it and the mocap dies with it."""
    import httpx

    forwarding = RelayProcess(stack).start() if relay else None
    serve = ServeProcess(stack, forward_mocap=not relay).start()
    try:
        async with httpx.AsyncClient(base_url=serve.url, timeout=20, headers=AUTH) as client:
            await serve.until(client, "/api/v1/health", lambda h: h["ready"], 90, "the service to be ready")
            started = await client.post("/api/v1/missions", json={"request": {}}, headers=AUTH)
            assert started.status_code == 201, started.text
            mission = started.json()["id"]
            await serve.until(client, f"/api/v1/missions/{mission}", lambda m: m["phase"] == "herding", 90, "herding")
            await asyncio.sleep(herding_s)
        recorder = TruthRecorder(stack)
        async with recorder:
            height = -recorder.now().position_ned[2]
            killed = time.monotonic()
            serve.kill()
            while time.monotonic() - killed < watch_s:
                s = recorder.now()
                if not s.armed and -s.position_ned[2] < 0.05:
                    break
                await asyncio.sleep(0.1)
            await asyncio.sleep(0.5)
    finally:
        serve.stop()
        if forwarding is not None:
            forwarding.stop()
    after = recorder.after(killed)
    landed = next((s.t_s - killed for s in after if -s.position_ned[2] < 0.05), None)
    disarmed = next((s.t_s - killed for s in after if not s.armed), None)
    return OffboardLoss(height, max(-s.position_ned[2] for s in after), recorder.mode_changes(killed), killed,
                        landed, disarmed)
