# Over 600 lines: the wire encoder and the server (clients, unicast destinations, keep-alives) are one protocol.
"""An OptiTrack-Motive-like NatNet server on loopback UDP (asyncio).

It stands where Motive stands, so the encoder below is this module's own code,
written to the NatNet layout the PyPI ``natnet`` package decodes (that package
is the independent reader the tests use).

Command port (default 1510), requests are ``uint16 id, uint16 size, payload``:

* CONNECT (0) -> SERVERINFO (1): application name, server version, NatNet
  version, high-resolution clock frequency, data port, multicast flag and group.
  In unicast mode the sender's address becomes a streaming client.
* REQUEST_MODELDEF (4) -> MODELDEF (5): one rigid-body description per body
  (name, id, parent -1, markers) taken from ``bodies()`` at the time of the request.
* KEEPALIVE (10): refreshes the client; unicast clients silent for longer than
  ``client_timeout_s`` are dropped (default 10 min: libmotioncapture sends no
  keep-alive at all; None never drops). No reply, as Motive.
* REQUEST_FRAMEOFDATA (6) -> the latest FRAMEOFDATA, to the requester.
* REQUEST (2) with text: ``Bitstream,X.Y`` switches the stream's NatNet version
  (server wide, as Motive) and ``TimelinePlay``/``TimelineStop``/
  ``SetPlaybackCurrentFrame,*`` are accepted no-ops; each gets RESPONSE (3) int32 0.
* DISCONNECT (9): forgets the client. Anything else -> UNRECOGNIZED_REQUEST (100).

Data: FRAMEOFDATA (7) at ``rate_hz`` (<= 360) to every unicast client, or, when
``multicast_group`` is set, only to that group on the loopback interface (TTL 0,
so nothing leaves the host) at ``data_port``: Motive streams one or the other.
Unicast clients differ on where they read frames (``docs/mocap.md`` section 2), so
``unicast_destination`` says where each frame goes: ``connect_source`` (the
address that sent CONNECT: NaturalPoint's Python sample client reads its command
socket), ``data_port`` (the client's host at the announced data port:
libmotioncapture) or ``both`` (the default; a client that listens on both must
count each frame once). Frames to a new client's CONNECT source start once it asks
for the model definitions, or ``SOURCE_STREAM_GRACE_S`` after CONNECT:
libmotioncapture takes "the next datagram on the command socket" for its MODELDEF,
and a frame arriving first would leave it with nameless bodies.

Unicast frames leave from the command port, and in unicast the server binds no
socket on the data port: a socket bound to ``host:data_port`` would take the
datagrams meant for a client bound to ``0.0.0.0:data_port`` on the same host (Linux
prefers the exact address), which is how libmotioncapture binds. The multicast
data socket is bound with SO_REUSEADDR, so clients on this host may bind the data
port too.

Layout per NatNet version: 4.1+ puts a byte count after every block count, 3.0+
drops per-body markers from frames, 4.0+ names the markers in MODELDEF, 4.2+
adds the body's reference quaternion there. Supported versions: 3.x and 4.x.

Poses arrive in the service's NED frame and leave in Motive axes (Y-up by
default, Z-up selectable) through :mod:`protocol.axes`, the single map the
service's ingest inverts. The frame suffix carries the sample's time: the
timestamp (s since start) and the camera-exposure / transmit stamps in ticks of
``CLOCK_HZ``, so a client can measure the server-side latency. Imperfections
(all seeded): Gaussian position noise ``noise_m`` (and ``noise_rad`` about a
random axis), a fixed ``latency_s`` between sampling and transmission, and whole
frames dropped with probability ``dropout_prob``. A body with
``tracking_valid=False`` is sent with the flag cleared and zero pose.

A vanished unicast client is harmless: send errors (ConnectionRefusedError on
loopback) are caught and counted. The NatNet facts, with sources: ``docs/mocap.md``.
"""
from __future__ import annotations

import asyncio
import logging
import math
import socket
import struct
import time
from collections import Counter
from dataclasses import dataclass
from typing import Callable, Literal, get_args

import numpy as np

from protocol.axes import AxisMap, axis_map
from protocol.natnet import HEADER, HEADER_SIZE, SERVER_NAME_SIZE, MessageId, encode_packet
from sim.ports import free_loopback_ports

log = logging.getLogger(__name__)

