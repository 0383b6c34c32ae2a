"""zuav calibrate (issue #17): thresholds from nominal flights for a target false-alarm rate. The same
campaign gives the same profile; flown at a calibrated threshold, exactly the flights the calibration
counted raise that detector's alarm (the statistic it calibrates on is the one the detector tests)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("distributed")
pq = pytest.importorskip("pyarrow.parquet")

from zuav.calibrate import calibrate, calibrate_rows, ceil_sig  # noqa: E402

SCENARIO = """
name = "cal"
duration_s = 14.0
seed = 1
turbulence = "moderate"
wind = [6.0, 0.0, 0.0]
[[vehicles]]
id = 1
start = [0.0, 0.0, 0.0]
takeoff_time_s = 0.5
mission = [[0.0, 10.0, 8.0], [10.0, 10.0, 8.0]]
mission_end = "hold"
"""

CAMPAIGN = """
name = "cal"
scenario = "s.toml"
seeds = {{ start = 1, count = 24 }}
{extra}
"""


def write(tmp: Path, extra: str = "") -> Path:
    (tmp / "s.toml").write_text(SCENARIO)
    path = tmp / f"c{abs(hash(extra)) % 1000}.toml"
    path.write_text(CAMPAIGN.format(extra=extra))
    return path


def test_ceil_sig_rounds_up_to_three_digits():
    assert ceil_sig(52.801) == 52.9 and ceil_sig(0.0939001) == 0.094 and ceil_sig(3.5) == 3.5
    assert all(ceil_sig(x) >= x for x in (1.0000001, 123456.0, 9.999e-5))


def test_calibration_reproduces_its_profile_and_its_thresholds_give_the_counted_alarms(tmp_path):
    # a high target on 24 flights of 14 s (0.093 h): floor(40 x 0.093) = 3 false alarms allowed
    cal = calibrate(write(tmp_path), tmp_path / "a", target_per_hour=40.0, workers=2, progress=lambda s: None)
    again = calibrate(write(tmp_path), tmp_path / "b", target_per_hour=40.0, workers=2, progress=lambda s: None)
    text = (tmp_path / "a" / "profile.toml").read_text()
    assert text == (tmp_path / "b" / "profile.toml").read_text()
    assert cal["allowed_false_alarms"] == 3 and cal["nominal_flights"] == 24
    assert "[detectors]" in text and "cusum_h" in text and "cn0_drop_db: not calibrated" in text
    assert json.loads((tmp_path / "a" / "calibration.json").read_text())["thresholds"] == again["thresholds"]
    t = cal["thresholds"]["cusum_h"]
    assert t["false_alarm_flights"] <= 3 and t["value"] > t["median_nominal"]
    # fly the same flights at the calibrated CUSUM threshold: the alarm column agrees with the count
    h = t["value"]
    path = write(tmp_path, f'[[vary]]\npath = "detectors.cusum_h"\nvalues = [{h!r}]')
    from zuav.campaign import run_campaign

    res = run_campaign(path, tmp_path / "at", workers=2, progress=lambda s: None)
    rows = pq.read_table(res["results"]).to_pylist()
    alarmed = sum(r.get("alarm.cusum_s") is not None for r in rows)
    assert alarmed == t["false_alarm_flights"]


def test_calibration_refuses_results_without_nominal_flights():
    with pytest.raises(ValueError, match="no nominal flights"):
        calibrate_rows([{"error": "", "attack_start_s": 3.0, "duration_s": 10.0}], 0.1)
    with pytest.raises(ValueError, match="give a number"):
        calibrate_rows([{"error": "", "attack_start_s": None, "duration_s": 10.0}], float("nan"))


def test_zuav_calibrate_on_the_command_line(tmp_path):
    out = subprocess.run([sys.executable, "-m", "zuav.cli", "calibrate", str(write(tmp_path)), "--out", str(tmp_path / "o"),
                          "--target-per-hour", "40", "--workers", "1"], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert "24 nominal flights" in out.stdout and "cusum_h" in out.stdout and (tmp_path / "o" / "profile.toml").is_file()
    bad = subprocess.run([sys.executable, "-m", "zuav.cli", "calibrate", str(tmp_path / "missing.toml")],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "missing.toml" in bad.stderr
