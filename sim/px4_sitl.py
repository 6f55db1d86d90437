# Over 600 lines: one PX4 SITL installation end to end (find, unpack, parameters, launch, ground truth, stop).
"""Real PX4 in the loop: find an installation, set its parameters, run it, and read its ground truth.

PX4 SITL with SIH (PX4's built-in physics, model ``sihsim_quadx``) is the real flight stack
(commander, navigator, EKF2, the controllers) on this machine. Three pieces, each usable alone:

* :func:`resolve_installation`: a directory holding ``bin/px4`` and ``etc/init.d-posix/rcS`` (an
  extracted tarball, PX4's ``px4`` package's ``/opt/px4``, a build's ``build/px4_sitl_*``), or a
  ``.tar.gz`` of one, unpacked once into a cache directory.
* :class:`Px4Sitl`: runs ``bin/px4 -d`` in a fresh working directory with the parameters given,
  through PX4's own start-up hook (``PX4_PARAM_<NAME>`` environment variables, applied after the
  airframe file). :func:`lab_parameters` is the set ``docs/lab-setup.md`` gives a lab flying on
  mocap; :func:`sih_herder_parameters` makes SIH's quadrotor the herding world's 0.5 kg herder.
* :class:`GroundTruthReader`: the herder's true state, from the MAVLink link PX4 opens for SIH's
  display (local port 19450 + instance, sending to 19410 + instance): HIL_STATE_QUATERNION (SIH's
  ground-truth topics; the reader raises it to ``truth_rate_hz``) and HIL_ACTUATOR_CONTROLS (motor
  commands, from which SIH's own thrust model gives the thrust). Where a PX4 build streams no
  ground truth, the reader falls back to PX4's estimate (LOCAL_POSITION_NED and ATTITUDE_QUATERNION
  on the GCS link's port 14550) and :attr:`GroundTruthReader.source` says so.

Ports are PX4's fixed ones, shifted by the instance number (``px4 -i N``): :class:`Px4Ports`. PX4
also takes a UNIX socket ``/tmp/px4-sock-N`` that network namespaces do not separate, so two PX4
instance 0 on one machine collide whatever their network: ``instance=None`` picks a free one.

What the ground truth is worth (measured facts in ``docs/vehicle-link.md``): HIL_STATE_QUATERNION
carries latitude and longitude in 1e-7 degrees (1.1 cm north, 0.75 cm east at SIH's default home),
altitude in millimetres and velocity in cm/s, each truncated by PX4; the reader undoes the
truncation's bias and smooths the position with the (exact, integrated) velocity, so the herder's
position is good to a few millimetres.
"""
from __future__ import annotations

import asyncio
import contextlib
import hashlib
import logging
import math
import os
import shutil
import signal
import socket
import subprocess
import tarfile
import tempfile
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sim.px4 import px4_mode_name
from sim.quadrotor import GRAVITY_M_S2, QuadrotorParams

log = logging.getLogger(__name__)

SIH_MODEL = "sihsim_quadx"
EARTH_RADIUS_M = 6371000.0  # PX4's CONSTANTS_RADIUS_OF_EARTH (its map projection's sphere)
HERDER_MASS_KG = QuadrotorParams().mass_kg  # the simulator's herder: Bebop-class
SIH_DEFAULT_MASS_KG = 1.0  # SIH_MASS default: the airframe SIH's other defaults are tuned for
STARTED_LINE = "Startup script returned successfully"
ALREADY_RUNNING_LINE = "PX4 server already running"
TRUTH_GAP_WARNING_S = 0.2  # a ground-truth silence worth a warning (the ~125 Hz stream pauses 40-70 ms at times)


class Px4Error(RuntimeError):
    """PX4 could not be found, started or read; the message says what to do."""