CLOCK_HZ = 10_000_000  # Motive reports a Windows performance-counter-like 10 MHz clock
MAX_RATE_HZ = 360.0
DEFAULT_MULTICAST_GROUP = "239.255.42.99"
MARKER_ERROR_M = 2.0e-4  # a plausible mean marker residual for a tracked body
# four markers per body, a square 5 cm out from the pivot (Motive needs >= 3)
MARKER_OFFSETS_MOTIVE = ((0.05, 0.0, 0.0), (0.0, 0.0, 0.05), (-0.05, 0.0, 0.0), (0.0, 0.0, -0.05))

_U32 = struct.Struct("<I")
_I32 = struct.Struct("<i")
_F32X3 = struct.Struct("<3f")
_RB_DATA = struct.Struct("<i3f4ffH")  # id, pos, quat xyzw, mean marker error, params
_RB_DESC_IDS = struct.Struct("<ii3f")  # id, parent id, offset from parent
_SUFFIX = struct.Struct("<IIdQQQH")  # timecode, subframe, timestamp, 3 stamps, params

UnicastDestination = Literal["connect_source", "data_port", "both"]
UNICAST_DESTINATIONS: tuple[str, ...] = get_args(UnicastDestination)
DEFAULT_CLIENT_TIMEOUT_S = 600.0
SOURCE_STREAM_GRACE_S = 0.5


@dataclass
class RigidBodyPose:
    """One rigid body as the world knows it, in the service's NED frame."""

    id: int
    name: str
    position_ned: np.ndarray  # (3,) metres, service NED frame
    quaternion_wxyz: np.ndarray  # body -> NED
    tracking_valid: bool = True


@dataclass(frozen=True, slots=True)
class MotiveBody:
    """A body converted to Motive axes, ready to encode."""

    id: int
    position: tuple[float, float, float]
    quaternion_xyzw: tuple[float, float, float, float]
    tracking_valid: bool


def _version_tuple(version: tuple[int, ...]) -> tuple[int, int]:
    major, minor = (tuple(version) + (0, 0))[:2]
    if major not in (3, 4):
        raise ValueError(f"NatNet version {version} not supported; use 3.x or 4.x")
    return int(major), int(minor)


def _block(version: tuple[int, int], count: int, body: bytes) -> bytes:
    """A counted block; 4.1+ adds the block's byte size after the count."""
    if version >= (4, 1):
        return _U32.pack(count) + _U32.pack(len(body)) + body
    return _U32.pack(count) + body


def _cstring(text: str) -> bytes:
    return text.encode("utf-8") + b"\0"


# -- encoder (pure) -----------------------------------------------------------------


def encode_server_info(
    *,
    app_name: str,
    app_version: tuple[int, int, int, int],
    natnet_version: tuple[int, ...],
    clock_hz: int,
    data_port: int,
    multicast_group: str | None,
) -> bytes:
    """SERVERINFO packet (header included)."""
    name = app_name.encode("utf-8")[: SERVER_NAME_SIZE - 1].ljust(SERVER_NAME_SIZE, b"\0")
    nn = (tuple(natnet_version) + (0, 0, 0, 0))[:4]
    group = socket.inet_aton(multicast_group) if multicast_group else bytes(4)
    payload = (
        name
        + bytes(app_version)
        + bytes(nn)
        + struct.pack("<QH?4s", clock_hz, data_port, multicast_group is not None, group)
    )
    return encode_packet(MessageId.SERVERINFO, payload)


def encode_model_def(bodies: list[tuple[int, str]], natnet_version: tuple[int, ...]) -> bytes:
    """MODELDEF packet: one rigid-body description per ``(id, name)``."""
    v = _version_tuple(natnet_version)
    datasets = []
    for body_id, name in bodies:
        desc = _cstring(name) + _RB_DESC_IDS.pack(body_id, -1, 0.0, 0.0, 0.0)
        if v >= (4, 2):
            desc += struct.pack("<4f", 0.0, 0.0, 0.0, 1.0)
        n = len(MARKER_OFFSETS_MOTIVE)
        desc += _U32.pack(n)
        desc += b"".join(_F32X3.pack(*m) for m in MARKER_OFFSETS_MOTIVE)
        desc += b"".join(_I32.pack(0) for _ in range(n))  # active labels: passive markers
        if v >= (4, 0):
            desc += b"".join(_cstring(f"{name}_{k + 1}") for k in range(n))
        datasets.append(_U32.pack(1) + (_U32.pack(len(desc)) if v >= (4, 1) else b"") + desc)
    return encode_packet(MessageId.MODELDEF, _U32.pack(len(datasets)) + b"".join(datasets))


