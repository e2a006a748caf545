"""``--osc``: our OSC encoder and the OSC sink, read back by an independent library
(python-osc's parser and its UDP server) on 127.0.0.1."""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import logging
import math
import socket
import struct
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_message import OscMessage
from pythonosc.osc_server import BlockingOSCUDPServer
from pythonosc.parsing import osc_types
from scipy.spatial.transform import Rotation

from imageglove.errors import InputError
from imageglove.hand import DIGITS, JOINT_NAMES
from imageglove.pose import HandPose
from imageglove.streams import RECENT_SAMPLES, LiveOutput
from imageglove.streams.osc import (
    OscSink,
    UdpSender,
    encode_bundle,
    encode_message,
    osc_messages,
    osc_string,
    pack_bundles,
    parse_host_port,
)
from pose_factory import make_pose

TIMEOUT_S = 5.0


# --------------------------------------------------------------------------- helpers


def type_tags(msg: OscMessage) -> str:
    """A message's type tag string, read from its bytes with python-osc's own parser."""
    _, index = osc_types.get_string(msg.dgram, 0)
    tags, _ = osc_types.get_string(msg.dgram, index)
    return tags


class RawReceiver:
    """A plain UDP socket on 127.0.0.1 keeping every datagram whole."""

    def __init__(self, rcvbuf: int | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if rcvbuf is not None:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]

    def take(self, n: int) -> list[bytes]:
        self.sock.settimeout(TIMEOUT_S)
        return [self.sock.recv(65536) for _ in range(n)]

    def pending(self) -> list[bytes]:
        """Whatever has arrived, without waiting."""
        self.sock.setblocking(False)
        out = []
        with contextlib.suppress(BlockingIOError):
            while True:
                out.append(self.sock.recv(65536))
        return out

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def raw() -> Iterator[RawReceiver]:
    r = RawReceiver()
    yield r
    r.close()


@contextlib.contextmanager
def osc_server(dispatcher: Dispatcher) -> Iterator[int]:
    """python-osc's UDP server on 127.0.0.1, serving on a thread; yields its port."""
    server = BlockingOSCUDPServer(("127.0.0.1", 0), dispatcher)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.02})
    thread.start()
    try:
        yield server.server_address[1]
    finally:
        server.shutdown()
        server.server_close()
        thread.join()


class Collector:
    """A python-osc handler that keeps (address, args) of every message it is given."""

    def __init__(self) -> None:
        self.messages: list[tuple[str, tuple]] = []
        self._lock = threading.Lock()

    def __call__(self, address: str, *args: object) -> None:
        with self._lock:
            self.messages.append((address, args))

    def wait_for(self, n: int) -> list[tuple[str, tuple]]:
        deadline = time.monotonic() + TIMEOUT_S
        while time.monotonic() < deadline:
            with self._lock:
                if len(self.messages) >= n:
                    return list(self.messages)
            time.sleep(0.005)
        raise AssertionError(f"received {len(self.messages)} of {n} messages")


