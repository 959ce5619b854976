"""report: the paper's figures and a metrics table from recorded bags.

    report BAG                       # BAG_report/: figures, metrics.md, metrics.json
    report A B --out cmp             # two runs side by side (one column per run and leg)
    report bags/* --label stroll --label average --label brisk --out out
    report bags/* --robustness 1000  # plus the robustness study over 1000 plant draws

For each run (for two legs, both legs): theta1 desired vs measured and the
error (paper Figs 5, 6, 16-18), the hip torque (Fig 3), the sliding
variables s of both controllers with their boundary layers (Figs 4, 11, 12)
and desired vs measured force (Figs 13-15); for several runs also the same
side by side and a chart of the errors at the positive and negative peaks.
Knee-stop contacts are shaded: that is where the brisk walk loses track.
With ``--robustness N`` the report also holds the robustness study
(:mod:`hipwalk_sim.core.robustness`): the RMS error over N plant draws for both
controllers and the three gaits, as a box plot and a table.

The runs are read back by :mod:`hipwalk_bringup.tools.report_runs`; the
metrics are bringup's (:mod:`hipwalk_bringup.core.leg_metrics`: the same
record of the messages and :func:`hipwalk_sim.core.metrics.compute_metrics`,
so a bag's report and bringup's printed table agree), from the configuration
the run used (stored in the bag by the recorder), plus per topic: messages,
rates, sequence gaps, reception gaps and what the recorder lost in transport.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from hipwalk_control.core import cli
# bringup's record of the messages, metrics and table rows, reused as they are.
from hipwalk_bringup.core.leg_metrics import TABLE_ROWS
from hipwalk_bringup.tools.report_runs import Run, load_run
from hipwalk_control.core import params as P

# The figures are written to files only; never open a window.
os.environ.setdefault("MPLBACKEND", "Agg")

#: Extra rows of the metrics table (per run and leg), after the monitor's TABLE_ROWS.
MESSAGE_ROWS = (
    ("samples", "samples (torque and force paired)", ""),
    ("sensor_rate_hz", "sensor rate, sample time", "Hz"),
    ("samples_missed", "recorded samples the controllers skipped", ""),
    ("lost_by_recorder", "messages lost by the recorder", ""),
    ("max_reception_gap_ms", "largest reception gap", "ms"),
)
COUNT_ROWS = ("knee_impacts", "samples", "samples_missed", "lost_by_recorder")


# ----------------------------------------------------------------------------
# Tables
# ----------------------------------------------------------------------------

def _cell(key: str, value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if key in COUNT_ROWS or isinstance(value, (int, np.integer)):
        return str(int(value))
    return f"{value:.4g}"


def _columns(runs: Sequence[Run]) -> list[tuple[Run, str]]:
    return [(run, leg) for run in runs for leg in run.legs]


def metrics_table(runs: Sequence[Run]) -> str:
    """The metrics of every run and leg as one Markdown table (one column each)."""
    many = len(runs) > 1
    columns = _columns(runs)
    settle = {run.settle_s for run in runs}
    lines = [f"Tracking metrics after {'/'.join(f'{s:g}' for s in sorted(settle))} s settling "
             "(measured theta1):",
             "| metric | " + " | ".join(run.column(leg, many) for run, leg in columns) + " |",
             "|---|" + "---|" * len(columns)]
    for key, label, unit in tuple(TABLE_ROWS) + MESSAGE_ROWS:
        cells = [_cell(key, run.metrics.get(leg, {}).get(key)) for run, leg in columns]
        label = label.replace("|", "\\|")  # a Markdown table: the labels' |x| must not split cells
        lines.append(f"| {label}{f' ({unit})' if unit else ''} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def topics_table(runs: Sequence[Run]) -> str:
    """Per-topic message statistics of every run, as a Markdown table."""
    many = len(runs) > 1
    lines = ["| run | topic | messages | rate (Hz) | stamp rate (Hz) | missing | duplicates "
             "| lost by recorder | max gap (ms) | max stamp gap (ms) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for run in runs:
        for name, stats in run.topics.items():
            lines.append("| " + " | ".join([
                run.label if many else run.path.name, name, _cell("", stats["messages"]),
                _cell("rate", stats["rate_hz"]), _cell("rate", stats["stamp_rate_hz"]),
                _cell("", stats["missing"]), _cell("", stats["duplicates"]),
                _cell("", stats["lost_by_recorder"]), _cell("gap", stats["max_gap_ms"]),
                _cell("gap", stats["max_stamp_gap_ms"])]) + " |")
    return "\n".join(lines)


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def report_json(runs: Sequence[Run]) -> dict:
    """Everything of the tables as plain JSON values (non-finite numbers as null)."""
    return _plain({"runs": [{
        "label": run.label, "bag": str(run.path), "gait": run.gait,
        "amplitude_rad": run.config.gait.amplitude_rad, "omega_radps": run.config.gait.omega_radps,
        "legs": run.legs, "settle_s": run.settle_s, "metrics": run.metrics,
        "topics": run.topics, "notes": run.notes} for run in runs]})


# ----------------------------------------------------------------------------
# Figures
# ----------------------------------------------------------------------------

def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    plt.rcParams.update({"axes.titlesize": 9, "axes.labelsize": 9})
    return plt


def _shade_contact(ax, series: dict) -> None:
    ax.fill_between(series["t"], 0, 1, where=series["knee_contact"] > 0,
                    transform=ax.get_xaxis_transform(), color="tab:red", alpha=0.15, lw=0,
                    label="knee on its stop")


def _mark_settle(ax, run: Run) -> None:
    ax.axvline(run.settle_s, color="0.4", lw=0.7, ls=":", label="end of settling")


def _gait_text(run: Run) -> str:
    g = run.config.gait
    text = f"{g.name} walk, A = {g.amplitude_rad:g} rad, omega = {g.omega_radps:.3g} rad/s"
    return text if run.label == g.name else f"{run.label}: {text}"


def _save(plt, fig, path: Path, written: list[Path]) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    written.append(path)


def write_run_figures(run: Run, out: Path, prefix: str = "") -> list[Path]:
    """The paper's figures of one run (both legs side by side); returns the written files."""
    plt = _pyplot()
    written: list[Path] = []
    legs = [leg for leg in run.legs if leg in run.series]
    if not legs:
        return written
    n = len(legs)
    title = _gait_text(run)
    phi_traj = run.config.trajectory.boundary_layer_radps
    phi_force = run.config.force.boundary_layer_n

    fig, axes = plt.subplots(2, n, figsize=(6.5 * n, 5.2), sharex=True, squeeze=False)
    for j, leg in enumerate(legs):
        s, m = run.series[leg], run.metrics[leg]
        a, b = axes[0, j], axes[1, j]
        a.plot(s["t"], s["theta1d"], "k--", lw=1.0, label="desired theta1d")
        a.plot(s["t"], s["theta1"], lw=0.9, color="tab:blue", label="measured theta1")
        _shade_contact(a, s)
        a.set(ylabel="theta1 (rad)", title=f"{leg or 'leg'}: trajectory tracking (cf. Figs 6, 16-18)")
        a.legend(fontsize=7, loc="upper right")
        b.plot(s["t"], s["error"], lw=0.8, color="tab:purple")
        _shade_contact(b, s)
        _mark_settle(b, run)
        b.axhline(0.0, color="k", lw=0.4)
        b.set(xlabel="time (s)", ylabel="theta1 - theta1d (rad)",
              title=f"error (cf. Fig 5): RMS {_cell('', m.get('rms_error_rad'))} rad after settling")
    fig.suptitle(title, fontsize=10)
    _save(plt, fig, out / f"{prefix}tracking.png", written)

    fig, axes = plt.subplots(1, n, figsize=(6.5 * n, 3.0), squeeze=False)
    for j, leg in enumerate(legs):
        s = run.series[leg]
        ax = axes[0, j]
        ax.plot(s["t"], s["torque"], lw=0.8, color="tab:green")
        _shade_contact(ax, s)
        ax.set(xlabel="time (s)", ylabel="hip torque (N m)",
               title=f"{leg or 'leg'}: commanded hip torque (cf. Fig 3)")
    fig.suptitle(title, fontsize=10)
    _save(plt, fig, out / f"{prefix}torque.png", written)

    fig, axes = plt.subplots(2, n, figsize=(6.5 * n, 5.2), sharex=True, squeeze=False)
    for j, leg in enumerate(legs):
        s, m = run.series[leg], run.metrics[leg]
        for ax, key, name, phi, unit, reach, fig_ref in (
                (axes[0, j], "s_traj", "trajectory", phi_traj, "rad/s", "t_reach_traj_s",
                 "Figs 4, 12"),
                (axes[1, j], "s_force", "force", phi_force, "N", "t_reach_force_s", "Fig 11")):
            ax.plot(s["t"], s[key], lw=0.7)
            ax.axhline(phi, color="k", lw=0.6, ls="--", label="boundary layer")
            ax.axhline(-phi, color="k", lw=0.6, ls="--")
            ax.set(ylabel=f"s ({unit})", title=f"{leg or 'leg'}: {name} s (cf. {fig_ref}); "
                   f"in its layer from {_cell('', m.get(reach))} s on")
        axes[1, j].set(xlabel="time (s)")
        axes[0, j].legend(fontsize=7, loc="upper right")
    fig.suptitle(title, fontsize=10)
    _save(plt, fig, out / f"{prefix}s.png", written)

    fig, axes = plt.subplots(2, n, figsize=(6.5 * n, 5.2), sharex=True, squeeze=False)
    for j, leg in enumerate(legs):
        s, m = run.series[leg], run.metrics[leg]
        a, b = axes[0, j], axes[1, j]
        a.plot(s["t"], s["force_desired"], "k--", lw=0.9, label="desired")
        a.plot(s["t"], s["force_measured"], lw=0.7, color="tab:orange", label="measured")
        _shade_contact(a, s)
        a.set(ylabel="cylinder force (N)", title=f"{leg or 'leg'}: force tracking (cf. Figs 13-15)")
        a.legend(fontsize=7, loc="upper right")
        b.plot(s["t"], s["force_measured"] - s["force_desired"], lw=0.7, color="tab:orange")
        b.axhline(0.0, color="k", lw=0.4)
        b.set(xlabel="time (s)", ylabel="force error (N)",
              title=f"RMS {_cell('', m.get('rms_force_error_n'))} N after settling")
    fig.suptitle(title, fontsize=10)
    _save(plt, fig, out / f"{prefix}force.png", written)
    return written


