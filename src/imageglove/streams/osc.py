"""``--osc HOST:PORT``: every frame as one OSC bundle over UDP (docs/streams.md, "OSC").

Three layers, the lower ones shared with ``--vmc`` (:mod:`imageglove.streams.vmc`):

- an OSC 1.0 encoder of our own, small and pure: messages with ``i`` (int32), ``f``
  (float32) and ``s`` (string) arguments, big-endian and padded to 4 bytes, and bundles
  (``#bundle``, a 64-bit NTP time tag, size-prefixed elements). It is ours so that the
  tests, which read our bytes with python-osc, check it against an independent decoder;
- :class:`UdpSender`, a non-blocking UDP socket: a send that cannot go now (the socket
  buffer is full, the receiver's port is closed, the network is down) is a dropped frame,
  counted, never an exception and never a wait. No receiver at all is normal for UDP;
- :class:`OscSink`, the ``--osc`` stream: the address space of docs/streams.md, built
  from the frame's pose (``LiveOutput.pose``) by :func:`osc_messages`.
"""

from __future__ import annotations

import functools
import itertools
import logging
import math
import re
import socket
import struct
from collections.abc import Sequence
from typing import Any

import numpy as np

from imageglove.errors import InputError
from imageglove.geometry import quat_xyzw_from_matrix
from imageglove.pose import HandPose
from imageglove.streams import LiveOutput, SinkStats

log = logging.getLogger(__name__)

#: The OSC time tag "immediately" (OSC 1.0: 63 zero bits then a one).
TIMETAG_IMMEDIATE = 1

#: The largest UDP payload one Ethernet frame (MTU 1500, minus the IPv4 and UDP headers)
#: carries unfragmented. A frame whose bundle is larger is split into several bundles.
MAX_DATAGRAM_BYTES = 1472

#: The address prefix of every ``--osc`` message.
OSC_PREFIX = "/imageglove"

OscArg = int | float | str

_SIZE = struct.Struct(">i")
_TIMETAG = struct.Struct(">Q")
_BUNDLE_TAG = b"#bundle\x00"


# --------------------------------------------------------------------------- encoding


def osc_string(text: str) -> bytes:
    """An OSC-string: the UTF-8 bytes, a NUL, NULs up to a multiple of 4 bytes."""
    b = text.encode("utf-8")
    if b"\x00" in b:
        raise ValueError(f"an OSC string cannot hold a NUL character: {text!r}")
    return b + b"\x00" * (4 - len(b) % 4)


def _type_tag(arg: Any) -> str:
    if isinstance(arg, (bool, np.bool_)):
        raise ValueError("OSC 1.0 has no boolean argument here; send an int (0 or 1)")
    if isinstance(arg, (int, np.integer)):
        return "i"
    if isinstance(arg, (float, np.floating)):
        return "f"
    if isinstance(arg, str):
        return "s"
    raise ValueError(
        f"cannot send {type(arg).__name__} {arg!r} as an OSC argument (int, float or str)"
    )


@functools.lru_cache(maxsize=256)
def _layout(
    address: str, types: str
) -> tuple[bytes, tuple[struct.Struct | None, ...], tuple[int, ...]]:
    """A message's fixed head (address and type tags) and how to pack its arguments: one
    Struct per run of numeric tags (None for a string), with the run's length."""
    if not address.startswith("/"):
        raise ValueError(f"an OSC address starts with '/': {address!r}")
    bad = set(types) - set("ifs")
    if bad:
        raise ValueError(f"{address}: type tag(s) {''.join(sorted(bad))!r} not supported (i, f, s)")
    runs: list[struct.Struct | None] = []
    counts: list[int] = []
    i = 0
    for is_string, group in itertools.groupby(types, key=lambda t: t == "s"):
        n = len(list(group))
        if is_string:
            runs += [None] * n
            counts += [1] * n
        else:
            runs.append(struct.Struct(">" + types[i : i + n]))
            counts.append(n)
        i += n
    return osc_string(address) + osc_string("," + types), tuple(runs), tuple(counts)


def encode_message(address: str, args: Sequence[OscArg] = (), *, types: str | None = None) -> bytes:
    """One OSC message: address pattern, type tag string, arguments.

    Parameters
    ----------
    address : the OSC address, starting with ``/``
    args : the arguments, in order
    types : their type tags (``i`` int32, ``f`` float32, ``s`` string), one per argument;
        by default inferred from the Python types (int → ``i``, float → ``f``, str → ``s``)

    Raises
    ------
    ValueError
        A bad address, a type tag other than ``i f s``, an int outside int32 (or not an
        integer), a float outside float32's range, or a string holding a NUL.
    """
    if types is None:
        types = "".join(_type_tag(a) for a in args)
    if len(types) != len(args):
        raise ValueError(f"{address}: {len(types)} type tags for {len(args)} arguments")
    head, runs, counts = _layout(address, types)
    parts = [head]
    k = 0
    try:
        for run, n in zip(runs, counts, strict=True):
            if run is None:
                parts.append(osc_string(str(args[k])))
            else:
                parts.append(run.pack(*args[k : k + n]))
            k += n
    except (struct.error, OverflowError, TypeError) as exc:
        raise ValueError(f"{address}: argument out of range for its type ({exc})") from None
    return b"".join(parts)


