"""``track --out poses.jsonl`` is crash-safe: a process killed mid-run leaves a stream that
reads up to its last whole frame (docs/formats.md, "Pose stream")."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from imageglove.cli import main
from imageglove.errors import InputError
from imageglove.glove import default_glove
from imageglove.io.posestream import PoseStreamWriter
from pose_factory import make_pose, read_stream

# --------------------------------------------------------------------------- the reader


def _write_stream(path: Path, n: int) -> bytes:
    glove = default_glove()
    rng = np.random.default_rng(0)
    lim = glove.hand.limits_rad()
    with PoseStreamWriter(path) as w:
        for i in range(n):
            T = np.eye(4)
            T[2, 3] = 400.0 + i
            w.write(
                make_pose(
                    frame_index=i,
                    timestamp_s=i / 30,
                    palm_status="measured",
                    T_camera_palm=T,
                    digit_statuses=["seen"] * 5,
                    confidences=[1.0] * 5,
                    tips_px=rng.uniform(0, 640, (5, 2)),
                    tips_camera=rng.uniform(0, 400, (5, 3)),
                    angles_rad=rng.uniform(lim[..., 0], lim[..., 1]),
                )
            )
    return path.read_bytes()


def test_reader_skips_a_torn_last_line(tmp_path: Path) -> None:
    path = tmp_path / "poses.jsonl"
    raw = _write_stream(path, 4)
    starts = [0] + [i + 1 for i, b in enumerate(raw) if b == ord("\n")]
    last = starts[-2]  # where the fourth line begins
    for cut in (last + 1, last + 7, (last + len(raw)) // 2, len(raw) - 3, len(raw) - 2):
        path.write_bytes(raw[:cut])
        s = read_stream(path)
        assert s.frames.tolist() == [0, 1, 2], cut
    path.write_bytes(raw)  # the whole file, and the whole file without its last newline
    assert len(read_stream(path)) == 4
    path.write_bytes(raw[:-1])
    assert len(read_stream(path)) == 4


def test_reader_rejects_a_torn_line_in_the_middle(tmp_path: Path) -> None:
    path = tmp_path / "poses.jsonl"
    raw = _write_stream(path, 4)
    lines = raw.split(b"\n")
    path.write_bytes(b"\n".join([lines[0], lines[1][:50], lines[2], lines[3]]) + b"\n")
    with pytest.raises(InputError, match=":2: not valid JSON"):
        read_stream(path)
    # nor a torn last line that was then ended by a newline (not how the writer fails)
    path.write_bytes(b"\n".join([lines[0], lines[1][:50]]) + b"\n")
    with pytest.raises(InputError, match=":2: not valid JSON"):
        read_stream(path)


def test_reader_with_only_a_torn_first_line(tmp_path: Path) -> None:
    path = tmp_path / "poses.jsonl"
    raw = _write_stream(path, 1)
    path.write_bytes(raw[:100])
    with pytest.raises(InputError, match="holds no frames"):
        read_stream(path)


# --------------------------------------------------------------------------- track, killed


FRAMES = 1200  # enough that tracking outlasts every kill below (about 5 ms a frame)


@pytest.fixture(scope="module")
def image_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A long folder of rendered frames: 24 rendered, repeated by hard links."""
    root = tmp_path_factory.mktemp("crash")
    rendered = root / "rendered"
    assert main(["render", "fist", "--out", str(rendered), "--frames", "24", "--no-video"]) == 0
    src = sorted((rendered / "frames").glob("*.png"))
    folder = root / "frames"
    folder.mkdir()
    for k in range(FRAMES):
        target = folder / f"{k:06d}.png"
        try:
            os.link(src[k % len(src)], target)
        except OSError:
            shutil.copyfile(src[k % len(src)], target)
    return folder