def encode_frame(
    *,
    frame_number: int,
    bodies: list[MotiveBody],
    natnet_version: tuple[int, ...],
    timestamp_s: float,
    stamp_exposure: int,
    stamp_received: int,
    stamp_transmit: int,
    models_changed: bool = False,
) -> bytes:
    """FRAMEOFDATA packet with rigid bodies only (other blocks present and empty)."""
    v = _version_tuple(natnet_version)
    rb = b"".join(
        _RB_DATA.pack(
            b.id, *b.position, *b.quaternion_xyzw, MARKER_ERROR_M if b.tracking_valid else 0.0, int(b.tracking_valid)
        )
        for b in bodies
    )
    empty = _block(v, 0, b"")
    parts = [
        _U32.pack(frame_number & 0xFFFFFFFF),
        empty,  # marker sets
        empty,  # unlabeled markers
        _block(v, len(bodies), rb),
        empty,  # skeletons
    ]
    if v >= (4, 1):
        parts.append(empty)  # assets
    parts += [empty, empty, empty]  # labeled markers, force plates, devices
    parts.append(
        _SUFFIX.pack(0, 0, timestamp_s, stamp_exposure, stamp_received, stamp_transmit, 0x02 if models_changed else 0)
    )
    parts.append(_I32.pack(0))  # end-of-data tag
    return encode_packet(MessageId.FRAMEOFDATA, b"".join(parts))


