"""The latency benchmark runs every output at once, each with a real receiver."""

from __future__ import annotations

import math

from imageglove.cli import main
from imageglove.latency import LatencyConfig, format_report, run_latency_bench


def test_every_output_sends_every_frame_and_reports_its_latency() -> None:
    report = run_latency_bench(LatencyConfig(seconds=1.0, fps=30.0, recording_frames=4))
    frames = report["source"]["processed"]
    assert frames == 30
    # every captured frame was processed or dropped, but for one still waiting at the end
    assert report["source"]["captured"] - frames - report["source"]["dropped"] in (0, 1)
    assert set(report["outputs"]) == {"file", "osc", "vmc", "ws", "view", "view-video"}
    for name, out in report["outputs"].items():
        assert out["sent"] + out["dropped"] == frames or name.startswith("view"), name
        assert out["sent"] > 0, name
        med, p99 = out["latency_ms_median"], out["latency_ms_p99"]
        assert math.isfinite(med) and 0 < med <= p99, name
        if "received" in out:
            assert out.get("receiver_error") is None, name
            assert out["received"] > 0, name
    # UDP on loopback to a receiver that keeps up, and a WebSocket client that keeps up
    for name in ("osc", "vmc", "ws"):
        assert report["outputs"][name]["received"] == report["outputs"][name]["sent"], name
    # every frame's latency includes its tracking: no output can beat the processing time
    for out in report["outputs"].values():
        assert out["latency_ms_median"] > report["processing_ms_median"]
    text = format_report(report)
    assert "| osc | 30 |" in text


def test_cli_bench_latency_json(capsys) -> None:
    import json

    assert main(["bench-latency", "--seconds", "0.5", "--recording-frames", "3", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["format"] == "imageglove-latency" and report["source"]["processed"] == 15
