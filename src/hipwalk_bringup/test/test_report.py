"""The report's metrics on a synthetic bag, against values computed here from the definitions."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import cdr_samples
from hipwalk_bringup.ros import bag_topics, bag_writer
from hipwalk_bringup.tools import report, report_runs
from hipwalk_control.core.config import load_config
from hipwalk_control.core.params import flatten
from source_tree import CONFIG_DIR

PERIOD_S = 1e-3
N = 4000
SETTLE_S = 2.0
DROPPED = set(range(3000, 3010))     # samples no controller answered (after both reach times)
PHI_TRAJ = 0.25                      # the run's boundary layer (not the YAML's): from the bag
CONTACT = [(0.2, 0.4), (1.0, 1.3), (2.2, 2.6), (3.1, 3.3)]  # knee on its stop


def _arrays():
    cfg = load_config(CONFIG_DIR, overrides={"gait.name": "average"})
    amplitude, omega = cfg.gait.amplitude_rad, cfg.gait.omega_radps
    t = np.arange(N) * PERIOD_S
    theta1d = -amplitude * np.sin(omega * t)
    error = 0.01 * np.sin(3.0 * t) + 0.002
    torque = np.sin(2.0 * t) * (1.0 + t)
    s_traj = np.where(t < 0.3, 1.0, np.where(t < 0.6, 0.3, 0.1))
    s_force = np.where(t < 0.05, 20.0, 1.0)
    force_desired = 10.0 * np.sin(t)
    force_measured = force_desired + 0.5 * np.cos(5.0 * t)
    theta2 = np.full(N, -0.3)
    for start, end in CONTACT:
        inside = (t >= start) & (t < end)
        theta2[inside] = 0.0
        theta2[inside & (np.arange(N) % 7 == 0)] = -0.005  # flicker on the stop: no new impact
    return cfg, dict(t=t, theta1d=theta1d, error=error, torque=torque, s_traj=s_traj,
                     s_force=s_force, force_desired=force_desired,
                     force_measured=force_measured, theta2=theta2)


@pytest.fixture(scope="module")
def synthetic_bag(tmp_path_factory):
    cfg, a = _arrays()
    path = tmp_path_factory.mktemp("report") / "synthetic"
    writer = bag_writer.BagWriter(path)
    topics = {role: writer.add_topic(bag_topics.TopicSpec(name, msgtype, True, 1000, ""))
              for role, name, msgtype in (
                  ("sensors", "/hip/sensors", "hipwalk_msgs/msg/HipSensors"),
                  ("torque", "/hip/torque", "hipwalk_msgs/msg/HipTorque"),
                  ("force", "/hip/force", "hipwalk_msgs/msg/ForceState"))}
    flat = flatten(cfg)
    flat["trajectory.boundary_layer_radps"] = PHI_TRAJ
    writer.set_custom_data("hipwalk.config", json.dumps(flat))
    writer.set_custom_data("hipwalk.gait", "average")
    writer.set_custom_data("hipwalk.legs", json.dumps([""]))
    writer.set_custom_data("hipwalk.reception", json.dumps({"/hip/sensors": {
        "received": N, "first_publication": 2, "last_publication": N + 3,
        "missed_before_first": 1, "lost_between": 2, "ordered": True}}))
    writer.start()
    for k in range(N):
        stamp = k * 1_000_000
        received = 5_000_000_000 + k * 2_000_000  # the recorder's clock: 500 Hz (lockstep)
        if k not in DROPPED:
            writer.put(topics["sensors"], received, cdr_samples.hip_sensors(
                stamp, k, 3e5, 3e5, 0.05, float(a["theta2"][k])))
            writer.put(topics["torque"], received + 1, cdr_samples.hip_torque(
                stamp, k, torque=float(a["torque"][k]), theta1d=float(a["theta1d"][k]),
                theta1=float(a["theta1d"][k] + a["error"][k]), error=float(a["error"][k]),
                dtheta1=0.0, theta2=float(a["theta2"][k]), s=float(a["s_traj"][k]), phi=PHI_TRAJ,
                gain=1.0))
            writer.put(topics["force"], received + 2, cdr_samples.force_state(
                stamp, k, desired=float(a["force_desired"][k]),
                measured=float(a["force_measured"][k]), s=float(a["s_force"][k]), phi=15.0))
    writer.close()
    return path, cfg, a


def test_metrics_agree_with_the_definitions(synthetic_bag):
    path, cfg, a = synthetic_bag
    run = report_runs.load_run(path, settle_s=SETTLE_S)
    m = run.metrics[""]
    kept = np.array([k not in DROPPED for k in range(N)])
    t = a["t"][kept]
    settled = t >= SETTLE_S
    e = a["error"][kept][settled]
    assert m["rms_error_rad"] == pytest.approx(math.sqrt(np.mean(e ** 2)), rel=1e-12)
    assert m["max_error_rad"] == pytest.approx(np.max(np.abs(e)), rel=1e-12)
    df = (a["force_desired"] - a["force_measured"])[kept][settled]
    assert m["rms_force_error_n"] == pytest.approx(math.sqrt(np.mean(df ** 2)), rel=1e-12)
    assert m["peak_torque_nm"] == pytest.approx(np.max(np.abs(a["torque"][kept][settled])))
    # s stays in its layer from the first sample after the last one outside it.
    assert m["t_reach_traj_s"] == pytest.approx(0.6)   # the bag's Phi 0.25, not the YAML's
    assert m["t_reach_force_s"] == pytest.approx(0.05)
    # Peaks of theta1d = -A sin(wt) at t = (2j+1) pi / (2w): negative for even j.
    omega = cfg.gait.omega_radps
    peaks = [(2 * j + 1) * math.pi / (2 * omega) for j in range(8)]
    pos = [abs(a["error"][round(p / PERIOD_S)]) for j, p in enumerate(peaks)
           if SETTLE_S <= p < N * PERIOD_S and j % 2 == 1]
    neg = [abs(a["error"][round(p / PERIOD_S)]) for j, p in enumerate(peaks)
           if SETTLE_S <= p < N * PERIOD_S and j % 2 == 0]
    assert pos and neg
    assert m["error_pos_peak_rad"] == pytest.approx(np.mean(pos), rel=1e-9)
    assert m["error_neg_peak_rad"] == pytest.approx(np.mean(neg), rel=1e-9)
    assert m["knee_impacts"] == len(CONTACT)
    assert m["samples"] == N - len(DROPPED)
    assert m["samples_missed"] == 0  # the sensors topic misses the same samples
    assert m["lost_by_recorder"] == 3
    kept_t = a["t"][kept]
    assert m["sensor_rate_hz"] == pytest.approx((kept_t.size - 1) / (kept_t[-1] - kept_t[0]))


def test_topic_statistics(synthetic_bag):
    path, _, _ = synthetic_bag
    run = report_runs.load_run(path, settle_s=SETTLE_S)
    sensors = run.topics["/hip/sensors"]
    assert sensors["messages"] == N - len(DROPPED)
    assert sensors["missing"] == len(DROPPED) and sensors["duplicates"] == 0
    n = N - len(DROPPED)  # messages over the time from the first to the last
    assert sensors["rate_hz"] == pytest.approx((n - 1) / ((N - 1) * 2e-3))   # reception clock
    assert sensors["stamp_rate_hz"] == pytest.approx((n - 1) / ((N - 1) * 1e-3))
    assert sensors["max_stamp_gap_ms"] == pytest.approx((len(DROPPED) + 1) * 1.0)
    assert sensors["max_gap_ms"] == pytest.approx((len(DROPPED) + 1) * 2.0)
    assert sensors["lost_by_recorder"] == 3
    assert run.topics["/hip/force"]["lost_by_recorder"] is None  # no publication numbers


def test_report_command_writes_figures_and_tables(synthetic_bag, tmp_path, capsys):
    path, _, _ = synthetic_bag
    out = tmp_path / "one"
    assert report.main([str(path), "--out", str(out), "--settle", str(SETTLE_S)]) == 0
    printed = capsys.readouterr().out
    assert "| RMS theta1 error after settling (rad) |" in printed
    for name in ("tracking.png", "torque.png", "s.png", "force.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    data = json.loads((out / "metrics.json").read_text())
    run = report_runs.load_run(path, settle_s=SETTLE_S)
    assert data["runs"][0]["metrics"][""]["rms_error_rad"] == pytest.approx(
        run.metrics[""]["rms_error_rad"])
    assert "## Messages per topic" in (out / "metrics.md").read_text()

    both = tmp_path / "two"
    assert report.main([str(path), str(path), "--label", "A", "--label", "B", "--out",
                        str(both), "--no-figures"]) == 0
    assert "| metric | A | B |" in capsys.readouterr().out
    assert report.main([str(path), str(path), "--label", "A", "--label", "B", "--out",
                        str(both)]) == 0
    for name in ("compare_tracking.png", "compare_force.png", "compare_metrics.png",
                 "A_tracking.png", "B_force.png"):
        assert (both / name).is_file(), name


def test_report_holds_the_robustness_study(synthetic_bag, tmp_path, capsys):
    path, _, _ = synthetic_bag
    out = tmp_path / "robust"
    with pytest.raises(SystemExit):
        report.main([str(path), "--robustness", "-1"])
    assert report.main([str(path), "--out", str(out), "--robustness", "4",
                        "--robustness-duration", "1.5", "--settle", "0.5"]) == 0
    printed = capsys.readouterr().out
    assert "| brisk | hybrid |" in printed and "4 plant draws" in printed
    assert (out / "robustness.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "## Robustness over plant draws" in (out / "metrics.md").read_text()
    summary = json.loads((out / "metrics.json").read_text())["robustness"]
    assert set(summary) == {"stroll", "average", "brisk"}
    assert set(summary["brisk"]) == {"paper", "hybrid"}
    assert summary["brisk"]["paper"]["draws"] == 4
    drawn = json.loads((out / "robustness.json").read_text())["rms_error_rad"]
    assert len(drawn["average"]["hybrid"]) == 4


def test_report_refuses_what_is_not_a_bag(tmp_path, capsys):
    assert report.main([str(tmp_path / "nothing")]) == 2
    assert "no metadata.yaml" in capsys.readouterr().err
