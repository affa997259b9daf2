"""Metrics of docs/model.md section 4 against hand-computed values; CSV and JSON round trips."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from l1_pneumatic_cosim.loop.metrics import KEYS, compute_metrics, window_mask
from l1_pneumatic_cosim.recording import read_csv, read_json, write_csv, write_json


def test_metrics_by_hand():
    t = np.array([4.0, 5.0, 6.0, 7.0, 15.0, 16.0])        # window [5, 15]: the middle four
    e = np.array([9.0, 1.0, -2.0, 3.0, -4.0, 9.0])
    u = np.array([100.0, 1.0, 3.0, 0.0, 4.0, -100.0])
    p_P = np.array([0.0, 5.0, 6.0, 7.0, 8.0, 99.0])
    p_N = np.array([99.0, 4.5, 3.0, 9.5, 2.0, 0.0])
    m = compute_metrics(t, e, u, p_P, p_N)
    assert set(m) == set(KEYS)
    assert m["mean_abs_e"] == 2.5                         # (1 + 2 + 3 + 4) / 4
    assert (m["min_e"], m["max_e"]) == (-4.0, 3.0)
    assert m["std_e"] == pytest.approx(math.sqrt(7.25), rel=1e-15)   # mean -0.5; 1.5^2, 1.5^2, 3.5^2, 3.5^2
    assert m["max_abs_u"] == 4.0
    assert m["du_rms"] == pytest.approx(math.sqrt((4 + 9 + 16) / 3), rel=1e-15)   # du = 2, -3, 4
    assert (m["p_min"], m["p_max"]) == (2.0, 9.5)


def test_window_is_inclusive_on_the_ms_grid():
    t = np.arange(15001) * 1e-3
    assert window_mask(t).sum() == 10001
    assert window_mask(t, (5.0, 6.0)).sum() == 1001


def test_constant_error_and_empty_window():
    t = np.linspace(5, 15, 11)
    m = compute_metrics(t, -np.ones(11), np.full(11, 2.0), np.ones(11), np.ones(11))
    assert (m["mean_abs_e"], m["std_e"], m["du_rms"]) == (1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="no samples"):
        compute_metrics(t, t, t, t, t, window=(20.0, 30.0))


@pytest.mark.parametrize("start, stop, window", [(0.0, 15.0, (5.0, 15.0)), (0.0, 6.0, (5.0, 6.0)),
                                                  (0.0, 5.0, (0.0, 5.0)), (0.0, 1.0, (0.0, 1.0)),
                                                  (15.0, 20.0, (15.0, 20.0)), (6.0, 20.0, (6.0, 15.0))])
def test_the_metric_window_is_clipped_to_the_run_and_never_one_sample(start, stop, window):
    """A run to 5 s ends where the window starts: its metrics are the whole run's, not one sample's."""
    from l1_pneumatic_cosim.loop import Scenario
    assert Scenario(start=start, stop=stop).metric_window() == window


def test_csv_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    data = np.empty(50, dtype=[("time", "f8"), ("y", "f8"), ("plant.q_P", "f8")])
    data["time"] = np.arange(50) * 1e-3
    data["y"] = rng.normal(size=50) * 1e-3
    data["plant.q_P"] = rng.normal(size=50) ** 7
    data["y"][3] = -0.0
    path = write_csv(data, tmp_path / "sub" / "result.csv")
    assert path.read_text().splitlines()[0] == "time,y,plant.q_P"
    back = read_csv(path)
    assert back.dtype.names == data.dtype.names
    for n in data.dtype.names:
        np.testing.assert_array_equal(back[n], data[n])
    assert write_csv(data, tmp_path / "two.csv", columns=["y", "time"]).read_text().startswith("y,time\n")



def test_csv_written_all_at_once(tmp_path, monkeypatch):
    """A write that fails half way (a full disk) leaves the file as it was, and no temporary file."""
    from l1_pneumatic_cosim import recording
    data = np.zeros(3, dtype=[("time", float), ("y", float)])
    path = write_csv(data, tmp_path / "result.csv")
    before = path.read_bytes()

    def disk_full(fname, *args, **kwargs):
        Path(fname).write_text("time,y\n0,")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(recording.np, "savetxt", disk_full)
    with pytest.raises(OSError):
        write_csv(data, path)
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["result.csv"]


def test_json_round_trip(tmp_path):
    metrics = {"mean_abs_e": np.float64(2.0495265524460536e-3), "steps": np.int64(15000),
               "window_s": (5.0, 15.0), "bad": float("nan")}
    back = read_json(write_json(metrics, tmp_path / "metrics.json"))
    assert back == {"mean_abs_e": 2.0495265524460536e-3, "steps": 15000, "window_s": [5.0, 15.0], "bad": None}
