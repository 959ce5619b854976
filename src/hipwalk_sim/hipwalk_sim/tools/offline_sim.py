"""Console script ``offline_sim``: run the closed loop offline, write data and figures.

Examples
--------
``offline_sim --gait average --duration 10 --out /tmp/avg`` writes
``timeseries.npz``, ``timeseries.csv``, ``metrics.json`` and the figures
``torque.png``, ``s.png``, ``error.png``, ``tracking.png`` (like the
paper's Figs 3-6), plus ``force.png`` (Figs 13-15) and ``knee.png``.
``offline_sim --gait brisk --draws 100`` runs 100 plant-parameter draws
(+-20 % uniform) and prints the statistics of each metric.
``offline_sim --set sensors.adc_bits=12 --set sensors.position_noise_m=0``
changes YAML parameters for one run (e.g. to see what sensor resolution
buys). ``offline_sim --gait brisk --controller hybrid`` runs the knee-stop-aware
controller (the same as ``--set trajectory.controller=hybrid``);
``--gait passive`` tracks the passive walker's limit cycle.
``offline_sim --study --draws 1000 --out out/robustness`` runs the
robustness study (:mod:`hipwalk_sim.core.robustness`): the same 1000 draws for
both controllers and the three paper gaits, a PNG and a Markdown/JSON table;
with ``--knee-stops`` the plant's knee stop is drawn too (angle, stiffness,
damping, or none), for ``--draws`` alone as well.

Bad input exits with a one-line message and status 2.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from hipwalk_control.core import cli
from hipwalk_control.core.config import load_config
from hipwalk_control.ros.config_location import config_dir
from hipwalk_control.core.params import CONTROLLERS, GAIT_NAMES, ConfigError

# The figures are written to files only; never open a window.
os.environ.setdefault("MPLBACKEND", "Agg")


def build_parser() -> argparse.ArgumentParser:
    """The command-line parser of ``offline_sim``."""
    p = cli.ArgumentParser(
        prog="offline_sim",
        description="Offline closed-loop simulation of the hip-actuated leg "
                    "(trajectory SMC -> force SMC -> valve, tubes, cylinder, leg, knee stop).")
    p.add_argument("--gait", choices=GAIT_NAMES, default=None,
                   help="gait of gaits.yaml (default: gait.name there)")
    p.add_argument("--omega", type=float, default=None,
                   help="override the gait frequency omega (rad/s); makes the gait custom")
    p.add_argument("--amplitude", type=float, default=None,
                   help="override the gait amplitude (rad); makes the gait custom")
    p.add_argument("--duration", type=float, default=10.0, help="simulated time (s), default 10")
    p.add_argument("--settle", type=float, default=2.0,
                   help="settling time excluded from the metrics (s), default 2")
    p.add_argument("--no-knee-stop", action="store_true", help="switch the knee stop off")
    p.add_argument("--no-model-error", action="store_true",
                   help="exact controller model (factors 1.0 instead of gains.yaml)")
    p.add_argument("--ideal-sensors", action="store_true",
                   help="exact measurements: no ADC quantisation, no noise")
    p.add_argument("--seed", type=int, default=None, help="noise / draw seed (default sim.seed)")
    p.add_argument("--draws", type=int, default=0,
                   help="vectorised mode: N plant-parameter draws (no time series)")
    p.add_argument("--spread", type=float, default=0.2,
                   help="relative half-width of the uniform draws, default 0.2")
    p.add_argument("--controller", choices=CONTROLLERS, default=None,
                   help="trajectory controller (default: trajectory.controller of gains.yaml)")
    p.add_argument("--study", action="store_true",
                   help="with --draws and --out: robustness study, both controllers x the "
                        "gaits of --study-gaits, plot and table")
    p.add_argument("--knee-stops", action="store_true",
                   help="with --draws: draw the plant's knee stop too (its angle, stiffness "
                        "and damping, or none: hipwalk_sim.core.draws.draw_knee_stops)")
    p.add_argument("--study-gaits", nargs="+", choices=GAIT_NAMES,
                   default=["stroll", "average", "brisk"],
                   help="gaits of --study (default: the paper's three)")
    p.add_argument("--config-dir", default=None, help="folder of the YAML files")
    p.add_argument("--params-file", action="append", default=[], metavar="FILE",
                   help="a ROS parameters file merged over the YAML files, e.g. what tune "
                        "or calibrate wrote (repeatable; later files win; --set wins over all)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a YAML parameter, e.g. --set sensors.adc_bits=12 "
                        "(repeatable; the value is parsed as YAML)")
    p.add_argument("--out", default=None, help="output folder (data, metrics.json, figures)")
    p.add_argument("--format", choices=("npz", "csv", "both"), default="both",
                   help="time-series file format, default both")
    p.add_argument("--no-figures", action="store_true", help="do not write PNG figures")
    return p


def _fail(message: str) -> int:
    print(f"offline_sim: error: {message}", file=sys.stderr)
    return 2


def _format_table(rows: list[tuple[str, str]]) -> str:
    width = max(len(name) for name, _ in rows)
    return "\n".join(f"  {name:<{width}}  {value}" for name, value in rows)


def _fmt(value: float) -> str:
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    if abs(value) >= 1e4 or (value != 0 and abs(value) < 1e-3):
        return f"{value:.4e}"
    return f"{value:.5g}"


def write_timeseries(series: dict, out: Path, fmt: str) -> list[Path]:
    """Write the time series as ``timeseries.npz`` and/or ``timeseries.csv``; return the paths."""
    written = []
    if fmt in ("npz", "both"):
        path = out / "timeseries.npz"
        np.savez_compressed(path, **series)
        written.append(path)
    if fmt in ("csv", "both"):
        path = out / "timeseries.csv"
        names = list(series)
        np.savetxt(path, np.column_stack([series[n] for n in names]), delimiter=",",
                   header=",".join(names), comments="", fmt="%.9g")
        written.append(path)
    return written


def write_figures(result, out: Path, cfg) -> list[Path]:
    """PNG figures of a run, after the paper's Figs 3-6 (and 13-15 for the force).

    Returns the written paths.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = result.series
    t = s["t"]
    g = result.gait
    title = (f"{g.name} walk (A = {g.amplitude_rad:g} rad, omega = {g.omega_radps:.4g} rad/s), "
             f"knee stop {'on' if result.options['knee_stop'] else 'off'}")
    figures = []

    def save(fig, name):
        fig.suptitle(title, fontsize=9)
        fig.tight_layout()
        path = out / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        figures.append(path)

    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.plot(t, s["torque"], lw=0.8, label="commanded")
    ax.plot(t, s["torque_actual"], lw=0.8, alpha=0.7, label="delivered by the cylinder")
    ax.set(xlabel="time (s)", ylabel="hip torque (N m)", title="Torque (cf. paper Fig 3)")
    ax.legend(fontsize=8)
    save(fig, "torque.png")

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 4.8), sharex=True)
    phi = cfg.trajectory.boundary_layer_radps
    a1.plot(t, s["s_traj"], lw=0.7)
    a1.axhline(phi, color="k", lw=0.5, ls="--")
    a1.axhline(-phi, color="k", lw=0.5, ls="--")
    a1.set(ylabel="s trajectory (rad/s)", title="Sliding variables (cf. Figs 4, 11, 12)")
    phif = cfg.force.boundary_layer_n
    a2.plot(t, s["s_force"], lw=0.7, color="C1")
    a2.axhline(phif, color="k", lw=0.5, ls="--")
    a2.axhline(-phif, color="k", lw=0.5, ls="--")
    a2.set(xlabel="time (s)", ylabel="s force (N)")
    save(fig, "s.png")

    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.plot(t, s["error"], lw=0.8, label="true")
    ax.plot(t, s["error_measured"], lw=0.5, alpha=0.6, label="as measured")
    ax.set(xlabel="time (s)", ylabel="theta1 - theta1d (rad)",
           title="Trajectory error (cf. Fig 5)")
    ax.legend(fontsize=8)
    save(fig, "error.png")

    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.plot(t, s["theta1d"], lw=1.0, ls="--", label="theta1d")
    ax.plot(t, s["theta1"], lw=0.8, label="theta1")
    ax.plot(t, s["theta2"], lw=0.6, alpha=0.7, label="theta2 (knee)")
    ax.set(xlabel="time (s)", ylabel="angle (rad)", title="Trajectory tracking (cf. Figs 6, 16-18)")
    ax.legend(fontsize=8)
    save(fig, "tracking.png")

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 4.8), sharex=True)
    a1.plot(t, s["force_desired"], lw=0.8, label="desired")
    a1.plot(t, s["force_measured"], lw=0.6, alpha=0.8, label="measured")
    a1.set(ylabel="cylinder force (N)", title="Force tracking (cf. Figs 13-15)")
    a1.legend(fontsize=8)
    a2.plot(t, s["p1"] / 1e5, lw=0.7, label="P1")
    a2.plot(t, s["p2"] / 1e5, lw=0.7, label="P2")
    a2.set(xlabel="time (s)", ylabel="pressure (bar abs)")
    a2.legend(fontsize=8)
    save(fig, "force.png")

    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.plot(t, s["theta2"], lw=0.8, label="theta2")
    ax.fill_between(t, 0, 1, where=s["knee_contact"] > 0, transform=ax.get_xaxis_transform(),
                    alpha=0.2, color="r", label="knee on its stop")
    ax.set(xlabel="time (s)", ylabel="knee angle (rad)", title="Knee and knee-stop contact")
    ax.legend(fontsize=8)
    save(fig, "knee.png")
    return figures


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``offline_sim``; returns the exit status (0 ok, 2 bad input)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse already printed its one-line usage error
        return int(exc.code) if exc.code is not None else 2
    # Numeric sanity here, so that the messages are one line.
    for name in ("omega", "amplitude", "duration", "settle", "spread"):
        value = getattr(args, name)
        if value is not None and not math.isfinite(value):
            return _fail(f"--{name} must be finite, got {value!r}")
    if args.duration <= 0:
        return _fail(f"--duration must be > 0 s, got {args.duration!r}")
    if args.settle < 0:
        return _fail(f"--settle must be >= 0 s, got {args.settle!r}")
    if args.omega is not None and args.omega <= 0:
        return _fail(f"--omega must be > 0 rad/s, got {args.omega!r}")
    if args.amplitude is not None and args.amplitude < 0:
        return _fail(f"--amplitude must be >= 0 rad, got {args.amplitude!r}")
    if args.draws < 0:
        return _fail(f"--draws must be >= 0, got {args.draws!r}")
    if not 0 <= args.spread < 1:
        return _fail(f"--spread must be in [0, 1), got {args.spread!r}")
    if args.study and (args.draws < 1 or args.out is None):
        return _fail("--study needs --draws N (N >= 1) and --out DIR")
    if args.knee_stops and (args.draws < 1 or args.no_knee_stop):
        return _fail("--knee-stops needs --draws N (N >= 1) and draws the stop: "
                     "not with --no-knee-stop")
    out = None
    if args.out is not None:
        try:
            out = cli.output_folder(args.out)
        except ValueError as exc:
            return _fail(str(exc))

    # Imported here: compiling the kernels is not needed for --help or bad input.
    from hipwalk_control.core.gaits import gait_range
    from hipwalk_control.core.geometry import check_working_range
    from hipwalk_sim.core import closed_loop as cl
    from hipwalk_sim.core import draws as dr
    from hipwalk_sim.core.metrics import METRIC_NAMES

    try:
        overrides = cli.set_overrides(args.set, args.controller)
    except ValueError as exc:
        return _fail(str(exc))
    for path in args.params_file:
        if not Path(path).is_file():
            return _fail(f"--params-file {path}: no such file")
    try:
        cfg = load_config(config_dir(args.config_dir), overrides=overrides,
                          extra_files=args.params_file)
        gait = cl.resolve_gait(cfg, args.gait, args.omega, args.amplitude)
        check_working_range(cfg.actuator, *gait_range(gait))
    except (ConfigError, ValueError, OSError) as exc:
        return _fail(cli.first_line(exc))
    if args.study:
        from hipwalk_sim.core import robustness

        try:
            study = robustness.run_study(cfg, args.draws, spread=args.spread,
                                         gaits=args.study_gaits, duration_s=args.duration,
                                         settle_s=args.settle, seed=args.seed,
                                         knee_stops=args.knee_stops,
                                         progress=lambda text: print(text, flush=True))
        except (ConfigError, ValueError) as exc:
            return _fail(cli.first_line(exc))
        print(robustness.markdown_table(study))
        for path in robustness.write_study(study, out, figure=not args.no_figures):
            print(f"wrote {path}")
        return 0

    common = dict(gait=gait, duration_s=args.duration, settle_s=args.settle,
                  knee_stop=False if args.no_knee_stop else None,
                  model_error=not args.no_model_error, ideal_sensors=args.ideal_sensors,
                  seed=args.seed)
    header = (f"{cfg.trajectory.controller} controller; "
              f"gait {gait.name}: amplitude {gait.amplitude_rad:.4g} rad, omega "
              f"{gait.omega_radps:.6g} rad/s; duration {args.duration:g} s, settle "
              f"{args.settle:g} s; knee stop {'off' if args.no_knee_stop else 'on'}; model "
              f"error {'off' if args.no_model_error else 'on'}; sensors "
              f"{'ideal' if args.ideal_sensors else 'ADC + noise'}")
    try:
        if args.draws > 0:
            draws = dr.plant_draws(cfg, args.draws, args.spread, args.seed, args.knee_stops)
            start = time.perf_counter()
            metrics = dr.run_draws(cfg, draws, **common)
            wall = time.perf_counter() - start
            print(header)
            print(f"{args.draws} draws (+-{100 * args.spread:g} % uniform), wall {wall:.2f} s")
            rows = [("metric", "mean          std           min           max")]
            for name in METRIC_NAMES:
                v = metrics[name]
                ok = v[np.isfinite(v)]
                if ok.size:
                    rows.append((name, "  ".join(f"{f:<12.5g}" for f in
                                                 (ok.mean(), ok.std(), ok.min(), ok.max()))
                                 + (f"  ({v.size - ok.size} nan)" if ok.size < v.size else "")))
                else:
                    rows.append((name, "all nan"))
            print(_format_table(rows))
            if out is not None:
                np.savez_compressed(out / "draws.npz", **{f"param_{k}": v for k, v in draws.items()},
                                    **metrics)
                summary = {name: {"mean": float(np.nanmean(v)) if np.any(np.isfinite(v)) else None,
                                  "max": float(np.nanmax(v)) if np.any(np.isfinite(v)) else None}
                           for name, v in metrics.items()}
                (out / "metrics.json").write_text(json.dumps(
                    {"options": {**{k: v for k, v in common.items() if k != "gait"},
                                 "gait": gait.name, "amplitude_rad": gait.amplitude_rad,
                                 "omega_radps": gait.omega_radps, "draws": args.draws,
                                 "spread": args.spread},
                     "summary": summary}, indent=2))
            return 0
        start = time.perf_counter()
        result = cl.run_closed_loop(cfg, **common)
        wall = time.perf_counter() - start
    except (ConfigError, ValueError) as exc:
        return _fail(cli.first_line(exc))
    print(header)
    print(f"simulated {result.options['duration_s']:g} s in {wall:.2f} s wall (incl. compile)")
    print(_format_table([(k, _fmt(v)) for k, v in result.metrics.items()]))
    if out is not None:
        write_timeseries(result.series, out, args.format)
        (out / "metrics.json").write_text(json.dumps(
            {"options": {**result.options, "gait": gait.name,
                         "amplitude_rad": gait.amplitude_rad, "omega_radps": gait.omega_radps},
             "metrics": {k: (None if math.isnan(v) else v) for k, v in result.metrics.items()}},
            indent=2))
        if not args.no_figures:
            write_figures(result, out, cfg)
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
