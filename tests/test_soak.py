"""``imageglove bench-soak``: its measurements and its output, on a run of seconds (the
figure itself comes from a run of many minutes: docs/benchmark.md, "Soak")."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from imageglove.cli import main
from imageglove.soak import (
    SoakConfig,
    SoakReport,
    SoakSample,
    format_sample,
    format_summary,
    open_fds,
    process_rss_mb,
    report_json,
    slope_per_minute,
)

pytestmark = pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="needs Linux /proc")

SAMPLE_LINE = re.compile(r"^ +\d+\.\d{2} +\d+\.\d{2} +\d+ +\d+ +\d+$")


def test_slope_is_least_squares_per_minute(rng: np.random.Generator) -> None:
    t_s = np.arange(0.0, 1800.0, 60.0)
    mb = 200.0 + 0.04 * t_s / 60.0 + rng.normal(0, 0.001, t_s.size)
    assert slope_per_minute(t_s, mb) == pytest.approx(0.04, abs=1e-3)
    assert slope_per_minute(t_s, np.full(t_s.size, 7.0)) == pytest.approx(0.0, abs=1e-9)
    assert math.isnan(slope_per_minute(np.array([5.0]), np.array([1.0])))


def test_rss_and_fds_are_this_processs(tmp_path: Path) -> None:
    assert 1.0 < process_rss_mb() < 1e6
    before = open_fds()
    with open(tmp_path / "f", "w"):
        assert open_fds() == before + 1
    assert open_fds() == before
    # a fresh process, whose allocator holds no freed pages that could absorb the block
    code = (
        "import numpy as np; from imageglove.soak import process_rss_mb as r; "
        "a = r(); b = np.ones(64 * 2**20 // 8); print(r() - a)"
    )
    grown = float(
        subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True
        ).stdout
    )
    assert 50.0 < grown < 80.0  # a touched 64 MiB block


def test_report_formats() -> None:
    samples = [SoakSample(60.0 * k, 200.0 + 0.01 * k, 20, 9, 1800 * k) for k in range(4)]
    report = SoakReport(
        config=SoakConfig(seconds=180.0),
        samples=samples,
        rss_slope_mb_per_min=0.01,
        received={"ws": 5400},
        refused_foreign=90,
    )
    assert SAMPLE_LINE.match(format_sample(samples[1]))
    text = format_summary(report)
    assert (
        text.splitlines()[0] == "rss slope: +0.0100 MB/min (least squares over minutes 1.00-3.00)"
    )
    assert "fds: 20 at the start, 20 at the end (min 20, max 20)" in text
    out = json.loads(report_json(report))
    assert out["format"] == "imageglove-soak" and out["rss_slope_mb_per_min"] == 0.01
    assert out["config"]["method"] == "full" and len(out["samples"]) == 4


def test_bench_soak_prints_a_line_per_sample_and_the_slope(
    capsys: pytest.CaptureFixture[str],
) -> None:
    args = ["--seconds", "3", "--interval", "0.5", "--churn", "0.5", "--recording-frames", "4"]
    assert main(["bench-soak", *args]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("soak: 0.05 min of 'free' played as a 30 fps camera")
    assert lines[1].split() == ["minute", "rss", "MB", "fds", "threads", "frames"]
    rows = [line for line in lines[2:] if SAMPLE_LINE.match(line)]
    assert len(rows) >= 5 and rows == lines[2 : 2 + len(rows)]
    minutes = [float(r.split()[0]) for r in rows]
    assert minutes == sorted(minutes) and minutes[0] == 0.0
    frames = [int(r.split()[-1]) for r in rows]
    assert frames[-1] > 0  # it tracked
    tail = lines[2 + len(rows) :]
    assert re.match(r"^rss slope: [+-]\d+\.\d{4} MB/min \(least squares over minutes ", tail[0])
    assert re.match(r"^fds: \d+ at the start, \d+ at the end \(min \d+, max \d+\)", tail[1])
    received = dict(re.findall(r"(ws|view|view-video|visits) (\d+)", tail[2]))
    assert all(int(received[k]) > 0 for k in ("ws", "view", "view-video", "visits"))
    assert int(re.search(r"refused: (\d+)", tail[2]).group(1)) > 0  # type: ignore[union-attr]


def test_bench_soak_refuses_a_bad_duration(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["bench-soak", "--minutes", "0"])
    assert info.value.code == 2
    assert "--minutes: must be a positive number" in capsys.readouterr().err