@dataclass(frozen=True)
class Px4Ports:
    """PX4 SITL's UDP ports for one instance (``etc/init.d-posix/px4-rc.mavlink``)."""

    instance: int = 0

    @property
    def offboard_local(self) -> int:  # PX4 binds; MAVSDK's vehicle end
        return 14580 + self.instance

    @property
    def offboard_remote(self) -> int:  # PX4 sends here: the service's udpin://0.0.0.0:14540
        return 14540 + self.instance

    @property
    def gcs_local(self) -> int:  # QGroundControl's link
        return 18570 + self.instance

    gcs_remote: int = 14550  # the GCS link sends here until a GCS talks to it (the same for every instance)

    @property
    def sih_local(self) -> int:  # the SIH display link: ground truth and motor outputs
        return 19450 + self.instance

    @property
    def sih_remote(self) -> int:
        return 19410 + self.instance

    @property
    def payload_remote(self) -> int:  # PX4's onboard-payload link sends here: ``herd relay``'s link
        return 14030 + self.instance

    @property
    def service_url(self) -> str:
        """The MAVSDK URL of the ``sitl`` profile for this instance."""
        return f"udpin://0.0.0.0:{self.offboard_remote}"

    @property
    def relay_url(self) -> str:
        """The MAVSDK URL ``herd relay`` forwards the mocap over for this instance (the ``sitl`` profile's
        ``relay_url`` for instance 0)."""
        return f"udpin://0.0.0.0:{self.payload_remote}"


# -- the installation ------------------------------------------------------------------------------

def _is_installation(path: Path) -> bool:
    return (path / "bin" / "px4").is_file() and (path / "etc" / "init.d-posix" / "rcS").is_file()


def default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "herding-gcs" / "px4"


def resolve_installation(path: str | os.PathLike, cache_dir: Path | None = None) -> Path:
    """The PX4 SITL directory that ``path`` names: the directory itself, the one directory inside it,
    or a ``.tar.gz`` of either, unpacked into ``cache_dir`` (once per tarball content)."""
    given = Path(path).expanduser()
    if not given.exists():
        raise Px4Error(f"no PX4 SITL at {given}: give the extracted directory or the .tar.gz "
                       "(docs/px4.md, 'Getting PX4', says how to get one)")
    if given.is_file():
        given = _unpack(given, cache_dir or default_cache_dir())
    for candidate in (given, *sorted(p for p in given.iterdir() if p.is_dir())):
        if _is_installation(candidate):
            return candidate.resolve()
    raise Px4Error(f"{given} holds no PX4 SITL: expected bin/px4 and etc/init.d-posix/rcS in it or in a "
                   "directory inside it")


def _unpack(tarball: Path, cache_dir: Path) -> Path:
    digest = hashlib.sha256(tarball.read_bytes()).hexdigest()[:16]
    target = cache_dir / f"{tarball.name.split('.')[0]}-{digest}"
    if target.is_dir():
        return target
    cache_dir.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".unpack-", dir=cache_dir))
    try:
        with tarfile.open(tarball) as tar:
            if hasattr(tarfile, "data_filter"):
                tar.extractall(staging, filter="data")
            else:  # Python without extraction filters (before 3.11.4)
                tar.extractall(staging)  # noqa: S202 - a tarball the user named
        try:
            staging.rename(target)
        except OSError:  # another process unpacked the same tarball first
            shutil.rmtree(staging, ignore_errors=True)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return target


# -- parameters ------------------------------------------------------------------------------------

def lab_parameters() -> dict[str, float]:
    """PX4 parameters for indoor flight on the mocap pose the service forwards (``docs/lab-setup.md``).

    External vision is the only position, height and yaw source, trusted as mocap deserves; GPS, the
    magnetometer and the barometer are off; EKF2's fusion horizon is the mocap's delay, not the 100 ms
    and more of sensors a mocap quad does not carry; losing the offboard stream (0.5 s) or the RC lands,
    it never returns home (PX4's RTL climbs).
    """
    return {
        "EKF2_EV_CTRL": 15,  # fuse vision horizontal + vertical position, velocity, yaw
        "EKF2_HGT_REF": 3,  # height from vision
        "EKF2_EV_DELAY": 15.0,  # ms: mocap latency (5-15 ms) + the forwarding period's mean age
        "EKF2_EVP_NOISE": 0.01,  # m: floor of the position noise PX4 assumes (it takes the message's if larger)
        "EKF2_EVV_NOISE": 0.03,  # m/s
        "EKF2_EVA_NOISE": 0.02,  # rad
        "EKF2_GPS_CTRL": 0,  # no GPS indoors
        "EKF2_MAG_TYPE": 5,  # no magnetometer fusion: vision gives yaw
        "EKF2_BARO_CTRL": 0,  # no barometer: the rotor wash indoors disturbs it, mocap gives height
        "SYS_HAS_GPS": 0,  # and none of them is a preflight requirement
        "SYS_HAS_MAG": 0,
        "EKF2_DELAY_MAX": 30.0,  # ms: EKF2's fusion horizon, at least the largest delay in use (the mocap's)
        "EKF2_ASP_DELAY": 0.0,  # ms: airspeed, optical flow, range finder, auxiliary velocity: not fitted
        "EKF2_OF_DELAY": 0.0,
        "EKF2_RNG_DELAY": 0.0,
        "EKF2_AVEL_DELAY": 0.0,
        "COM_OF_LOSS_T": 0.5,  # s without setpoints before the offboard-loss failsafe
        "COM_OBL_RC_ACT": 4,  # offboard lost: land
        "NAV_RCL_ACT": 3,  # RC lost: land
        "COM_RCL_EXCEPT": 4,  # RC loss alone does not end offboard (the service flies; the pilot takes over by switch)
        "MPC_XY_VEL_MAX": 2.0,  # m/s: the herding controller never asks for more
        # m/s^3 (PX4: 4): an auto mode (the offboard-loss LAND) that takes over a moving herder turns its
        # trajectory down sooner; with 4 PX4's own target rose up to 0.35 m first (docs/px4.md)
        "MPC_JERK_AUTO": 8.0,
    }