def _start_track(folder: Path, out: Path) -> subprocess.Popen[bytes]:
    # the default camera and glove are the ones render uses
    return subprocess.Popen(
        [sys.executable, "-m", "imageglove.cli", "track", str(folder), "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )


def _wait_for_lines(
    proc: subprocess.Popen[bytes], out: Path, lines: int, timeout_s: float = 60.0
) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if out.exists() and out.read_bytes().count(b"\n") >= lines:
            return
        if proc.poll() is not None:
            pytest.fail(
                f"track ended (exit {proc.returncode}) before writing {lines} "
                f"lines: {proc.stderr.read().decode() if proc.stderr else ''}"
            )
        time.sleep(0.002)
    proc.kill()
    proc.wait()
    pytest.fail(f"track wrote fewer than {lines} lines in {timeout_s} s")


def _check_valid_stream(out: Path) -> int:
    raw = out.read_bytes()
    *whole, tail = raw.split(b"\n")
    for n, line in enumerate(whole, start=1):  # every whole line is one frame
        rec = json.loads(line)
        assert rec["format"] == "imageglove-poses" and rec["frame"] == n - 1, n
    if tail:  # at most one torn line, at the end, and it really is torn
        with pytest.raises(json.JSONDecodeError):
            json.loads(tail)
    stream = read_stream(out)
    assert stream.frames.tolist() == list(range(len(whole)))
    assert len(stream) > 0
    return len(stream)


@pytest.mark.slow
@pytest.mark.parametrize(
    "when", [("lines", 1), ("lines", 40), ("delay", 0.0131), ("delay", 0.2077)]
)
def test_track_killed_mid_run_leaves_a_valid_stream(
    image_folder: Path, tmp_path: Path, when: tuple[str, float]
) -> None:
    out = tmp_path / "poses.jsonl"
    proc = _start_track(image_folder, out)
    try:
        kind, value = when
        _wait_for_lines(proc, out, int(value) if kind == "lines" else 1)
        if kind == "delay":  # an arbitrary moment, not just after a line was seen
            time.sleep(value)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stderr is not None:
            proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL, "track finished before it was killed"
    n = _check_valid_stream(out)
    assert n < FRAMES


# --------------------------------------------------------------------------- track, killed
# at a known frame: every frame handed to the file before the kill is in it


#: Runs track with its frame source held after ``n`` frames: when frame ``n`` is asked
#: for, the first ``n`` have been tracked and sent to every sink; the script then marks
#: the moment and waits to be killed.
_HELD_SOURCE = """
import signal, sys, time
# Ctrl-C as from a terminal, even where this test runs with SIGINT ignored (a background job)
signal.signal(signal.SIGINT, signal.default_int_handler)
import imageglove.io.sources as sources
from imageglove.cli import main

n, mark = int(sys.argv[1]), sys.argv[2]
read = sources.iter_frames

def held(*args, **kwargs):
    for frame in read(*args, **kwargs):
        if frame.index == n:
            open(mark, "w").close()
            time.sleep(600)
        yield frame

sources.iter_frames = held
sys.exit(main(sys.argv[3:]))
"""


@pytest.fixture(scope="module")
def short_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """40 frames: 8 rendered, repeated by hard links."""
    root = tmp_path_factory.mktemp("held")
    assert main(["render", "open", "--out", str(root / "r"), "--frames", "8", "--no-video"]) == 0
    src = sorted((root / "r" / "frames").glob("*.png"))
    folder = root / "frames"
    folder.mkdir()
    for k in range(40):
        try:
            os.link(src[k % len(src)], folder / f"{k:06d}.png")
        except OSError:
            shutil.copyfile(src[k % len(src)], folder / f"{k:06d}.png")
    return folder


@pytest.mark.parametrize("n", [1, 3, 25])
def test_track_killed_at_frame_n_has_n_lines(short_folder: Path, tmp_path: Path, n: int) -> None:
    """A kill -9 after frame ``n`` was sent finds ``n`` lines (at most one lost): every
    frame is flushed as it is written, not when a buffer fills (one line is about 1.4 kB,
    a buffer 8 kB), and not at close."""
    out = tmp_path / "poses.jsonl"
    out.write_text("an older stream\n")
    code, _ = _signal_held_track(short_folder, out, n, signal.SIGKILL)
    assert code == -signal.SIGKILL
    lines = _check_valid_stream(out)
    assert n - 1 <= lines <= n, (lines, n)


def test_track_interrupted_closes_the_stream(short_folder: Path, tmp_path: Path) -> None:
    """Ctrl-C while frame 10 is being read: a clean stop (exit 0 with the summary, or 130),
    no traceback, and the stream closed after its 10 whole frames. The source is held
    there, so the run cannot end by itself first however slow the machine is."""
    out = tmp_path / "poses.jsonl"
    code, err = _signal_held_track(short_folder, out, 10, signal.SIGINT)
    assert code in (0, 130), err
    assert "Traceback" not in err
    assert out.read_bytes().endswith(b"\n")  # closed after a whole frame
    assert _check_valid_stream(out) == 10


def _signal_held_track(folder: Path, out: Path, n: int, signum: signal.Signals) -> tuple[int, str]:
    """Run track on ``folder`` with its source held at frame ``n``, send ``signum`` once it
    is held, and return the exit code and stderr."""
    mark = out.with_name("reached")
    proc = subprocess.Popen(
        [sys.executable, "-c", _HELD_SOURCE, str(n), str(mark)]
        + ["track", str(folder), "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 120
        while not mark.exists():
            assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
            assert time.monotonic() < deadline, "the held source was never reached"
            time.sleep(0.01)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stderr is not None:
            proc.stderr.close()
    return proc.returncode, err.decode()


def test_a_source_that_fails_before_its_first_frame_keeps_the_old_stream(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The stream's file is opened at the first frame: an unreadable source, an empty
    folder, leave an existing stream byte for byte."""
    out = tmp_path / "poses.jsonl"
    out.write_bytes(b"an older stream\n")
    (tmp_path / "empty").mkdir()
    (tmp_path / "text.mp4").write_text("not a video")
    for source in ("empty", "text.mp4"):
        assert main(["track", str(tmp_path / source), "--out", str(out)]) == 2
        assert out.read_bytes() == b"an older stream\n"
    assert capsys.readouterr().err.count("\n") == 2
