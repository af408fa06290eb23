"""tools/experiments/plot_recording.py turns a session recording into the seeds' plot data."""

from __future__ import annotations

import csv
import importlib.util
import json
import time
from pathlib import Path

import numpy as np

from telehaptic.recording import SCHEMAS, Recorder

SCRIPT = Path(__file__).resolve().parents[2] / "tools" / "experiments" / "plot_recording.py"


def load_script():
    spec = importlib.util.spec_from_file_location("plot_recording", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_guidance_recording_becomes_centering_width_and_trajectory_series(tmp_path):
    path = tmp_path / "guidance.mcap"
    base_ns = time.time_ns()
    with Recorder(path, "guidance") as recorder:
        recorder.add_channel("/tracker", SCHEMAS["telehaptic.Tracker"])
        recorder.add_channel("/arm_pose", SCHEMAS["telehaptic.ArmPose"])
        for i in range(30):
            recorder.write("/tracker", {
                "found": True, "u_px": 160.0 + 60 - 2 * i, "v_px": 120.0, "width_px": 40.0 + i,
                "distance_to_centre_px": 60.0 - 2 * i, "distance_m": 0.3 - 0.005 * i},
                log_time_ns=base_ns + i * 33_000_000)
            recorder.write("/arm_pose", {"joint_angles_rad": [0.0] * 5,
                                         "gripper_xyz_m": [0.3, 0.01 * i, 0.2],
                                         "commanded": False},
                           log_time_ns=base_ns + i * 33_000_000)
    script = load_script()
    figures = script.extract(path)
    assert set(figures) == {"centering_distance", "perceived_width", "arm_trajectory"}
    np.testing.assert_allclose(figures["centering_distance"]["distance_to_centre_px"],
                               60.0 - 2 * np.arange(30))
    t_s = figures["centering_distance"]["t_s"]
    assert abs(t_s[-1] - t_s[0] - 29 * 0.033) < 1e-6
    written = script.write(figures, tmp_path / "out")
    with (tmp_path / "out" / "arm_trajectory.csv").open() as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["t_s", "gripper_xyz_m[0]", "gripper_xyz_m[1]", "gripper_xyz_m[2]"]
    assert len(rows) == 31
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["perceived_width"]["width_px_last"] == 69.0
    assert all(p.exists() for p in written)