def sih_herder_parameters(mass_kg: float = HERDER_MASS_KG) -> dict[str, float]:
    """What makes PX4's SIH quadrotor the herding world's herder: simulation only, not for a lab.

    SIH's sensors that a lab quad on mocap does not use are off (simulated GPS, magnetometer; the
    range finder a Bebop lacks), ULog logging is off, and the airframe is scaled from SIH's 1 kg to
    ``mass_kg``: mass, rotor thrust and torque, inertia and drag by one factor, so PX4's controllers see
    the same dynamics while the downwash the world computes comes from the herder's real thrust.
    The position controller's gains and EKF2's output time constants are this airframe's tuning (a lab
    tunes its own): with PX4's defaults SIH holds a point on mocap to about 10 cm RMS, with these to
    about 3 cm (docs/vehicle-link.md, section 7).
    """
    k = mass_kg / SIH_DEFAULT_MASS_KG
    return {
        "SENS_EN_GPSSIM": 0,
        "SENS_EN_MAGSIM": 0,
        "SENS_EN_BAROSIM": 0,
        "SYS_HAS_BARO": 0,
        "EKF2_RNG_CTRL": 0,
        "SDLOG_BACKEND": 0,  # no ULog files
        "SIH_MASS": mass_kg,
        "SIH_T_MAX": 5.0 * k,  # N per rotor (SIH default 5 for 1 kg)
        "SIH_Q_MAX": 0.1 * k,  # N m per rotor
        "SIH_IXX": 0.025 * k,
        "SIH_IYY": 0.025 * k,
        "SIH_IZZ": 0.030 * k,
        "SIH_KDV": 1.0 * k,  # N per m/s: linear drag
        "SIH_KDW": 0.025 * k,  # N m per rad/s: angular damping
        "MPC_XY_P": 2.5,  # PX4 default 0.95
        "MPC_Z_P": 1.5,  # 1.0
        "MPC_XY_VEL_P_ACC": 4.0,  # 1.8
        "MPC_XY_VEL_D_ACC": 0.5,  # 0.2
        "EKF2_TAU_VEL": 0.05,  # s: EKF2's output predictor follows its filter faster (default 0.25)
        "EKF2_TAU_POS": 0.05,
    }


def coupled_world_parameters() -> dict[str, float]:
    """What a PX4 SITL that the coupled world attaches to (``herd sim --vehicle px4 --px4-attach``, the docker
    ``sitl`` stack) is started with: the lab's set and the SIH herder's. The service sets MIS_TAKEOFF_ALT."""
    return {**lab_parameters(), **sih_herder_parameters()}


def param_env_file(parameters: Mapping[str, float]) -> str:
    """``parameters`` as the lines of an env file (``PX4_PARAM_NAME=value``) that PX4's rcS applies at start."""
    return "".join(f"{k}={v}\n" for k, v in _param_env(parameters).items())


def _param_env(parameters: Mapping[str, float]) -> dict[str, str]:
    env = {}
    for name, value in parameters.items():
        if not name.replace("_", "").isalnum() or name.upper() != name:
            raise ValueError(f"{name!r} is not a PX4 parameter name")
        env[f"PX4_PARAM_{name}"] = repr(float(value)) if isinstance(value, float) else str(int(value))
    return env


# -- the process -----------------------------------------------------------------------------------