def write_comparison_figures(runs: Sequence[Run], out: Path) -> list[Path]:
    """The runs side by side: tracking and error, force, and the peak errors; returns the files."""
    plt = _pyplot()
    written: list[Path] = []
    rows = [(run, leg) for run, leg in _columns(runs) if leg in run.series]
    if not rows:
        return written
    many = True

    fig, axes = plt.subplots(len(rows), 2, figsize=(13, 2.6 * len(rows)), squeeze=False,
                             sharey="col")
    for i, (run, leg) in enumerate(rows):
        s, m = run.series[leg], run.metrics[leg]
        a, b = axes[i, 0], axes[i, 1]
        a.plot(s["t"], s["theta1d"], "k--", lw=1.0, label="desired theta1d")
        a.plot(s["t"], s["theta1"], lw=0.9, color="tab:blue", label="measured theta1")
        _shade_contact(a, s)
        name = run.column(leg, many)
        if run.label != run.config.gait.name:
            name += f" ({run.config.gait.name} walk)"
        a.set(ylabel="theta1 (rad)", title=f"{name}: trajectory tracking")
        b.plot(s["t"], s["error"], lw=0.8, color="tab:purple")
        _shade_contact(b, s)
        _mark_settle(b, run)
        b.axhline(0.0, color="k", lw=0.4)
        b.set(ylabel="error (rad)", title=f"error: RMS {_cell('', m.get('rms_error_rad'))}, "
              f"max {_cell('', m.get('max_error_rad'))} rad after settling")
        if i == 0:
            a.legend(fontsize=7, loc="upper right")
            b.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set(xlabel="time (s)")
    axes[-1, 1].set(xlabel="time (s)")
    fig.suptitle("theta1 tracking side by side (dashed: desired; red: knee on its stop; "
                 "same error scale in every row)", fontsize=10)
    _save(plt, fig, out / "compare_tracking.png", written)

    fig, axes = plt.subplots(len(rows), 1, figsize=(13, 2.4 * len(rows)), squeeze=False,
                             sharey="col")
    for i, (run, leg) in enumerate(rows):
        s, m = run.series[leg], run.metrics[leg]
        ax = axes[i, 0]
        ax.plot(s["t"], s["force_desired"], "k--", lw=0.9, label="desired")
        ax.plot(s["t"], s["force_measured"], lw=0.7, color="tab:orange", label="measured")
        _shade_contact(ax, s)
        ax.set(ylabel="force (N)", title=f"{run.column(leg, many)}: force tracking, RMS error "
               f"{_cell('', m.get('rms_force_error_n'))} N")
        if i == 0:
            ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set(xlabel="time (s)")
    _save(plt, fig, out / "compare_force.png", written)

    fig, (a, b) = plt.subplots(1, 2, figsize=(13, 3.8))
    names = [run.column(leg, many) for run, leg in rows]
    x = np.arange(len(rows))
    width = 0.27
    for k, (key, text, color) in enumerate((
            ("rms_error_rad", "RMS error", "tab:purple"),
            ("error_pos_peak_rad", "|error| at positive peaks", "tab:blue"),
            ("error_neg_peak_rad", "|error| at negative peaks (knee locked)", "tab:red"))):
        values = [run.metrics[leg].get(key, math.nan) for run, leg in rows]
        a.bar(x + (k - 1) * width, values, width, label=text, color=color)
    a.set_xticks(x, names)
    a.set(ylabel="rad", title="theta1 tracking error after settling")
    a.legend(fontsize=7)
    b.bar(x, [run.metrics[leg].get("rms_force_error_n", math.nan) for run, leg in rows],
          0.5, color="tab:orange")
    b.set_xticks(x, names)
    b.set(ylabel="N", title="RMS force error after settling")
    _save(plt, fig, out / "compare_metrics.png", written)
    return written