def _rotation_noise(rng: np.random.Generator, sigma_rad: float) -> tuple[float, float, float, float]:
    """A small random rotation (w, x, y, z) of angle ~N(0, sigma) about a random axis."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis) or 1.0
    half = 0.5 * rng.normal(0.0, sigma_rad)
    s = math.sin(half)
    return (math.cos(half), s * axis[0], s * axis[1], s * axis[2])


def _quat_mul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


# -- server (I/O) -----------------------------------------------------------------


class _CommandProtocol(asyncio.DatagramProtocol):
    def __init__(self, server: "NatNetServer"):
        self._server = server

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self._server._on_command(data, addr)

    def error_received(self, exc: Exception) -> None:
        self._server.send_errors += 1


class _DataProtocol(asyncio.DatagramProtocol):
    def __init__(self, server: "NatNetServer"):
        self._server = server

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        # Clients have no business writing to the data port; Motive ignores it too.
        self._server.data_port_datagrams += 1

    def error_received(self, exc: Exception) -> None:
        self._server.send_errors += 1


@dataclass(frozen=True, slots=True)
class _Sample:
    frame_number: int
    capture_s: float
    bodies: list[MotiveBody]
    models_changed: bool


class NatNetServer:
    """Motive stand-in: command port, model definitions and a FRAMEOFDATA stream.

    ``bodies`` is called once per frame (and per MODELDEF request) and returns the
    world's rigid bodies in NED. Ports may be 0 (the OS picks; read
    ``command_port``/``data_port`` after :meth:`start`). ``unicast_destination``
    and ``client_timeout_s``: see the module's docstring.
    """

    def __init__(
        self,
        bodies: Callable[[], list[RigidBodyPose]],
        *,
        host: str = "127.0.0.1",
        command_port: int = 1510,
        data_port: int = 1511,
        rate_hz: float = 120.0,
        up_axis: str = "y",
        natnet_version: tuple[int, ...] = (4, 1),
        multicast_group: str | None = None,
        noise_m: float = 0.0,
        latency_s: float = 0.0,
        dropout_prob: float = 0.0,
        seed: int = 0,
        noise_rad: float = 0.0,
        client_timeout_s: float | None = DEFAULT_CLIENT_TIMEOUT_S,
        unicast_destination: UnicastDestination = "both",
        app_name: str = "Motive",
        app_version: tuple[int, int, int, int] = (3, 1, 0, 0),
    ):
        if not 0.0 < rate_hz <= MAX_RATE_HZ:
            raise ValueError(f"rate_hz must be in (0, {MAX_RATE_HZ}], got {rate_hz}")
        if not 0.0 <= dropout_prob < 1.0:
            raise ValueError(f"dropout_prob must be in [0, 1), got {dropout_prob}")
        if noise_m < 0 or noise_rad < 0 or latency_s < 0:
            raise ValueError("noise_m, noise_rad and latency_s must be >= 0")
        if unicast_destination not in UNICAST_DESTINATIONS:
            raise ValueError(f"unicast_destination must be one of {UNICAST_DESTINATIONS}, got {unicast_destination!r}")
        if client_timeout_s is not None and client_timeout_s <= 0:
            raise ValueError(f"client_timeout_s must be > 0 (None: never drop a client), got {client_timeout_s}")
        self._bodies = bodies
        self.host = host
        self.command_port = command_port
        self.data_port = data_port
        self.rate_hz = float(rate_hz)
        self._axes: AxisMap = axis_map(up_axis)
        self.up_axis = self._axes.up_axis
        self.natnet_version = _version_tuple(natnet_version)
        self.multicast_group = multicast_group
        self.noise_m = noise_m
        self.noise_rad = noise_rad
        self.latency_s = latency_s
        self.dropout_prob = dropout_prob
        self.client_timeout_s = client_timeout_s
        self.unicast_destination: UnicastDestination = unicast_destination
        self.app_name = app_name
        self.app_version = app_version
        self._rng = np.random.default_rng(seed)

        self._command: asyncio.DatagramTransport | None = None
        self._data: asyncio.DatagramTransport | None = None
        self._task: asyncio.Task | None = None
        self._pending: set[asyncio.TimerHandle] = set()
        self._clients: dict[tuple[str, int], float] = {}  # address -> last heard (monotonic)
        self._source_stream_from: dict[tuple[str, int], float] = {}  # address -> first frame to it (monotonic)
        self._last_models: tuple[tuple[int, str], ...] | None = None
        self._latest: _Sample | None = None
        self.epoch_s = time.monotonic()

        # counters for tests and status lines
        self.frames_sent = 0  # frames emitted (each to every destination)
        self.datagrams_sent = 0  # frame datagrams handed to the socket
        self.frames_dropped = 0  # simulated dropouts
        self.ticks_overrun = 0  # ticks skipped because the loop fell behind
        self.send_errors = 0  # failed sends (vanished clients)
        self.body_errors = 0  # the bodies() callback raised
        self.modeldefs_sent = 0
        self.serverinfos_sent = 0
        self.unrecognized_requests = 0
        self.malformed_commands = 0
        self.data_port_datagrams = 0
        self.commands_received: Counter[int] = Counter()
        self.frame_number = 0

    # -- lifecycle ---------------------------------------------------------------

    @property
    def running(self) -> bool:
        return self._task is not None and not self._task.done()

    @property
    def clients(self) -> list[tuple[str, int]]:
        """Unicast clients currently streamed to."""
        return list(self._clients)

    def counters(self) -> dict[str, int]:
        """The counters in one dict (for status lines and logs)."""
        return {
            "frame_number": self.frame_number,
            "frames_sent": self.frames_sent,
            "datagrams_sent": self.datagrams_sent,
            "frames_dropped": self.frames_dropped,
            "ticks_overrun": self.ticks_overrun,
            "send_errors": self.send_errors,
            "body_errors": self.body_errors,
            "clients": len(self._clients),
            "modeldefs_sent": self.modeldefs_sent,
            "serverinfos_sent": self.serverinfos_sent,
            "unrecognized_requests": self.unrecognized_requests,
            "malformed_commands": self.malformed_commands,
        }

    async def start(self) -> None:
        """Bind the command port (and, in multicast, the data port) and start streaming.

        Raises OSError if the command port is taken.
        """
        loop = asyncio.get_running_loop()
        self._command, _ = await loop.create_datagram_endpoint(
            lambda: _CommandProtocol(self), local_addr=(self.host, self.command_port)
        )
        self.command_port = self._command.get_extra_info("sockname")[1]
        try:
            if self.multicast_group is not None:
                self._data = await self._open_multicast_data_socket()
                self.data_port = self._data.get_extra_info("sockname")[1]
            elif self.data_port == 0:
                (self.data_port,) = free_loopback_ports(1, host=self.host)  # announced only: clients bind it
        except BaseException:
            self._command.close()
            raise
        self.epoch_s = time.monotonic()  # frame timestamps count from here (monotonic clock)
        self._task = asyncio.create_task(self._stream(), name="natnet-server-stream")
        log.info(
            "NatNet server on %s: command %d, data %d, %s, %.0f Hz, NatNet %d.%d, %s-up",
            self.host, self.command_port, self.data_port,
            f"multicast {self.multicast_group}" if self.multicast_group else "unicast",
            self.rate_hz, *self.natnet_version, self.up_axis,
        )

    async def _open_multicast_data_socket(self) -> asyncio.DatagramTransport:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        try:
            # clients on this host bind the data port too (to join the group)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((self.host, self.data_port))
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(self.host))
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
            transport, _ = await asyncio.get_running_loop().create_datagram_endpoint(
                lambda: _DataProtocol(self), sock=sock
            )
        except BaseException:
            sock.close()
            raise
        return transport

    async def stop(self) -> None:
        """Stop streaming and close the sockets (idempotent)."""
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass
            self._task = None
        for handle in self._pending:
            handle.cancel()
        self._pending.clear()
        for transport in (self._command, self._data):
            if transport is not None:
                transport.close()
        self._command = self._data = None
        self._clients.clear()
        self._source_stream_from.clear()

    async def __aenter__(self) -> "NatNetServer":
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    # -- command port ------------------------------------------------------------

    def _reply(self, packet: bytes, addr: tuple[str, int]) -> None:
        if self._command is None:
            return
        try:
            self._command.sendto(packet, addr)
        except OSError:
            self.send_errors += 1

    def _on_command(self, data: bytes, addr: tuple[str, int]) -> None:
        if len(data) < HEADER_SIZE:
            self.malformed_commands += 1
            return
        message_id, size = HEADER.unpack_from(data)
        self.commands_received[message_id] += 1
        now = time.monotonic()
        if message_id == MessageId.CONNECT:
            if self.multicast_group is None:
                if addr not in self._clients:
                    self._source_stream_from[addr] = now + SOURCE_STREAM_GRACE_S
                self._clients[addr] = now
            self.serverinfos_sent += 1
            self._reply(
                encode_server_info(
                    app_name=self.app_name,
                    app_version=self.app_version,
                    natnet_version=self.natnet_version,
                    clock_hz=CLOCK_HZ,
                    data_port=self.data_port,
                    multicast_group=self.multicast_group,
                ),
                addr,
            )
        elif message_id == MessageId.KEEPALIVE:
            if addr in self._clients:
                self._clients[addr] = now
        elif message_id == MessageId.REQUEST_MODELDEF:
            if addr in self._clients:
                self._clients[addr] = now
                self._source_stream_from[addr] = min(self._source_stream_from.get(addr, now), now)
            self.modeldefs_sent += 1
            self._reply(encode_model_def(self._model_list(), self.natnet_version), addr)
        elif message_id == MessageId.REQUEST_FRAMEOFDATA:
            if self._latest is not None:
                self._reply(self._encode(self._latest), addr)
        elif message_id == MessageId.REQUEST:
            self._on_request(data[HEADER_SIZE : HEADER_SIZE + size], addr)
        elif message_id == MessageId.DISCONNECT:
            self._clients.pop(addr, None)
            self._source_stream_from.pop(addr, None)
        else:
            self.unrecognized_requests += 1
            self._reply(encode_packet(MessageId.UNRECOGNIZED_REQUEST, b""), addr)

    def _on_request(self, payload: bytes, addr: tuple[str, int]) -> None:
        text = payload.split(b"\0", 1)[0].decode("utf-8", errors="replace").strip()
        command, _, argument = text.partition(",")
        accepted = False
        if command == "Bitstream":
            try:
                self.natnet_version = _version_tuple(tuple(int(c) for c in argument.split(".")))
                accepted = True
            except ValueError:
                accepted = False
        elif command in ("TimelinePlay", "TimelineStop", "SetPlaybackCurrentFrame"):
            accepted = True
        if accepted:
            self._reply(encode_packet(MessageId.RESPONSE, _I32.pack(0)), addr)
        else:
            self.unrecognized_requests += 1
            self._reply(encode_packet(MessageId.UNRECOGNIZED_REQUEST, b""), addr)

    def _model_list(self) -> list[tuple[int, str]]:
        try:
            return [(int(b.id), str(b.name)) for b in self._bodies()]
        except Exception:  # a broken world must not take the mocap server down
            self.body_errors += 1
            log.exception("bodies() raised while building MODELDEF")
            return []

    # -- data stream -------------------------------------------------------------

    async def _stream(self) -> None:
        loop = asyncio.get_running_loop()
        period_s = 1.0 / self.rate_hz
        start_s = loop.time()
        tick = 0
        while True:
            due_s = start_s + tick * period_s
            delay_s = due_s - loop.time()
            if delay_s > 0:
                await asyncio.sleep(delay_s)
            elif -delay_s > period_s:
                # fell behind by more than a frame: skip the missed ticks (their frame
                # numbers stay unused, as a camera frame lost to a busy host would)
                missed = int(-delay_s / period_s)
                self.ticks_overrun += missed
                tick += missed
            self.frame_number = tick
            self._tick(tick)
            tick += 1

    def _tick(self, frame_number: int) -> None:
        now_s = time.monotonic()
        if self.client_timeout_s is not None:
            for addr in [a for a, t in self._clients.items() if now_s - t > self.client_timeout_s]:
                del self._clients[addr]
                self._source_stream_from.pop(addr, None)
        try:
            capture_s = time.monotonic()  # the frame's timestamp: the instant the world is sampled
            poses = self._bodies()
        except Exception:
            self.body_errors += 1
            log.exception("bodies() raised; frame %d skipped", frame_number)
            return
        sample = self._sample(frame_number, capture_s, poses)
        self._latest = sample
        if self.dropout_prob > 0.0 and self._rng.random() < self.dropout_prob:
            self.frames_dropped += 1
            return
        if self.latency_s > 0.0:
            handle: asyncio.TimerHandle | None = None

            def emit_later() -> None:
                self._pending.discard(handle)
                self._emit(sample)

            handle = asyncio.get_running_loop().call_later(self.latency_s, emit_later)
            self._pending.add(handle)
        else:
            self._emit(sample)

    def _sample(self, frame_number: int, capture_s: float, poses: list[RigidBodyPose]) -> _Sample:
        models = tuple((int(p.id), str(p.name)) for p in poses)
        changed = self._last_models is not None and models != self._last_models
        self._last_models = models
        noise = self._rng.normal(0.0, self.noise_m, size=(len(poses), 3)) if self.noise_m > 0 else None
        axes = self._axes
        bodies = []
        for k, pose in enumerate(poses):
            if not pose.tracking_valid:
                bodies.append(MotiveBody(int(pose.id), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), False))
                continue
            p = [float(c) for c in pose.position_ned]
            if noise is not None:
                p = [p[0] + noise[k, 0], p[1] + noise[k, 1], p[2] + noise[k, 2]]
            w, x, y, z = (float(c) for c in pose.quaternion_wxyz)
            q = (w, x, y, z)
            if self.noise_rad > 0:
                q = _quat_mul(q, _rotation_noise(self._rng, self.noise_rad))
            bodies.append(
                MotiveBody(int(pose.id), axes.from_ned((p[0], p[1], p[2])), axes.quat_from_ned(q), True)
            )
        return _Sample(frame_number, capture_s, bodies, changed)

    def _ticks(self, t_s: float) -> int:
        return max(0, int((t_s - self.epoch_s) * CLOCK_HZ))

    def _encode(self, sample: _Sample) -> bytes:
        exposure = self._ticks(sample.capture_s)
        return encode_frame(
            frame_number=sample.frame_number,
            bodies=sample.bodies,
            natnet_version=self.natnet_version,
            timestamp_s=sample.capture_s - self.epoch_s,
            stamp_exposure=exposure,
            stamp_received=exposure,
            stamp_transmit=self._ticks(time.monotonic()),
            models_changed=sample.models_changed,
        )

    def unicast_destinations(self, now_s: float | None = None) -> list[tuple[str, int]]:
        """Where a unicast frame goes at ``now_s``, per ``unicast_destination`` (each address once)."""
        now_s = time.monotonic() if now_s is None else now_s
        to_source = self.unicast_destination != "data_port"
        to_data_port = self.unicast_destination != "connect_source"
        destinations: dict[tuple[str, int], None] = {}
        for host, port in self._clients:
            if to_source and now_s >= self._source_stream_from.get((host, port), now_s):
                destinations[(host, port)] = None
            if to_data_port:  # several clients on one host share host:data_port
                destinations[(host, self.data_port)] = None
        return list(destinations)

    def _emit(self, sample: _Sample) -> None:
        if self.multicast_group is not None:
            transport, destinations = self._data, [(self.multicast_group, self.data_port)]
        else:
            transport, destinations = self._command, self.unicast_destinations()
        if transport is None:
            return
        packet = self._encode(sample)
        for addr in destinations:
            try:
                transport.sendto(packet, addr)
                self.datagrams_sent += 1
            except OSError:  # ConnectionRefusedError from a vanished client, mostly
                self.send_errors += 1
        self.frames_sent += 1