def _instance_in_use(instance: int) -> bool:
    """True if a PX4 server of this instance runs on this machine (its UNIX socket answers)."""
    path = f"/tmp/px4-sock-{instance}"
    if not os.path.exists(path):
        return False
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        try:
            s.connect(path)
        except OSError:
            return False
    return True


class Px4Sitl:
    """One PX4 SITL process with SIH: ``start()``, ``wait_started()``, ``stop()`` (also a context manager).

    ``instance`` None takes the first free instance from 0. The working directory (parameters file,
    dataman, logs) is a fresh temporary directory unless ``work_dir`` is given; PX4's console goes to
    ``log_file`` (default: ``px4.log`` in the working directory). PX4 gets SIGTERM if the thread that
    started it exits, so a killed test or simulator never leaves it running.
    """

    def __init__(self, installation: Path, *, parameters: Mapping[str, float] | None = None,
                 instance: int | None = 0, work_dir: Path | None = None, log_file: Path | None = None,
                 home_lat_lon_alt: tuple[float, float, float] | None = None) -> None:
        self.installation = Path(installation)
        self.parameters = dict(parameters or {})
        self.requested_instance = instance
        self.home_lat_lon_alt = home_lat_lon_alt
        self._own_work_dir = work_dir is None
        self.work_dir = Path(work_dir) if work_dir is not None else None
        self._log_file = log_file
        self.process: subprocess.Popen | None = None
        self.ports = Px4Ports(instance or 0)

    @property
    def log_file(self) -> Path:
        if self._log_file is not None:
            return self._log_file
        if self.work_dir is None:
            raise Px4Error("PX4 has not been started: no log yet")
        return self.work_dir / "px4.log"

    def start(self, started_timeout_s: float = 30.0) -> "Px4Sitl":
        """Start PX4 and wait for its start-up script to finish; another free instance if this one is taken."""
        candidates = [self.requested_instance] if self.requested_instance is not None else list(range(10))
        for instance in candidates:
            if self.requested_instance is None and _instance_in_use(instance):
                continue
            self._spawn(instance)
            if self.wait_started(started_timeout_s):
                return self
            if self.requested_instance is not None:
                break
        text = self.log_tail()
        raise Px4Error(f"PX4 did not start (instances tried: {candidates}); its console:\n{text}"
                       + ("\nanother PX4 SITL of this instance runs on this machine (PX4's /tmp/px4-sock-N is not "
                          "separated by network namespaces): stop it or choose another instance"
                          if ALREADY_RUNNING_LINE in text else ""))

    def _spawn(self, instance: int) -> None:
        self.ports = Px4Ports(instance)
        if self.work_dir is None or self._own_work_dir:
            if self.work_dir is not None and self._own_work_dir:
                shutil.rmtree(self.work_dir, ignore_errors=True)
            self.work_dir = Path(tempfile.mkdtemp(prefix=f"herd-px4-{instance}-"))
        self.work_dir.mkdir(parents=True, exist_ok=True)
        env = {k: v for k, v in os.environ.items() if not k.startswith("PX4_")}
        env.update(PX4_SIM_MODEL=SIH_MODEL, PX4_SIMULATOR="sihsim", **_param_env(self.parameters))
        if self.home_lat_lon_alt is not None:
            lat, lon, alt = self.home_lat_lon_alt
            env.update(PX4_HOME_LAT=repr(lat), PX4_HOME_LON=repr(lon), PX4_HOME_ALT=repr(alt))
        cmd = [str(self.installation / "bin" / "px4"), "-d", "-i", str(instance), "-w", str(self.work_dir),
               str(self.installation / "etc")]
        self.log_file.parent.mkdir(parents=True, exist_ok=True)
        with open(self.log_file, "wb") as out:
            self.process = subprocess.Popen(cmd, cwd=self.work_dir, env=env, stdin=subprocess.DEVNULL, stdout=out,
                                            stderr=subprocess.STDOUT, start_new_session=True,
                                            preexec_fn=_die_with_parent)
        log.info("PX4 SITL instance %d started (pid %d) from %s, console %s", instance, self.process.pid,
                 self.installation, self.log_file)

    def wait_started(self, timeout_s: float) -> bool:
        """True once PX4's start-up script has returned; False if PX4 exited or the time ran out."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            text = self.log_tail(64_000)
            if STARTED_LINE in text:
                return True
            if self.process is None or self.process.poll() is not None:
                return False
            time.sleep(0.05)
        return False

    def log_tail(self, size: int = 4000) -> str:
        try:
            with open(self.log_file, "rb") as f:
                f.seek(0, os.SEEK_END)
                f.seek(max(0, f.tell() - size))
                return f.read().decode(errors="replace")
        except (OSError, Px4Error):
            return ""

    @property
    def running(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def stop(self, timeout_s: float = 10.0) -> None:
        """SIGTERM to PX4's process group, SIGKILL after ``timeout_s``; remove a working directory it made."""
        proc = self.process
        if proc is not None and proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5)
        if self._own_work_dir and self.work_dir is not None and self._log_file is not None:
            shutil.rmtree(self.work_dir, ignore_errors=True)  # the console log lives elsewhere: keep nothing

    def __enter__(self) -> "Px4Sitl":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _die_with_parent() -> None:
    """In the child: SIGTERM when the parent thread exits (Linux prctl PR_SET_PDEATHSIG)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
    except OSError:
        pass


# -- ground truth ----------------------------------------------------------------------------------

@dataclass
class HerderTruth:
    """The herder's state as PX4 reports it, in SIH's local NED frame (origin where SIH started, on the floor)."""

    position_ned: np.ndarray
    velocity_ned: np.ndarray
    attitude_wxyz: np.ndarray
    thrust_n: float
    received_s: float  # time.monotonic() of the message
    mass_kg: float = HERDER_MASS_KG

    @property
    def acceleration_ned(self) -> np.ndarray:
        """Gravity plus thrust along the body's -z axis: what tilts the jet (drag left out)."""
        w, x, y, z = (float(v) for v in self.attitude_wxyz)
        body_z = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
        return np.array([0.0, 0.0, GRAVITY_M_S2]) - (self.thrust_n / self.mass_kg) * body_z