def closed_port() -> int:
    """A UDP port on 127.0.0.1 that nothing listens on (bound, then released)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def make_record(
    rng: np.random.Generator,
    *,
    frame: int = 7,
    palm_status: str = "measured",
    statuses: tuple[str, ...] = ("seen",) * 5,
) -> HandPose:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    T[:3, 3] = [12.5, -30.25, 450.0]
    lost_palm = palm_status == "lost"
    tips = rng.uniform(-80, 80, size=(5, 3)) + [0, 0, 450]
    return make_pose(
        frame_index=frame,
        timestamp_s=frame / 30.0,
        palm_status=palm_status,
        T_camera_palm=None if lost_palm else T,
        digit_statuses=statuses,
        confidences=[0.9 if s == "seen" else 0.0 for s in statuses],
        tips_px=rng.uniform(0, 640, size=(5, 2)),
        tips_camera=np.full((5, 3), np.nan) if lost_palm else tips,
        angles_rad=np.radians(rng.uniform(-20, 90, size=(5, 4))),
    )


# --------------------------------------------------------------------------- encoder


def test_osc_spec_examples_byte_for_byte() -> None:
    # the two examples of the OSC 1.0 specification, "OSC Message Examples"
    assert encode_message("/oscillator/4/frequency", (440.0,)) == bytes.fromhex(
        "2f6f7363 696c6c61 746f722f 342f6672 65717565 6e637900 2c660000 43dc0000"
    )
    assert encode_message("/foo", (1000, -1, "hello", 1.234, 5.678)) == bytes.fromhex(
        "2f666f6f 00000000 2c696973 66660000 000003e8 ffffffff 68656c6c 6f0000003f9df3b6 40b5b22d"
    )


@pytest.mark.parametrize(
    ("text", "encoded"),
    [
        ("", b"\0\0\0\0"),
        ("a", b"a\0\0\0"),
        ("abc", b"abc\0"),
        ("abcd", b"abcd\0\0\0\0"),
    ],
)
def test_osc_string_is_nul_terminated_and_padded(text: str, encoded: bytes) -> None:
    assert osc_string(text) == encoded


def test_bundle_bytes_by_hand() -> None:
    msg = encode_message("/a", (1,))  # "/a\0\0" ",i\0\0" 00000001
    assert msg == b"/a\0\0,i\0\0\0\0\0\x01"
    assert encode_bundle([msg]) == (b"#bundle\0" + b"\0" * 7 + b"\x01" + b"\0\0\0\x0c" + msg)
    assert encode_bundle([msg], timetag=(3 << 32) | 5)[8:16] == struct.pack(">II", 3, 5)


@pytest.mark.parametrize(
    ("address", "args", "types"),
    [
        ("no-slash", (1,), None),
        ("/x", (2**31,), None),
        ("/x", (1.0,), "d"),
        ("/x", ("a\0b",), None),
        ("/x", (1e39,), "f"),
        ("/x", (True,), None),
        ("/x", (1, 2), "i"),
        ("/x", (None,), None),
    ],
)
def test_encoder_refuses_what_it_cannot_encode(
    address: str, args: tuple, types: str | None
) -> None:
    with pytest.raises(ValueError):
        encode_message(address, args, types=types)


_f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
_i32 = st.integers(min_value=-(2**31), max_value=2**31 - 1)
_text = st.text(
    st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=20
)
_segment = st.text(st.sampled_from("abcdefghijklmnopqrstuvwxyz0123456789_"), min_size=1, max_size=8)


@settings(max_examples=200, deadline=None)
@given(
    segments=st.lists(_segment, min_size=1, max_size=4),
    args=st.lists(st.one_of(_i32, _f32, _text), max_size=12),
)
def test_messages_round_trip_through_python_osc(segments: list[str], args: list) -> None:
    address = "/" + "/".join(segments)
    msg = OscMessage(encode_message(address, args))
    assert msg.address == address
    assert len(msg.params) == len(args)
    for got, sent in zip(msg.params, args, strict=True):
        if isinstance(sent, float):
            assert got == sent or (got == 0.0 and sent == 0.0)  # float32 values: exact
        else:
            assert got == sent
    bundle = OscBundle(encode_bundle([encode_message(address, args), encode_message("/z")]))
    assert bundle.timestamp == osc_types.IMMEDIATELY
    assert [c.address for c in bundle] == [address, "/z"]


def test_pack_bundles_splits_in_order_within_the_limit() -> None:
    msgs = [encode_message(f"/m/{i}", [float(i)] * 20) for i in range(12)]  # 112 bytes each
    datagrams = pack_bundles(msgs, max_bytes=400)
    assert len(datagrams) > 1
    assert all(len(d) <= 400 for d in datagrams)
    got = [c.address for d in datagrams for c in OscBundle(d)]
    assert got == [f"/m/{i}" for i in range(12)]
    assert len(pack_bundles(msgs, max_bytes=65507)) == 1
    with pytest.raises(ValueError, match="cannot fit"):
        pack_bundles([encode_message("/big", [0.0] * 200)], max_bytes=400)


# --------------------------------------------------------------------------- addresses


@pytest.mark.parametrize(
    ("text", "default", "expected"),
    [
        ("127.0.0.1:9000", None, ("127.0.0.1", 9000)),
        ("localhost:39539", None, ("localhost", 39539)),
        ("9000", None, ("127.0.0.1", 9000)),
        ("[::1]:9000", None, ("::1", 9000)),
        ("192.168.1.20", 39539, ("192.168.1.20", 39539)),
        ("  studio-pc:8000 ", None, ("studio-pc", 8000)),
    ],
)
def test_parse_host_port(text: str, default: int | None, expected: tuple[str, int]) -> None:
    assert parse_host_port(text, default_port=default) == expected


@pytest.mark.parametrize(
    "text",
    ["", "host", "host:", ":9000", "host:0", "host:70000", "host:port", "a:b:c", "1.2.3.4:9000:1"],
)
def test_parse_host_port_errors_say_what_to_give(text: str) -> None:
    with pytest.raises(InputError) as info:
        parse_host_port(text, flag="--osc")
    message = str(info.value)
    assert message.startswith("--osc: ") and "\n" not in message
    assert "127.0.0.1:9000" in message  # an example to copy


def test_unresolvable_host_is_one_input_error(monkeypatch: pytest.MonkeyPatch) -> None:
    def fail(*args: object, **kwargs: object) -> None:
        raise socket.gaierror(socket.EAI_NONAME, "Name or service not known")

    monkeypatch.setattr(socket, "getaddrinfo", fail)
    with pytest.raises(InputError, match="cannot resolve"):
        OscSink("no-such-host", 9000)


# --------------------------------------------------------------------------- the sink


def expected_messages(pose: HandPose) -> dict[str, tuple]:
    """What the address space of docs/streams.md says each message carries."""
    out: dict[str, tuple] = {"/imageglove/frame": (pose.frame_index, pose.timestamp_s)}
    T = pose.T_camera_palm
    if T is None:
        pos, quat = [0.0] * 3, [0.0, 0.0, 0.0, 1.0]
    else:
        pos = list(T[:3, 3])
        quat = Rotation.from_matrix(T[:3, :3]).as_quat()
        quat = list(quat if quat[3] >= 0 else -quat)
    out["/imageglove/palm"] = (pose.palm.status.value, *pos, *quat)
    angles = []
    for name in DIGITS:
        d = pose.digit(name)
        assert len(JOINT_NAMES[name]) == 4
        a = [math.degrees(v) for v in d.angles_rad]
        angles += a
        tip = d.tip_camera
        out[f"/imageglove/{name}"] = (
            d.status.value,
            d.confidence,
            *(tip if np.all(np.isfinite(tip)) else [0.0] * 3),
            *a,
        )
    out["/imageglove/angles"] = tuple(angles)
    return out


def assert_args_equal(got: tuple, want: tuple) -> None:
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        if isinstance(w, str):
            assert g == w
        else:
            assert g == pytest.approx(w, rel=1e-6, abs=1e-4)  # float32 on the wire


def test_one_bundle_per_frame_with_every_address_and_type_tag(
    raw: RawReceiver, rng: np.random.Generator
) -> None:
    records = [
        make_record(rng, frame=1),
        make_record(
            rng,
            frame=2,
            palm_status="lost",
            statuses=("seen", "predicted", "lost", "fixed", "seen"),
        ),
    ]
    sink = OscSink("127.0.0.1", raw.port)
    try:
        for r in records:
            sink.send(LiveOutput(pose=r))
    finally:
        sink.close()
    datagrams = raw.take(2)
    assert raw.pending() == []  # exactly one datagram per frame
    for d, rec in zip(datagrams, records, strict=True):
        assert OscBundle.dgram_is_bundle(d)
        bundle = OscBundle(d)
        assert bundle.timestamp == osc_types.IMMEDIATELY
        msgs = list(bundle)
        assert [m.address for m in msgs] == (
            ["/imageglove/frame", "/imageglove/palm"]
            + [f"/imageglove/{n}" for n in DIGITS]
            + ["/imageglove/angles"]
        )
        assert [type_tags(m) for m in msgs] == (
            [",if", ",sfffffff"] + [",sffffffff"] * 5 + ["," + "f" * 20]
        )
        want = expected_messages(rec)
        for m in msgs:
            assert_args_equal(tuple(m.params), want[m.address])
    assert sink.stats.sent == 2 and sink.stats.dropped == 0


def test_values_round_trip_through_python_osc_server(rng: np.random.Generator) -> None:
    records = [make_record(rng, frame=i) for i in range(5)]
    records.append(make_record(rng, frame=5, palm_status="lost", statuses=("lost",) * 5))
    collector = Collector()
    dispatcher = Dispatcher()
    dispatcher.map("/imageglove/*", collector)
    with osc_server(dispatcher) as port:
        sink = OscSink("127.0.0.1", port)
        try:
            for r in records:
                sink.send(LiveOutput(pose=r, arrival_s=time.perf_counter()))
            got = collector.wait_for(8 * len(records))
        finally:
            sink.close()
    assert len(got) == 8 * len(records)
    for k, rec in enumerate(records):
        frame_msgs = dict(got[8 * k : 8 * (k + 1)])
        want = expected_messages(rec)
        assert frame_msgs.keys() == want.keys()
        for address, args in frame_msgs.items():
            assert_args_equal(args, want[address])
    lost = dict(got[-8:])
    assert lost["/imageglove/palm"] == ("lost", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    assert lost["/imageglove/index"][:5] == ("lost", 0.0, 0.0, 0.0, 0.0)
    assert sink.stats.sent == len(records)
    assert len(sink.stats.latency_ms) == len(records)
    assert all(0 <= v < 1e4 for v in sink.stats.latency_ms)


def test_non_finite_values_are_sent_as_zero(raw: RawReceiver, rng: np.random.Generator) -> None:
    pose = make_record(rng)
    ring = pose.digit("ring")
    angles = ring.angles_rad.copy()
    angles[2] = math.nan
    ring = dataclasses.replace(ring, angles_rad=angles, confidence=math.inf)
    rec = dataclasses.replace(pose, digits=(*pose.digits[:3], ring, pose.digits[4]))
    sink = OscSink("127.0.0.1", raw.port)
    sink.send(LiveOutput(pose=rec))
    sink.close()
    msgs = {m.address: m.params for m in OscBundle(raw.take(1)[0])}
    ring = msgs["/imageglove/ring"]
    assert ring[1] == 0.0 and ring[7] == 0.0
    assert msgs["/imageglove/angles"][3 * 4 + 2] == 0.0


def test_oversized_bundle_is_split_with_one_warning(
    raw: RawReceiver, rng: np.random.Generator, caplog: pytest.LogCaptureFixture
) -> None:
    sink = OscSink("127.0.0.1", raw.port, max_datagram_bytes=300)
    with caplog.at_level(logging.WARNING, logger="imageglove.streams.osc"):
        for i in range(2):
            sink.send(LiveOutput(pose=make_record(rng, frame=i)))
    sink.close()
    warnings = [r for r in caplog.records if "exceeds 300 bytes" in r.getMessage()]
    assert len(warnings) == 1
    datagrams: list[bytes] = []
    addresses: list[str] = []
    while len(addresses) < 16:  # 8 messages a frame
        datagrams += raw.take(1)
        addresses += [m.address for m in OscBundle(datagrams[-1])]
    assert raw.pending() == []
    assert len(datagrams) > 2 and all(len(d) <= 300 for d in datagrams)
    assert addresses == 2 * [
        m.address for m in OscBundle(encode_bundle(osc_messages(make_record(rng))))
    ]
    assert sink.stats.sent == 2


# --------------------------------------------------------------------------- never stalls


def test_absent_receiver_never_blocks_or_raises(rng: np.random.Generator) -> None:
    out = LiveOutput(pose=make_record(rng), arrival_s=time.perf_counter())
    sink = OscSink("127.0.0.1", closed_port())
    try:
        for _ in range(10_000):
            sink.send(out)
    finally:
        sink.close()
    assert sink.stats.sent + sink.stats.dropped == 10_000
    assert len(sink.stats.latency_ms) == min(sink.stats.sent, RECENT_SAMPLES)


def test_receiver_that_never_reads_never_blocks_or_raises(rng: np.random.Generator) -> None:
    receiver = RawReceiver(rcvbuf=1024)  # a few datagrams fill it; it is never read
    sink = OscSink("127.0.0.1", receiver.port)
    try:
        out = LiveOutput(pose=make_record(rng))
        for _ in range(10_000):
            sink.send(out)
        assert sink.stats.sent + sink.stats.dropped == 10_000
        assert len(receiver.pending()) < 100  # the kernel dropped the rest, not us waiting
    finally:
        sink.close()
        receiver.close()


def test_full_socket_buffer_is_a_counted_drop(raw: RawReceiver, rng: np.random.Generator) -> None:
    class FullBuffer:
        """A socket whose send buffer is full: a non-blocking send says EAGAIN."""

        def send(self, data: bytes) -> int:
            raise BlockingIOError(errno.EAGAIN, "Resource temporarily unavailable")

        def close(self) -> None:
            pass

    sink = OscSink("127.0.0.1", raw.port)
    sink._udp.close()
    sink._udp._sock = FullBuffer()  # type: ignore[assignment]
    for _ in range(100):
        sink.send(LiveOutput(pose=make_record(rng), arrival_s=time.perf_counter()))
    sink.close()
    assert (sink.stats.sent, sink.stats.dropped, sink.stats.latency_ms) == (0, 100, [])


def test_sender_socket_is_non_blocking_and_close_is_idempotent(raw: RawReceiver) -> None:
    udp = UdpSender("127.0.0.1", raw.port)
    assert udp.send(encode_message("/x"))
    assert udp._sock is not None and udp._sock.gettimeout() == 0.0  # still, after sending
    udp.close()
    udp.close()
    assert not udp.send(encode_message("/x"))  # after close: not sent, no exception
    assert raw.take(1) == [encode_message("/x")]


def test_send_after_close_counts_a_drop(raw: RawReceiver, rng: np.random.Generator) -> None:
    sink = OscSink("127.0.0.1", raw.port)
    sink.close()
    sink.send(LiveOutput(pose=make_record(rng)))
    sink.close()
    assert (sink.stats.sent, sink.stats.dropped) == (0, 1)