def encode_bundle(elements: Sequence[bytes], *, timetag: int = TIMETAG_IMMEDIATE) -> bytes:
    """An OSC bundle of encoded messages (or bundles), each prefixed by its int32 size.

    ``timetag`` is the 64-bit NTP time tag (seconds since 1900 in the high 32 bits, the
    fraction in the low 32); the default means "immediately".
    """
    parts = [_BUNDLE_TAG, _TIMETAG.pack(int(timetag))]
    for e in elements:
        if len(e) % 4 or not (e.startswith(b"/") or e.startswith(_BUNDLE_TAG)):
            raise ValueError("a bundle element must be an encoded OSC message or bundle")
        parts.append(_SIZE.pack(len(e)))
        parts.append(e)
    return b"".join(parts)


def pack_bundles(
    elements: Sequence[bytes],
    *,
    max_bytes: int = MAX_DATAGRAM_BYTES,
    timetag: int = TIMETAG_IMMEDIATE,
) -> list[bytes]:
    """The elements, in order, as few bundles as keep each within ``max_bytes``.

    Usually one. An element that cannot fit a bundle on its own raises ValueError.
    """
    overhead = len(_BUNDLE_TAG) + _TIMETAG.size
    out: list[bytes] = []
    group: list[bytes] = []
    size = overhead
    for e in elements:
        need = _SIZE.size + len(e)
        if overhead + need > max_bytes:
            raise ValueError(
                f"an OSC message of {len(e)} bytes cannot fit a {max_bytes}-byte datagram"
            )
        if size + need > max_bytes:
            out.append(encode_bundle(group, timetag=timetag))
            group, size = [], overhead
        group.append(e)
        size += need
    if group:
        out.append(encode_bundle(group, timetag=timetag))
    return out


# --------------------------------------------------------------------------- addresses

_HOST_PORT = re.compile(r"^(?:\[(?P<v6>[^\]]+)\]|(?P<host>[^:\[\]]*))(?::(?P<port>[^:]*))?$")


def parse_host_port(
    text: str, *, default_port: int | None = None, flag: str = "address"
) -> tuple[str, int]:
    """``"HOST:PORT"`` as ``(host, port)``.

    Also accepted: ``"PORT"`` alone (host 127.0.0.1), ``"[v6-address]:PORT"``, and
    ``"HOST"`` alone when there is a ``default_port``. ``flag`` names the option in the
    error message.

    Raises
    ------
    InputError
        Not of that form, or a port outside 1–65535.
    """
    example = f"e.g. 127.0.0.1:{default_port or 9000}"
    s = str(text).strip()
    if s.isdigit():
        host, port_text = "127.0.0.1", s
    else:
        m = _HOST_PORT.match(s)
        if m is None or not (m["v6"] or m["host"]):
            raise InputError(f"{flag}: {text!r} is not HOST:PORT ({example})")
        host = m["v6"] or m["host"]
        port_text = m["port"]
        if port_text is None:
            if default_port is None:
                raise InputError(f"{flag}: {text!r} has no port; give HOST:PORT ({example})")
            port_text = str(default_port)
    if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise InputError(
            f"{flag}: port {port_text!r} in {text!r} is not a number from 1 to 65535 ({example})"
        )
    return host, int(port_text)


# --------------------------------------------------------------------------- sending