def project_to_ned(lat_deg: float, lon_deg: float, lat0_deg: float, lon0_deg: float) -> tuple[float, float]:
    """(north, east) metres of a point from the reference, by PX4's azimuthal equidistant projection."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    lat0, lon0 = math.radians(lat0_deg), math.radians(lon0_deg)
    cos_d_lon = math.cos(lon - lon0)
    arg = max(-1.0, min(1.0, math.sin(lat0) * math.sin(lat) + math.cos(lat0) * math.cos(lat) * cos_d_lon))
    c = math.acos(arg)
    k = c / math.sin(c) if abs(c) > 1e-12 else 1.0
    north = k * (math.cos(lat0) * math.sin(lat) - math.sin(lat0) * math.cos(lat) * cos_d_lon) * EARTH_RADIUS_M
    east = k * math.cos(lat) * math.sin(lon - lon0) * EARTH_RADIUS_M
    return north, east


def _untruncate(n: int) -> float:
    """The unbiased value of an integer C truncated toward zero (it was in [n, n + 1) for n > 0)."""
    return n + 0.5 if n > 0 else n - 0.5 if n < 0 else 0.0


@dataclass(frozen=True)
class SihReference:
    """SIH's local frame (its home) and thrust model, read from PX4's parameters."""

    lat0_deg: float
    lon0_deg: float
    alt0_m: float
    rotor_thrust_max_n: float  # SIH_T_MAX
    thrust_time_constant_s: float  # SIH_T_TAU
    mass_kg: float  # SIH_MASS


SIH_REFERENCE_PARAMS = ("SIH_LOC_LAT0", "SIH_LOC_LON0", "SIH_LOC_H0", "SIH_T_MAX", "SIH_T_TAU", "SIH_MASS")


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self, reader: "GroundTruthReader"):
        self.reader = reader

    def datagram_received(self, data: bytes, addr) -> None:
        self.reader._receive(data)

    def error_received(self, exc: Exception) -> None:  # ICMP unreachable before PX4 binds: harmless
        pass


@dataclass
class _Rtf:
    """PX4's real-time factor: its clock (HIL_ACTUATOR_CONTROLS.time_usec) against time.monotonic()."""

    window_s: float = 5.0
    samples: deque = field(default_factory=lambda: deque(maxlen=4000))

    def add(self, px4_s: float, wall_s: float) -> None:
        if self.samples and px4_s < self.samples[-1][0]:
            self.samples.clear()  # PX4 restarted
        self.samples.append((px4_s, wall_s))
        while len(self.samples) > 2 and wall_s - self.samples[0][1] > self.window_s:
            self.samples.popleft()

    @property
    def factor(self) -> float | None:
        if len(self.samples) < 2:
            return None
        (p0, w0), (p1, w1) = self.samples[0], self.samples[-1]
        return (p1 - p0) / (w1 - w0) if w1 - w0 > 0.5 else None


