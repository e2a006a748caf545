"""The WebSocket pose stream, against real receivers on 127.0.0.1."""

from __future__ import annotations

import dataclasses
import json
import socket
import threading
import time
from collections.abc import Callable

import numpy as np
import pytest
import websocket  # websocket-client: a receiver that reads only when asked to
from websockets.sync.client import connect

from imageglove.errors import InputError
from imageglove.io.posestream import PoseStream, encode_pose, read_poses
from imageglove.pose import HandPose
from imageglove.streams import LiveOutput
from imageglove.streams.websocket import CLOSE_TIMEOUT_S, WebSocketSink
from pose_factory import make_pose

TIMEOUT_S = 20.0


def _record(i: int, *, pip_deg: float = 30.0) -> HandPose:
    angles = np.zeros((5, 4))
    angles[:, 2] = np.radians(pip_deg)
    T = np.eye(4)
    T[2, 3] = 450.0
    return make_pose(
        frame_index=i,
        timestamp_s=i / 30,
        palm_status="measured",
        T_camera_palm=T,
        digit_statuses=["fixed", "seen", "seen", "predicted", "lost"],
        confidences=[0, 0.9, 0.8, 0, 0],
        tips_px=np.full((5, 2), 100.0),
        tips_camera=np.zeros((5, 3)),
        angles_rad=angles,
    )


def _wait_for(cond: Callable[[], bool], what: str) -> None:
    deadline = time.monotonic() + TIMEOUT_S
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.005)


def test_a_client_receives_pose_stream_objects(tmp_path) -> None:
    with WebSocketSink(0) as sink, connect(sink.url) as client:
        assert sink.port > 0 and sink.url == f"ws://127.0.0.1:{sink.port}/"
        _wait_for(lambda: sink.clients == 1, "the client to register")
        received = []
        for i in range(5):
            sink.send(LiveOutput(_record(i, pip_deg=10.0 * i), arrival_s=time.perf_counter()))
            received.append(client.recv(timeout=TIMEOUT_S))
        # each message is a pose-stream line: read as one, it gives the poses sent
        lines = tmp_path / "received.jsonl"
        lines.write_text("".join(m + "\n" for m in received))
        poses = list(read_poses(lines))
        assert poses == [_record(i, pip_deg=10.0 * i) for i in range(5)]
        stream = PoseStream.from_poses(poses)
        assert stream.frames.tolist() == [0, 1, 2, 3, 4]
        np.testing.assert_allclose(np.degrees(stream.angles_rad[:, 1, 2]), [0, 10, 20, 30, 40])
        assert stream.digit_status[0].tolist() == [
            "fixed",
            "seen",
            "seen",
            "predicted",
            "lost",
        ]
        assert received[2] == encode_pose(_record(2, pip_deg=20.0))  # the line, nothing added
    assert sink.stats.sent == 5 and sink.stats.dropped == 0
    assert len(sink.stats.latency_ms) == 5 and all(x >= 0 for x in sink.stats.latency_ms)


def test_two_clients_both_receive_every_frame_they_wait_for() -> None:
    with WebSocketSink(0) as sink, connect(sink.url) as a, connect(sink.url) as b:
        _wait_for(lambda: sink.clients == 2, "both clients to register")
        for i in range(3):
            sink.send(LiveOutput(_record(i)))  # a replay: no arrival time
            assert json.loads(a.recv(timeout=TIMEOUT_S))["frame"] == i
            assert json.loads(b.recv(timeout=TIMEOUT_S))["frame"] == i
    assert sink.stats.sent == 6
    assert sink.stats.latency_ms == []  # arrival NaN: sent, but no latency sample


def test_no_client_at_all_is_fine() -> None:
    with WebSocketSink(0) as sink:
        for i in range(100):
            sink.send(LiveOutput(_record(i), arrival_s=time.perf_counter()))
    assert sink.stats.sent == 0 and sink.stats.dropped == 0
    sink.send(LiveOutput(_record(100)))  # after close: ignored, no error
    sink.close()  # idempotent


def test_a_client_that_never_reads_does_not_stall_send() -> None:
    pad = {f"pad{k}_ms": float(k) for k in range(10_000)}
    big = dataclasses.replace(_record(0), timings_ms=pad)  # about 200 kB: 2000 of these
    frames = 2000  # are 400 MB, so the stuck client's backlog must be dropped, not queued
    with WebSocketSink(0) as sink:
        stuck = websocket.create_connection(sink.url, timeout=TIMEOUT_S)
        with connect(sink.url, max_size=None) as reader:
            _wait_for(lambda: sink.clients == 2, "both clients to register")
            last: list[int] = []

            def read() -> None:
                while True:
                    frame = json.loads(reader.recv(timeout=TIMEOUT_S))["frame"]
                    last.append(frame)
                    if frame == frames - 1:
                        return

            reading = threading.Thread(target=read)
            reading.start()

            def track() -> None:
                for i in range(frames):
                    pose = dataclasses.replace(big, frame_index=i)
                    sink.send(LiveOutput(pose, arrival_s=time.perf_counter()))
                    if i % 50 == 0:
                        time.sleep(0.002)  # let the server run between bursts

            tracking = threading.Thread(target=track)
            tracking.start()
            tracking.join(TIMEOUT_S)
            assert not tracking.is_alive(), "send() blocked on a client that does not read"
            reading.join(TIMEOUT_S)
            assert not reading.is_alive(), "the reading client never got the last frame"
            assert last[-1] == frames - 1
            # the stuck client got a few frames into its socket buffers; the rest were dropped
            _wait_for(
                lambda: sink.stats.dropped > frames // 2,
                "the stuck client's frames to be counted as dropped",
            )
        # close() must not wait for the stuck client's keepalive to time out (20 s)
        closing = threading.Thread(target=sink.close)
        closing.start()
        closing.join(10 * CLOSE_TIMEOUT_S)
        assert not closing.is_alive(), "close() waited for a client that does not read"
    stuck.shutdown()


def test_a_port_in_use_is_one_line_input_error() -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(
            InputError,
            match=rf"^port {port} is in use; pick another with "
            r"--ws PORT$",
        ):
            WebSocketSink(port)


def test_close_ends_a_connected_client() -> None:
    sink = WebSocketSink(0)
    with connect(sink.url) as client:
        _wait_for(lambda: sink.clients == 1, "the client to register")
        sink.close()
        from websockets.exceptions import ConnectionClosed

        with pytest.raises(ConnectionClosed):
            client.recv(timeout=TIMEOUT_S)
    assert sink.clients == 0