# ----------------------------------------------------------------------------
# The command
# ----------------------------------------------------------------------------

def default_out(bags: Sequence[str]) -> Path:
    """``BAG_report`` beside a single bag; ``comparison_report`` beside the first of several."""
    first = Path(bags[0]).resolve()
    return first.parent / (f"{first.name}_report" if len(bags) == 1 else "comparison_report")


def run_robustness(runs: Sequence[Run], draws: int, settle_s: float,
                   duration_s: float = 10.0) -> dict:
    """The robustness study (:mod:`hipwalk_sim.core.robustness`) with the first run's configuration.

    ``draws`` plant draws (+-20 %) x both controllers x the paper's three gaits,
    ``duration_s`` simulated each, in the offline vectorised simulator.
    """
    from hipwalk_sim.core import robustness

    return robustness.run_study(runs[0].config, draws, duration_s=duration_s, settle_s=settle_s,
                                progress=lambda line: print(f"report: {line}", flush=True))


def write_report(runs: Sequence[Run], out: Path, figures: bool = True,
                 study: dict | None = None) -> list[Path]:
    """Figures, metrics.md and metrics.json of ``runs`` into ``out``; returns the written files.

    With ``study`` (:func:`run_robustness`) also its table and box plot
    (``robustness.md``, ``.json``, ``.png``), and the table in metrics.md.
    """
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if figures:
        for run in runs:
            prefix = f"{run.label}_" if len(runs) > 1 else ""
            written += write_run_figures(run, out, prefix)
        if len(runs) > 1:
            written += write_comparison_figures(runs, out)
    lines = ["# hipwalk run report", ""]
    for run in runs:
        lines.append(f"- **{run.label}**: `{run.path}` ({_gait_text(run)}; "
                     f"{len(run.legs)} leg(s))")
        lines += [f"  - note: {note}" for note in run.notes]
    lines += ["", metrics_table(runs), "", "## Messages per topic", "",
              "Rates over the reception time (the recorder's wall clock) and over the message "
              "stamps (sample time); missing: sequence numbers (or stamp periods) absent between "
              "the first and the last message; lost by recorder: publication numbers DDS sent "
              "that the recorder never received.", "", topics_table(runs), ""]
    record = report_json(runs)
    if study is not None:
        from hipwalk_sim.core import robustness

        written += robustness.write_study(study, out, figure=figures)
        lines += ["## Robustness over plant draws (offline simulator)", "",
                  "The controllers keep the nominal model; the plant's masses, inertias, "
                  "piston friction and supply pressure are drawn. Both controllers run the same "
                  "draws. Figure: `robustness.png`; every draw: `robustness.json`.", "",
                  robustness.markdown_table(study), ""]
        record["robustness"] = json.loads((out / "robustness.json").read_text())["summary"]
    (out / "metrics.md").write_text("\n".join(lines), encoding="utf-8")
    written.append(out / "metrics.md")
    (out / "metrics.json").write_text(json.dumps(record, indent=2), encoding="utf-8")
    written.append(out / "metrics.json")
    return written


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = cli.ArgumentParser(prog="report", description=__doc__.splitlines()[0])
    parser.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 bag folder(s)")
    parser.add_argument("--out", help="output folder (default BAG_report, or comparison_report "
                                      "beside the first of several bags)")
    parser.add_argument("--label", action="append", default=[],
                        help="name of each run in the table and figures (in order; default: "
                             "its gait, or the bag name when gaits repeat)")
    parser.add_argument("--settle", type=float, default=2.0,
                        help="metrics ignore the first SETTLE s (default 2)")
    parser.add_argument("--gait", choices=P.GAIT_NAMES,
                        help="gait of the runs, for bags without the recorder's metadata")
    parser.add_argument("--no-figures", action="store_true", help="tables only")
    parser.add_argument("--robustness", type=int, default=0, metavar="N",
                        help="also the robustness study: N plant draws (+-20 %%) x both "
                             "controllers x the paper's three gaits, offline, with the first "
                             "bag's configuration (1000: about a minute); 0: none (default)")
    parser.add_argument("--robustness-duration", type=float, default=10.0, metavar="S",
                        help="simulated seconds per draw of --robustness (default 10)")
    options = parser.parse_args(argv)
    if options.robustness < 0:
        parser.error("--robustness must be >= 0")
    if not (math.isfinite(options.robustness_duration)
            and options.robustness_duration > options.settle):
        parser.error("--robustness-duration must be longer than --settle")
    if len(options.label) > len(options.bags):
        parser.error("more --label than bags")
    if not (math.isfinite(options.settle) and options.settle >= 0.0):
        parser.error("--settle must be >= 0")
    return options


