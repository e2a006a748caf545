"""``imageglove track`` on a live camera: a fake cv2.VideoCapture playing a rendered
recording in real time (never a real camera), and a recording played as a camera."""

from __future__ import annotations

import functools
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from imageglove.camera import default_camera
from imageglove.cli import main
from imageglove.glove import default_glove
from imageglove.io import webcam
from pose_factory import read_stream


@pytest.fixture(scope="module")
def images() -> list[np.ndarray]:
    from imageglove.bench import render_sequence

    seq = render_sequence("open", default_camera(), default_glove(), frames=6, seed=5)
    return list(seq.images)


class RecordingDevice:
    """Called like ``cv2.VideoCapture``: a camera showing ``images`` in a loop at ``fps``
    in real time. It unplugs after ``unplug_after`` frames and, when ``replug`` is set,
    comes back after refusing ``refuse_opens`` opens."""

    def __init__(
        self,
        images: list[np.ndarray],
        *,
        fps: float = 60.0,
        unplug_after: int | None = None,
        replug: bool = False,
        refuse_opens: int = 0,
    ) -> None:
        self.images, self.period = images, 1.0 / fps
        self.unplug_after, self.replug, self.refuse_opens = unplug_after, replug, refuse_opens
        self.given = 0
        self.plugged = True
        self.lock = threading.Lock()

    def __call__(self, target: object, api: int = 0) -> _Capture:
        with self.lock:
            if not self.plugged and self.replug:
                if self.refuse_opens > 0:
                    self.refuse_opens -= 1
                else:
                    self.plugged, self.unplug_after = True, None
            return _Capture(self, opened=self.plugged)


class _Capture:
    def __init__(self, device: RecordingDevice, *, opened: bool) -> None:
        self.device, self.opened = device, opened

    def isOpened(self) -> bool:  # noqa: N802 - OpenCV's name
        return self.opened

    def set(self, prop: int, value: float) -> bool:
        return True

    def get(self, prop: int) -> float:
        return {
            cv2.CAP_PROP_FRAME_WIDTH: 640.0,
            cv2.CAP_PROP_FRAME_HEIGHT: 480.0,
            cv2.CAP_PROP_FPS: 1.0 / self.device.period,
        }.get(prop, 0.0)

    def read(self) -> tuple[bool, np.ndarray | None]:
        d = self.device
        if not self.opened:
            return False, None
        with d.lock:
            if d.unplug_after is not None and d.given >= d.unplug_after:
                d.plugged = False
            if not d.plugged:
                self.opened = False
                return False, None
            image = d.images[d.given % len(d.images)]
            d.given += 1
        time.sleep(d.period)
        return True, image.copy()

    def release(self) -> None:
        self.opened = False

    def getBackendName(self) -> str:  # noqa: N802 - OpenCV's name
        return "FAKE"


def use_device(monkeypatch, device: RecordingDevice) -> None:
    monkeypatch.setattr(
        webcam, "open_webcam", functools.partial(webcam.open_webcam, capture_factory=device)
    )


def run(args: list[str], capsys) -> tuple[int, str, str]:
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_a_camera_unplugged_mid_run_ends_it_with_every_frame_kept(
    images, monkeypatch, tmp_path: Path, capsys
) -> None:
    use_device(monkeypatch, RecordingDevice(images, unplug_after=24))
    poses = tmp_path / "poses.jsonl"
    code, out, err = run(["track", "--camera", "0", "--out", str(poses)], capsys)
    assert code == 1
    lines = err.strip().splitlines()
    assert any("stopped sending frames" in line and "--reconnect" in line for line in lines)
    assert "Traceback" not in err
    stream = read_stream(poses)
    tracked = int(out.split("tracked ")[1].split()[0])
    assert len(stream) == tracked >= 1
    assert np.all(np.diff(stream.frames) > 0) and stream.frames[-1] <= 23
    # the frames the tracker had no time for were dropped and counted, not queued
    assert "24 frames captured" in out
    assert f"{tracked} processed" in out
    assert f"{24 - tracked} dropped" in out
    assert np.mean(stream.palm_status == "measured") > 0.9


def test_reconnect_waits_for_the_camera_and_goes_on(
    images, monkeypatch, tmp_path: Path, capsys
) -> None:
    use_device(monkeypatch, RecordingDevice(images, unplug_after=8, replug=True, refuse_opens=2))
    poses = tmp_path / "poses.jsonl"
    code, out, err = run(
        ["track", "--camera", "0", "--reconnect", "--frames", "12", "--out", str(poses)], capsys
    )
    assert code == 0, err
    assert "1 reconnect" in out
    stream = read_stream(poses)
    assert len(stream) == 12
    assert stream.frames[-1] >= 8  # frames after the reconnect, numbering going on


def test_no_camera_is_one_line_and_leaves_an_existing_file_alone(
    monkeypatch, tmp_path: Path, capsys
) -> None:
    device = RecordingDevice([np.zeros((480, 640, 3), np.uint8)])
    device.plugged = False
    use_device(monkeypatch, device)
    poses = tmp_path / "poses.jsonl"
    poses.write_text("an earlier recording\n")
    code, out, err = run(["track", "--camera", "0", "--out", str(poses)], capsys)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("imageglove: error: camera 0")
    assert poses.read_text() == "an earlier recording\n"


def test_a_recording_played_as_a_camera_drops_what_tracking_has_no_time_for(
    images, tmp_path: Path, capsys
) -> None:
    frames = tmp_path / "frames"
    frames.mkdir()
    for k in range(30):
        cv2.imwrite(str(frames / f"{k:04d}.png"), images[k % len(images)])
    poses = tmp_path / "poses.jsonl"
    # 1000 fps: far faster than tracking, so most frames must be dropped, never queued
    code, out, err = run(
        ["track", str(frames), "--realtime", "--fps", "1000", "--out", str(poses)], capsys
    )
    assert code == 0, err
    stream = read_stream(poses)
    assert "30 frames captured" in out
    assert 1 <= len(stream) < 30 and stream.frames[-1] == 29
    assert f"{30 - len(stream)} dropped" in out


@pytest.mark.parametrize(
    "args, message",
    [
        (["track", "--camera", "cam.yaml", "--out", "x.jsonl"], "--calibration cam.yaml"),
        (["track", "--camera", "1.5", "--out", "x.jsonl"], "not an index"),
        (["track", "in.mp4", "--camera", "0", "--out", "x.jsonl"], "not both"),
        (["track", "--out", "x.jsonl"], "--camera N"),
        (["track", "missing.mp4", "--out", "x.jsonl"], "no such video file"),
        (["track", "missing.mp4"], "nothing to write"),
        (["track", "missing.mp4", "--mjpg", "--out", "x.jsonl"], "live camera"),
        (
            ["calibrate", "colors", "a.mp4", "--glove", "g.toml", "--camera", "cam.yaml"],
            "--calibration cam.yaml",
        ),
    ],
)
def test_bad_track_arguments_get_one_line(
    args, message, tmp_path: Path, monkeypatch, capsys
) -> None:
    monkeypatch.chdir(tmp_path)
    if "missing.mp4" not in args and "in.mp4" in args:
        (tmp_path / "in.mp4").write_bytes(b"")
    with pytest.raises(SystemExit) as e:
        code = main(args)
        raise SystemExit(code)
    err = capsys.readouterr().err
    assert e.value.code == 2
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "x.jsonl").exists()