class GroundTruthReader:
    """The herder's true state from a running PX4 SITL (module docstring: what is read, from where).

    ``await start()`` binds the remote port of one of PX4's links (``link``: "sih", the SIH display link,
    for the coupled world; "gcs", the GCS link, for an observer beside it), asks PX4 for SIH's reference
    parameters and the ground-truth and motor-output streams there at ``truth_rate_hz``. :attr:`truth` is
    the latest state (None until the first message) and :attr:`source` what it comes from; :attr:`armed`
    and :attr:`mode` are PX4's (HEARTBEAT), :attr:`mode_flag_changes` its mode flags at ~120 Hz,
    :attr:`real_time_factor` its clock against ours, :attr:`estimate` its own EKF2 estimate when the
    link carries it. If no ground truth comes for ``estimate_fallback_after_s``, the reader binds the GCS
    link's port (only then: it is QGroundControl's too) and the estimate stands in.
    """

    ESTIMATE = "estimate (LOCAL_POSITION_NED, ATTITUDE_QUATERNION on the GCS link)"
    GROUND_TRUTH = "ground truth (SIH, HIL_STATE_QUATERNION)"

    def __init__(self, ports: Px4Ports = Px4Ports(), *, link: str = "sih", truth_rate_hz: float = 200.0,
                 smoothing_s: float = 0.2, estimate_fallback_after_s: float | None = 5.0) -> None:
        if link not in ("sih", "gcs"):
            raise ValueError(f"link must be 'sih' or 'gcs', got {link!r}")
        self.ports = ports
        self.link = link
        self.truth_rate_hz = truth_rate_hz
        self.smoothing_s = smoothing_s
        self.estimate_fallback_after_s = estimate_fallback_after_s  # None: never use the estimate
        self._started_s = math.inf
        self.truth: HerderTruth | None = None
        self.estimate: HerderTruth | None = None  # PX4's own (EKF2, its local frame), when the GCS link is read
        self.source: str | None = None
        self.reference: SihReference | None = None
        self.armed = False
        self.mode = "UNKNOWN"
        self.system_id: int | None = None
        self.statustexts: deque[tuple[float, str]] = deque(maxlen=200)
        # HIL_ACTUATOR_CONTROLS.mode (MAV_MODE_FLAG bits) as it changes, (monotonic, flags): PX4 sends it at
        # ~120 Hz, so a mode change (AUTO_ENABLED: an auto mode such as Hold or Land) is seen within ~10 ms,
        # where its 1 Hz HEARTBEAT can take a second.
        self.mode_flag_changes: deque[tuple[float, int]] = deque(maxlen=1000)
        self.counts: dict[str, int] = {}
        self._rtf = _Rtf()
        self._params: dict[str, float] = {}
        self._rx = mavlink.MAVLink(None)
        self._rx.robust_parsing = True
        self._tx = mavlink.MAVLink(None, srcSystem=255, srcComponent=mavlink.MAV_COMP_ID_MISSIONPLANNER)
        self._transport: asyncio.DatagramTransport | None = None
        self._estimate_transport: asyncio.DatagramTransport | None = None
        self._thrust_sp_n = 0.0
        self._thrust_n = 0.0
        self._last_actuator_s: float | None = None
        self._last_truth_s: float | None = None
        self._estimate_attitude = np.array([1.0, 0.0, 0.0, 0.0])
        self._truth_times: deque[float] = deque(maxlen=100)
        self.truth_gaps: deque[tuple[float, float]] = deque(maxlen=100)  # (monotonic, seconds) of each silence
        self._task: asyncio.Task | None = None

    @property
    def _ports(self) -> tuple[int, int]:
        """(the port PX4 sends this link to, which we bind; PX4's own port of it, where we send)."""
        if self.link == "sih":
            return self.ports.sih_remote, self.ports.sih_local
        return self.ports.gcs_remote, self.ports.gcs_local

    # -- lifecycle -----------------------------------------------------------------------------
    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        self._transport, _ = await loop.create_datagram_endpoint(
            lambda: _Datagrams(self), local_addr=("127.0.0.1", self._ports[0]))
        self._started_s = time.monotonic()
        self._task = asyncio.create_task(self._ask(), name="px4-ground-truth-requests")

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        for transport in (self._transport, self._estimate_transport):
            if transport is not None:
                transport.close()
        self._transport = self._estimate_transport = None

    async def wait_for_truth(self, timeout_s: float = 30.0) -> HerderTruth:
        """The first state once PX4 sends one and SIH's reference is known; :class:`Px4Error` on timeout."""
        deadline = time.monotonic() + timeout_s
        while self.truth is None or (self.source == self.GROUND_TRUTH and self.reference is None):
            if time.monotonic() > deadline:
                raise Px4Error(f"no herder state from PX4 on UDP {self._ports[0]} within {timeout_s:g} s: is PX4 "
                               f"SITL instance {self.ports.instance} running in this network namespace?")
            await asyncio.sleep(0.05)
        return self.truth

    @property
    def real_time_factor(self) -> float | None:
        """PX4's simulated seconds per wall-clock second over the last few seconds (None before enough data)."""
        return self._rtf.factor

    # -- requests to PX4 -----------------------------------------------------------------------
    def _send(self, msg) -> None:
        if self._transport is not None:
            self._transport.sendto(msg.pack(self._tx), ("127.0.0.1", self._ports[1]))

    async def _ask(self) -> None:
        """Until answered: SIH's reference parameters and the streams' rates (PX4 gets UDP: resend)."""
        rate_set_at = -math.inf
        while True:
            target = self.system_id or 0
            for name in SIH_REFERENCE_PARAMS:
                if name not in self._params:
                    self._send(self._tx.param_request_read_encode(target, 1, name.encode(), -1))
            if self.reference is None and all(n in self._params for n in SIH_REFERENCE_PARAMS):
                p = self._params
                self.reference = SihReference(p["SIH_LOC_LAT0"], p["SIH_LOC_LON0"], p["SIH_LOC_H0"], p["SIH_T_MAX"],
                                              p["SIH_T_TAU"], p["SIH_MASS"])
                log.info("SIH reference: %s", self.reference)
            if self.system_id is not None and time.monotonic() - rate_set_at > 2.0 and self._truth_rate_low():
                for message_id, rate_hz in ((mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, self.truth_rate_hz),
                                            (mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS, 100.0)):
                    self._send(self._tx.command_long_encode(target, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                            message_id, 1e6 / rate_hz, 0, 0, 0, 0, 0))
                rate_set_at = time.monotonic()
            await self._bind_estimate_if_needed()
            done = self.reference is not None and not self._truth_rate_low()
            await asyncio.sleep(2.0 if done else 0.25)

    async def _bind_estimate_if_needed(self) -> None:
        if self.link == "gcs" or self._estimate_transport is not None or not self._estimate_stands_in(time.monotonic()):
            return
        try:
            self._estimate_transport, _ = await asyncio.get_running_loop().create_datagram_endpoint(
                lambda: _Datagrams(self), local_addr=("127.0.0.1", self.ports.gcs_remote))
            log.warning("no ground truth from PX4 for %g s: reading its estimate on UDP %d",
                        self.estimate_fallback_after_s, self.ports.gcs_remote)
        except OSError as exc:  # a QGroundControl on this host holds 14550
            log.warning("no ground truth, and no estimate either: cannot bind UDP %d (%s)", self.ports.gcs_remote, exc)

    def _truth_rate_low(self) -> bool:
        recent = self._truth_times
        if len(recent) < 20:
            return True
        rate = (len(recent) - 1) / max(1e-6, recent[-1] - recent[0])
        return rate < 0.7 * self.truth_rate_hz

    # -- messages in ---------------------------------------------------------------------------
    def _receive(self, data: bytes) -> None:
        try:
            msgs = self._rx.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformed input even when parsing robustly
            return
        now = time.monotonic()
        for msg in msgs:
            kind = msg.get_type()
            self.counts[kind] = self.counts.get(kind, 0) + 1
            handler = getattr(self, f"_on_{kind.lower()}", None)
            if handler is not None:
                handler(msg, now)

    def _on_statustext(self, msg, now: float) -> None:
        self.statustexts.append((now, msg.text))

    def _on_heartbeat(self, msg, now: float) -> None:
        if msg.autopilot != mavlink.MAV_AUTOPILOT_PX4:
            return
        self.system_id = msg.get_srcSystem()
        self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.mode = px4_mode_name(msg.custom_mode)

    def _on_param_value(self, msg, now: float) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        self._params[name.split("\x00", 1)[0]] = float(msg.param_value)

    def _on_hil_actuator_controls(self, msg, now: float) -> None:
        self._rtf.add(msg.time_usec * 1e-6, now)
        if not self.mode_flag_changes or self.mode_flag_changes[-1][1] != msg.mode:
            self.mode_flag_changes.append((now, int(msg.mode)))
        ref = self.reference
        if ref is None:
            return
        self._thrust_sp_n = ref.rotor_thrust_max_n * float(sum(max(0.0, u) for u in msg.controls[:4]))
        # SIH's motors: a first-order lag with SIH_T_TAU
        dt = 0.0 if self._last_actuator_s is None else now - self._last_actuator_s
        self._last_actuator_s = now
        alpha = min(1.0, dt / ref.thrust_time_constant_s) if ref.thrust_time_constant_s > 0 else 1.0
        self._thrust_n += alpha * (self._thrust_sp_n - self._thrust_n)

    def _on_hil_state_quaternion(self, msg, now: float) -> None:
        gap_s = now - self._truth_times[-1] if self._truth_times else 0.0
        if gap_s > TRUTH_GAP_WARNING_S:
            self.truth_gaps.append((now, gap_s))
            log.warning("no ground truth from PX4 for %.2f s (the machine is busy, or PX4 stalled)", gap_s)
        self._truth_times.append(now)
        ref = self.reference
        if ref is None:
            return
        north, east = project_to_ned(_untruncate(msg.lat) * 1e-7, _untruncate(msg.lon) * 1e-7, ref.lat0_deg,
                                     ref.lon0_deg)
        measured = np.array([north, east, -(_untruncate(msg.alt) * 1e-3 - ref.alt0_m)])
        velocity = np.array([_untruncate(msg.vx), _untruncate(msg.vy), _untruncate(msg.vz)]) * 0.01
        self._raw = measured
        previous = self.truth if self.source == self.GROUND_TRUTH else None
        if previous is None or np.linalg.norm(measured - previous.position_ned) > 0.1:
            position = measured  # the first sample, or a jump (PX4 reset): no smoothing across it
        else:
            dt = now - previous.received_s
            predicted = previous.position_ned + 0.5 * (previous.velocity_ned + velocity) * dt
            position = predicted + min(1.0, dt / self.smoothing_s) * (measured - predicted)
        position[2] = min(position[2], 0.0)  # the floor
        attitude = np.array(msg.attitude_quaternion, dtype=float)
        if attitude[0] < 0:
            attitude = -attitude  # same rotation, w >= 0
        self._set_truth(HerderTruth(position, velocity, attitude, self._thrust_n, now, ref.mass_kg), self.GROUND_TRUTH)
        self._last_truth_s = now

    def _on_attitude_quaternion(self, msg, now: float) -> None:
        self._estimate_attitude = np.array([msg.q1, msg.q2, msg.q3, msg.q4], dtype=float)

    def _on_local_position_ned(self, msg, now: float) -> None:
        mass = self.reference.mass_kg if self.reference is not None else HERDER_MASS_KG
        self.estimate = HerderTruth(np.array([msg.x, msg.y, msg.z]), np.array([msg.vx, msg.vy, msg.vz]),
                                    self._estimate_attitude.copy(), self._thrust_n, now, mass)
        if self._estimate_stands_in(now):
            self._set_truth(self.estimate, self.ESTIMATE)

    def _estimate_stands_in(self, now: float) -> bool:
        """No ground truth for the grace period (never, or it stopped): PX4's estimate is all there is."""
        if self.estimate_fallback_after_s is None:
            return False
        since = self._last_truth_s if self._last_truth_s is not None else self._started_s
        return now - since > self.estimate_fallback_after_s

    def _set_truth(self, truth: HerderTruth, source: str) -> None:
        if source != self.source:
            log.info("herder pose from PX4's %s", source)
            self.source = source
        self.truth = truth


if __name__ == "__main__":  # python -m sim.px4_sitl > docker/px4-lab.env
    print("# PX4 parameters of the docker sitl stack: the lab's (docs/lab-setup.md) and the SIH herder's.\n"
          "# Made by `python -m sim.px4_sitl > docker/px4-lab.env`; tests/docker checks it against sim/px4_sitl.py.")
    print(param_env_file(coupled_world_parameters()), end="")