def main(argv: list[str] | None = None) -> int:
    options = parse_args(sys.argv[1:] if argv is None else argv)
    runs: list[Run] = []
    try:
        for i, bag in enumerate(options.bags):
            label = options.label[i] if i < len(options.label) else None
            runs.append(load_run(bag, label, options.settle, options.gait))
    except (FileNotFoundError, ValueError, P.ConfigError) as exc:
        print(f"report: {exc}", file=sys.stderr)
        return 2
    # A damaged bag is reported from what could be read, and said once; the exit code tells.
    code = 0
    for run in runs:
        if run.cut:
            print(f"report: {run.damage}", file=sys.stderr, flush=True)
            code = 2
        elif run.damage:
            print(f"report: {run.damage}", flush=True)
    labels = [run.label for run in runs]
    if len(set(labels)) < len(labels):  # repeated gaits: the bag names tell the runs apart
        for i, run in enumerate(runs):
            if i >= len(options.label):
                run.label = run.path.name
    out = Path(options.out) if options.out else default_out(options.bags)
    study = None
    if options.robustness:
        study = run_robustness(runs, options.robustness, options.settle,
                               options.robustness_duration)
    try:
        written = write_report(runs, out, figures=not options.no_figures, study=study)
    except OSError as exc:
        print(f"report: cannot write {out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(metrics_table(runs))
    if study is not None:
        from hipwalk_sim.core.robustness import markdown_table

        print(markdown_table(study))
    print(f"report: wrote {len(written)} files to {out}")
    return code


if __name__ == "__main__":
    raise SystemExit(main())
