"""`rtdpd demo`, the README's main job, as a user's shell runs it: piped, so in service mode."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.realtime  # the demo flies the test vehicle through MAVSDK in real time


def test_demo_json_has_measured_beside_predicted_and_stderr_is_json_lines(tmp_path: Path) -> None:
    # The embedded default with a 3 m take-off (not 10 m): the climb and PX4's landing at 0.7 m/s
    # were most of the demo's wall time; a 20 m leg shows the measured energy beside the predicted as 250 m would.
    config = tmp_path / "rtdpd.yaml"
    config.write_text("service:\n  takeoff_altitude_m: 3.0\n")
    proc = subprocess.run(
        [sys.executable, "-m", "rtdpd", "demo", "--lambda", "0.5", "--distance", "20", "--json",
         "--config", str(config), "--log-dir", str(tmp_path / "flights")],
        capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    # Not a terminal: no progress line, and every line on stderr (MAVSDK's own too) is one JSON object.
    lines = proc.stderr.splitlines()
    events = [json.loads(line) for line in lines]
    assert "\r" not in proc.stderr
    assert {"mission.summary", "link.connected"} <= {e["event"] for e in events}
    # stdout is one JSON object: the summary, with both energies (the demo's vehicle reports its current).
    summary = json.loads(proc.stdout)
    assert summary["arrived"] is True
    measured, predicted = summary["energy_measured_j"], summary["energy_predicted_j"]
    assert measured is not None and predicted is not None
    assert abs(measured / predicted - 1.0) <= 0.10
    assert summary["energy_source"] == "measured"
    assert Path(summary["log"]).is_file() and Path(summary["plot"]).is_file()
