"""The figures 7-8 reproduction script: its numbers against hand calculation, and its outputs."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "tools" / "experiments" / "seed000_figures_7_8.py"


@pytest.fixture(scope="module")
def fig():
    spec = importlib.util.spec_from_file_location("seed000_figures_7_8", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while being defined
    spec.loader.exec_module(module)
    yield module
    sys.modules.pop(spec.name, None)


def test_near_case_by_hand(fig):
    case = fig.simulate("near", 100.0, 0.5, 300.0)
    assert case.wall_centres[:4] == [50.0, 25.0, 12.5, 6.25]
    assert case.zeta == 100.0  # full force 10000 at the start, 100
    # Step 0 runs from 100 to 50 under the wall on 50: 300 * (p - 50), capped at 10000 above
    # p = 83.3 (a third of the step), then linear to 0: mean = 10000/3 + 5000 * 2/3 = 6667.
    mid_first_step = int(0.5 * fig.SAMPLES_PER_STEP)
    assert case.position[mid_first_step] == pytest.approx(75.0)
    assert case.time_average[mid_first_step] == pytest.approx(6667, abs=60)
    assert case.potential[mid_first_step] == pytest.approx(7500)
    # Step 1 (50 -> 25, wall on 25, never saturated: 300 * 25 = 7500 at its start) averages
    # 3750 at its middle, 37.5, where the potential field is 3750: they meet.
    mid_second_step = int(1.5 * fig.SAMPLES_PER_STEP)
    assert case.time_average[mid_second_step] == pytest.approx(3750, abs=60)
    assert case.potential[mid_second_step] == pytest.approx(3750)


def test_time_average_tracks_the_potential_field_near_and_saturates_far(fig):
    near = fig.closeness(fig.simulate("near", 100.0, 0.5, 300.0))
    far = fig.closeness(fig.simulate("far", 1000.0, 0.5, 300.0))
    assert near["rms_difference_of_max_force"] < 0.05
    assert near["time_average_linear_r2"] > 0.99
    assert 0.9 < near["ratio_of_means"] < 1.1
    # Far: the divided walls give the maximum force over most of the distance, the
    # potential field only its faint gradient (seed figure 8).
    assert far["average_above_90pct_down_to"] < 0.3
    assert far["ratio_of_means"] > 2.0


def test_script_writes_json_and_csv_and_png_only_with_matplotlib(fig, tmp_path, capsys):
    assert fig.main(["--out-dir", str(tmp_path), "--sigma", "0.4"]) == 0
    data = json.loads((tmp_path / "seed000_figures_7_8.json").read_text())
    assert data["parameters"]["sigma"] == 0.4
    assert data["parameters"]["slope"] == pytest.approx(100.0 * 1.6 / 0.4)
    assert set(data["metrics"]) == {"near", "far"}
    rows = (tmp_path / "seed000_figures_7_8.csv").read_text().splitlines()
    assert rows[0].startswith("case,time_steps,position")
    assert {r.split(",")[0] for r in rows[1:]} == {"near", "far"}
    try:
        import matplotlib  # noqa: F401

        has_matplotlib = True
    except ImportError:
        has_matplotlib = False
    assert (tmp_path / "seed000_figures_7_8.png").exists() == has_matplotlib
    assert "RMS difference" in capsys.readouterr().out
    near = np.array(data["curves"]["near"]["time_average"])
    assert near.max() <= 10000


@pytest.mark.parametrize("argv", [["--sigma", "1.0"], ["--slope", "-3"]])
def test_script_rejects_bad_arguments(fig, tmp_path, argv):
    with pytest.raises(SystemExit):
        fig.main([*argv, "--out-dir", str(tmp_path)])
