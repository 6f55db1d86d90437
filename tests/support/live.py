"""The whole stack on loopback: a real uvicorn server with the service, over the embedded simulator.

The simulator runs on its own thread (:class:`sim.thread.SimThread`), or with ``simulator="process"`` in
a process of its own as under ``herd serve`` (so that nothing the service's process does can delay the
vehicle's clock: the benchmarks that time the vehicle use it), with its control port either way (so
``POST /api/v1/sim/reset`` works as under ``herd serve --profile sim``). uvicorn runs the app, and with
it the service's mocap ingest and vehicle link (and any ``companions``, e.g. the Foxglove server), on a
second thread with its own event loop. Used by the API and browser tests and by ``bench/api.py``;
``python tests/support/live.py`` starts it by hand (it prints the URL and the token) for looking at the
web client.
"""
from __future__ import annotations

import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import httpx
import uvicorn

from api.app import create_app
from gcs.config import ServiceSettings
from gcs.service import HerdingService
from herd.simulator import UdpSimControl, sim_profile, start_simulator, stop_simulator
from planning.scenario import Scenario
from sim.ports import SimPorts, free_loopback_ports
from sim.runner import SimConfig
from sim.thread import SimThread

# The repository's scenario (the stack is for tests, benchmarks and a look at the web client).
SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "thesis_experiment.json"


@dataclass
class LiveServer:
    data_dir: Path
    token: str = "live-stack-token"
    read_token: str = "live-stack-read-token"
    scenario_path: Path = SCENARIO
    port: int = 0
    sim: SimThread | None = None
    app: object = None
    server: uvicorn.Server | None = None
    thread: threading.Thread | None = None
    recorder_factory: object = None  # None: the service's default (the telemetry store in data_dir)
    companions: list = field(default_factory=list)  # api.app.Companion, run with the app
    desired_time_s: float | None = None  # the site's desired time, when a test wants shorter missions
    simulator: Literal["thread", "process"] = "thread"
    seed: int = 0  # the simulator's
    settings: dict[str, Any] = field(default_factory=dict)  # ServiceSettings overrides (limits, plan store, ...)
    sim_process: Any = None  # the simulator's subprocess.Popen, with simulator="process"
    control_port: int = 0  # the simulator's control port
    errors: list[BaseException] = field(default_factory=list)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, ready_timeout_s: float = 30.0) -> "LiveServer":
        ports, control_port = SimPorts.free_with_control()
        self.control_port = control_port
        scenario = Scenario.model_validate_json(self.scenario_path.read_text())
        if self.simulator == "process":
            self.sim_process = start_simulator(self.scenario_path, ports, self.data_dir / "sim.log", seed=self.seed,
                                               control_port=control_port, die_with_parent=True)
        else:
            config = SimConfig(mavlink_port=ports.mavlink, gcs_port=ports.gcs, natnet_command_port=ports.natnet_command,
                               natnet_data_port=ports.natnet_data, control_port=control_port, seed=self.seed)
            self.sim = SimThread(scenario, config).start()
        settings = ServiceSettings(profile="sim", data_dir=self.data_dir, scenario=self.scenario_path,
                                   **self.settings)
        site = None if self.desired_time_s is None else scenario.model_copy(
            update={"desired_time_s": self.desired_time_s})
        service = HerdingService(settings, profile=sim_profile(ports), site=site,
                                 recorder_factory=self.recorder_factory, sim_control=UdpSimControl(control_port))
        app = self.app = create_app(settings, service=service, api_token=self.token, read_token=self.read_token,
                                    companions=self.companions)
        (self.port,) = free_loopback_ports(1, socket.SOCK_STREAM)
        self.server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=self.port, log_level="warning"))
        self.thread = threading.Thread(target=self._serve, name="uvicorn", daemon=True)
        self.thread.start()
        self.wait_ready(ready_timeout_s)
        return self

    def _serve(self) -> None:
        try:
            self.server.run()
        except BaseException as exc:  # reported by wait_ready / stop
            self.errors.append(exc)

    def wait_ready(self, timeout_s: float) -> dict:
        """Until /health says ready (vehicle connected, mocap fresh); raise with its problems if never."""
        deadline = time.monotonic() + timeout_s
        last: dict | str = "no answer"
        while time.monotonic() < deadline:
            if self.errors:
                raise RuntimeError(f"uvicorn failed: {self.errors[0]!r}")
            try:
                last = httpx.get(f"{self.url}/api/v1/health", timeout=2.0).json()
                if last.get("ready"):
                    return last
            except httpx.HTTPError as exc:
                last = repr(exc)
            time.sleep(0.2)
        raise TimeoutError(f"the service was not ready within {timeout_s} s: {last}")

    def stop(self) -> None:
        if self.server is not None:
            self.server.should_exit = True
        if self.thread is not None:
            self.thread.join(20)
        if self.sim is not None:
            self.sim.stop()
        if self.sim_process is not None:
            stop_simulator(self.sim_process)


if __name__ == "__main__":
    import tempfile

    live = LiveServer(Path(tempfile.mkdtemp(prefix="herd-web-"))).start()
    print(f"{live.url}/  token: {live.token}", flush=True)
    try:
        while True:
            time.sleep(1)
    except KeyboardInterrupt:
        pass
    finally:
        live.stop()