class UdpSender:
    """A non-blocking UDP socket that sends datagrams to one receiver.

    The host is resolved once, here (a name lookup per frame could block). Sending never
    waits and never raises: a datagram the operating system does not take at once (its
    buffer is full, the receiver's port is closed and the previous datagram came back
    refused, the network is unreachable) is reported as not sent.

    Raises
    ------
    InputError
        The host cannot be resolved, or no socket can be opened toward it.
    """

    def __init__(
        self, host: str, port: int, *, max_datagram_bytes: int = MAX_DATAGRAM_BYTES
    ) -> None:
        self.host, self.port = host, int(port)
        self.max_datagram_bytes = int(max_datagram_bytes)
        try:
            infos = socket.getaddrinfo(host, self.port, type=socket.SOCK_DGRAM)
        except (socket.gaierror, UnicodeError) as exc:
            reason = getattr(exc, "strerror", None) or str(exc)
            raise InputError(
                f"{host}: cannot resolve this host ({reason}); give a name "
                "or an IP address such as 127.0.0.1"
            ) from None
        family, kind, proto, _, address = infos[0]
        sock = socket.socket(family, kind, proto)
        try:
            sock.setblocking(False)
            # connected: sends skip the address handling, and a refused port shows as an
            # error on the next send (a dropped frame) instead of vanishing
            sock.connect(address)
        except OSError as exc:
            sock.close()
            raise InputError(f"{host}:{port}: cannot send UDP there ({exc.strerror})") from None
        self.address = address
        self._sock: socket.socket | None = sock
        self._warned_split = False

    def send(self, datagram: bytes) -> bool:
        """Hand one datagram to the operating system now; False when it did not take it."""
        sock = self._sock
        if sock is None:
            return False
        try:
            sock.send(datagram)
        except OSError:  # EAGAIN, ECONNREFUSED, ENETUNREACH, EMSGSIZE ...
            return False
        return True

    def send_bundle(self, elements: Sequence[bytes]) -> bool:
        """The messages as one bundle (or, if they do not fit one datagram, as several, in
        order); True when every datagram was handed over."""
        datagrams = pack_bundles(elements, max_bytes=self.max_datagram_bytes)
        if len(datagrams) > 1 and not self._warned_split:
            self._warned_split = True
            log.warning(
                "%s:%d: a frame's OSC bundle exceeds %d bytes; sending it as %d bundles",
                self.host,
                self.port,
                self.max_datagram_bytes,
                len(datagrams),
            )
        ok = True
        for d in datagrams:
            ok = self.send(d) and ok
        return ok

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


# --------------------------------------------------------------------------- --osc


def _finite(x: Any) -> float:
    """A float argument; null or non-finite values are sent as 0 (docs/streams.md)."""
    if x is None:
        return 0.0
    v = float(x)
    return v if math.isfinite(v) else 0.0


def palm_pose(
    T_camera_palm: Any,
) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """Position (mm) and rotation quaternion (x, y, z, w, ``w >= 0``) of ``T_camera_palm``
    (4×4 nested lists or array; None gives zeros and the identity)."""
    if T_camera_palm is None:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)
    T = np.asarray(T_camera_palm, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)
    q = quat_xyzw_from_matrix(T[:3, :3])
    t = T[:3, 3]
    return (
        (float(t[0]), float(t[1]), float(t[2])),
        (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
    )


def osc_messages(pose: HandPose) -> list[bytes]:
    """The ``--osc`` messages of one frame, in bundle order: ``frame``, ``palm``, the five
    digits, ``angles`` (docs/streams.md gives each one). Angles go out in degrees, tips in
    mm in the camera frame; a missing value (NaN) is sent as 0."""
    p = OSC_PREFIX
    msgs = [
        encode_message(f"{p}/frame", (int(pose.frame_index), _finite(pose.timestamp_s)), types="if")
    ]
    pos, quat = palm_pose(pose.T_camera_palm)
    msgs.append(
        encode_message(f"{p}/palm", (pose.palm.status.value, *pos, *quat), types="sfffffff")
    )
    all_angles: list[float] = []
    for d in pose.digits:
        angles = [_finite(v) for v in np.degrees(d.angles_rad)]
        all_angles += angles
        msgs.append(
            encode_message(
                f"{p}/{d.name}",
                (
                    d.status.value,
                    _finite(d.confidence),
                    *(_finite(v) for v in d.tip_camera),
                    *angles,
                ),
                types="sffffffff",
            )
        )
    msgs.append(encode_message(f"{p}/angles", all_angles, types="f" * len(all_angles)))
    return msgs


class OscSink:
    """A :class:`~imageglove.streams.PoseSink` sending each frame as one OSC bundle over UDP.

    The bundle (time tag "immediately") holds the messages of :func:`osc_messages`;
    docs/streams.md documents every address, type tag, unit and frame. Sending never
    blocks: a frame the socket does not take at once is counted in ``stats.dropped``.

    Parameters
    ----------
    host, port : the receiver (an OSC server: Max/MSP ``udpreceive``, TouchDesigner's OSC
        In, a Unity OSC library, python-osc ...)
    max_datagram_bytes : split a frame's bundle that would be larger than this

    Raises
    ------
    InputError
        The host cannot be resolved.
    """

    def __init__(
        self, host: str, port: int, *, max_datagram_bytes: int = MAX_DATAGRAM_BYTES
    ) -> None:
        self.stats = SinkStats(f"osc {host}:{port}")
        self._udp = UdpSender(host, port, max_datagram_bytes=max_datagram_bytes)

    @property
    def address(self) -> Any:
        """The resolved socket address the bundles go to."""
        return self._udp.address

    def send(self, out: LiveOutput) -> None:
        if self._udp.send_bundle(osc_messages(out.pose)):
            self.stats.sent_one(out.arrival_s)
        else:
            self.stats.dropped_one()

    def close(self) -> None:
        self._udp.close()
