"""Console script ``tune``: robust gain tuning of one controller for one gait.

Examples
--------
``tune --gait brisk --controller hybrid --draws 200 --trials 40 --out out/tune/brisk``
searches the hybrid law's gains (the ``space.hybrid`` list of tune.yaml in the
configuration folder) for the brisk gait. Each candidate is judged over the
same 200 plant draws (+-20 %, and the knee stop drawn with ``--knee-stops``)
by the objective of tune.yaml (:func:`hipwalk_sim.core.tuning.robust_objective`:
p90 RMS theta1 error plus a penalty for torque saturation). The first trial
is the configured gains. The optimiser is optuna's TPE sampler, seeded: the
same ``--seed`` gives the same trials and the same result, whatever the
number of workers (each trial's draws run in parallel, trials in turn).

The draws run on Dask (:mod:`hipwalk_sim.tools.draw_runners`): a
``LocalCluster`` of ``--workers`` processes of this machine by default,
``--scheduler tcp://host:8786`` for an existing cluster (its workers need
this workspace installed), ``--in-process`` for numba's threads in this
process alone.

Written into ``--out``: ``tuned.yaml`` (a ROS parameters file:
``bringup --params-file tuned.yaml``, ``offline_sim --params-file
tuned.yaml``), ``report.md`` (the configured against the tuned gains on the
tuning draws and on as many fresh draws), ``convergence.png``,
``robustness.png`` (box plot of the RMS error over the fresh draws),
``trials.csv`` and ``tune.json``.

Bad input (a bad search space, an unreachable scheduler) exits with a
one-line message and status 2.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from hipwalk_control.core import cli
from hipwalk_control.core.config import load_config
from hipwalk_control.core.params import CONTROLLERS, GAIT_NAMES, ConfigError
from hipwalk_control.ros.config_location import config_dir

os.environ.setdefault("MPLBACKEND", "Agg")

#: The fresh draws of the report use this seed offset from ``--seed``.
VALIDATION_SEED_OFFSET = 1_000_003


def build_parser() -> cli.ArgumentParser:
    """The command-line parser of ``tune``."""
    p = cli.ArgumentParser(prog="tune", description=__doc__.split("\n\n")[0].split(": ", 1)[1])
    p.add_argument("--gait", choices=GAIT_NAMES, required=True, help="the gait tuned for")
    p.add_argument("--controller", choices=CONTROLLERS, default=None,
                   help="the trajectory law whose gains are tuned (default: the configured one)")
    p.add_argument("--draws", type=int, default=200, help="plant draws per trial, default 200")
    p.add_argument("--trials", type=int, default=40, help="candidates tried, default 40")
    p.add_argument("--spread", type=float, default=0.2,
                   help="relative half-width of the plant draws, default 0.2")
    p.add_argument("--knee-stops", action="store_true",
                   help="draw the plant's knee stop too (angle, stiffness, damping, or none)")
    p.add_argument("--duration", type=float, default=10.0, help="simulated time per draw, s")
    p.add_argument("--settle", type=float, default=2.0, help="settling time (not judged), s")
    p.add_argument("--seed", type=int, default=1, help="seed of the draws and the optimiser")
    p.add_argument("--space", default=None, metavar="FILE",
                   help="search space and objective (default: tune.yaml of the configuration)")
    engine = p.add_mutually_exclusive_group()
    engine.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="an existing Dask scheduler, e.g. tcp://10.0.0.2:8786")
    engine.add_argument("--in-process", action="store_true",
                        help="no Dask: numba's threads in this process")
    p.add_argument("--workers", type=int, default=None,
                   help="processes of the local Dask cluster (default: one per core)")
    p.add_argument("--connect-timeout", type=float, default=10.0,
                   help="how long to try to reach --scheduler, s")
    p.add_argument("--params-file", action="append", default=[], metavar="FILE",
                   help="a ROS parameters file merged over the configuration (repeatable)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a parameter (repeatable; the value is parsed as YAML)")
    p.add_argument("--config-dir", default=None, help="folder of the YAML files")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-figures", action="store_true", help="no PNG figures")
    return p


def _fail(message: str) -> int:
    print(f"tune: error: {message}", file=sys.stderr)
    return 2


def _checked(args) -> str | None:
    """The reason the numeric arguments are refused, or None."""
    if args.draws < 1 or args.trials < 1:
        return "--draws and --trials must be >= 1"
    for name in ("spread", "duration", "settle", "connect_timeout"):
        if not math.isfinite(getattr(args, name)):
            return f"--{name.replace('_', '-')} must be finite"
    if not 0.0 <= args.spread < 1.0:
        return f"--spread must be in [0, 1), got {args.spread!r}"
    if args.duration <= args.settle or args.settle < 0.0:
        return "--duration must exceed --settle, and --settle be >= 0 s"
    if args.workers is not None and args.workers < 1:
        return f"--workers must be >= 1, got {args.workers}"
    if args.connect_timeout <= 0.0:
        return "--connect-timeout must be > 0 s"
    for path in args.params_file:
        if not Path(path).is_file():
            return f"--params-file {path}: no such file"
    return None


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``tune``; returns the exit status (0 ok, 2 bad input, 130 interrupted)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code) if exc.code is not None else 2
    reason = _checked(args)
    if reason:
        return _fail(reason)
    try:
        overrides = cli.set_overrides(args.set, args.controller)
    except ValueError as exc:
        return _fail(str(exc))
    try:
        out = cli.output_folder(args.out)
    except ValueError as exc:
        return _fail(str(exc))

    from hipwalk_sim.core import tuning
    from hipwalk_sim.core.closed_loop import resolve_gait

    try:
        folder = config_dir(args.config_dir)
        base = load_config(folder, overrides, extra_files=args.params_file)
        resolve_gait(base, args.gait)
        controller = base.trajectory.controller
        space_path = Path(args.space) if args.space else folder / tuning.SPACE_FILE
        dimensions, objective = tuning.load_space(space_path, controller, folder)
    except (ConfigError, ValueError, OSError) as exc:
        return _fail(cli.first_line(exc))

    from hipwalk_sim.tools import draw_runners

    try:
        if args.in_process:
            runner = draw_runners.InProcessRunner()
        else:
            runner = draw_runners.DaskRunner(base, args.scheduler, args.workers,
                                             args.connect_timeout)
    except draw_runners.RunnerError as exc:
        return _fail(str(exc))
    cli.interrupt_on_stop_signals()
    try:
        result = run_tuning(base, folder, overrides, args, dimensions, objective, runner)
    except KeyboardInterrupt:
        print("tune: interrupted", file=sys.stderr)
        return 130
    finally:
        runner.close()
    for path in write_outputs(result, out, figures=not args.no_figures):
        print(f"wrote {path}")
    print(report_table(result))
    return 0


def run_tuning(base, folder, overrides: dict, args, dimensions, objective, runner) -> dict:
    """The trials, each on the same draws; then both gain sets on fresh draws."""
    import optuna
    from tqdm import tqdm

    from hipwalk_sim.core import tuning
    from hipwalk_sim.core.draws import plant_draws

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    draws = plant_draws(base, args.draws, args.spread, args.seed, args.knee_stops)
    options = dict(gait=args.gait, duration_s=args.duration, settle_s=args.settle,
                   seed=args.seed)
    start_values = tuning.current_values(base, dimensions)
    for d in dimensions:
        if not d.low <= start_values[d.key] <= d.high:
            print(f"tune: the configured {d.key} = {start_values[d.key]:g} lies outside the "
                  f"search space [{d.low:g}, {d.high:g}]: trial 0 takes it, no later one",
                  file=sys.stderr)
    study = optuna.create_study(direction="minimize",
                                sampler=optuna.samplers.TPESampler(seed=args.seed))
    study.enqueue_trial(start_values)
    bar = tqdm(total=args.trials * args.draws, unit="draw", disable=args.no_progress,
               file=sys.stderr, dynamic_ncols=True)
    trials = []
    started = time.perf_counter()
    for number in range(args.trials):
        trial = study.ask()
        with warnings.catch_warnings():  # optuna's out-of-space warning: the line above
            warnings.simplefilter("ignore")
            values = {d.key: trial.suggest_float(d.key, d.low, d.high, log=d.log)
                      for d in dimensions}
        try:
            cfg = load_config(folder, {**overrides, **values}, extra_files=args.params_file)
        except ConfigError as exc:  # a combination the schema's relations refuse
            study.tell(trial, state=optuna.trial.TrialState.FAIL)
            trials.append({"trial": number, **values, "objective": math.nan,
                           "refused": cli.first_line(exc)})
            bar.update(args.draws)
            continue
        score = tuning.robust_objective(runner.run(cfg, draws, options, bar.update), objective)
        study.tell(trial, score["objective"])
        trials.append({"trial": number, **values, **score})
        bar.set_postfix(trial=f"{number + 1}/{args.trials}", best=f"{study.best_value:.5g}")
    bar.close()
    wall_s = time.perf_counter() - started
    best_values = {key: float(value) for key, value in study.best_params.items()}
    tuned = load_config(folder, {**overrides, **best_values}, extra_files=args.params_file)
    fresh = plant_draws(base, args.draws, args.spread, args.seed + VALIDATION_SEED_OFFSET,
                   args.knee_stops)
    fresh_options = {**options, "seed": args.seed + VALIDATION_SEED_OFFSET}
    validation = {}
    for name, cfg in (("configured", base), ("tuned", tuned)):
        metrics = runner.run(cfg, fresh, fresh_options)
        validation[name] = {"score": tuning.robust_objective(metrics, objective),
                            "rms_rad": metrics["rms_error_rad"].tolist()}
    return {
        "gait": args.gait, "controller": base.trajectory.controller, "draws": args.draws,
        "trials": args.trials, "seed": args.seed, "spread": args.spread,
        "knee_stops": bool(args.knee_stops), "duration_s": args.duration,
        "settle_s": args.settle, "workers": runner.workers, "engine": type(runner).__name__,
        "wall_s": wall_s, "objective": dataclasses.asdict(objective),
        "space": [dataclasses.asdict(d) for d in dimensions],
        "configured": start_values, "tuned": best_values,
        "trial_table": trials, "tuning": {"configured": trials[0], "tuned": _best_row(trials)},
        "validation": validation,
    }


def _best_row(trials: list[dict]) -> dict:
    scored = [row for row in trials if math.isfinite(row["objective"])]
    return min(scored, key=lambda row: (row["objective"], row["trial"]))


_COLUMNS = (("objective", "objective (rad)"), ("median_rms_rad", "median RMS (rad)"),
            ("p90_rms_rad", "p90 RMS (rad)"), ("max_rms_rad", "max RMS (rad)"),
            ("saturated_share", "at torque limit"), ("valve_saturated_share", "at valve limit"),
            ("failures", "failed draws"))


def report_table(result: dict) -> str:
    """The before/after table (Markdown): on the tuning draws and on fresh ones."""
    lines = ["| draws | gains | " + " | ".join(title for _, title in _COLUMNS) + " |",
             "|---|---|" + "---|" * len(_COLUMNS)]
    rows = [("tuning", name, result["tuning"][name]) for name in ("configured", "tuned")]
    rows += [("fresh", name, result["validation"][name]["score"])
             for name in ("configured", "tuned")]
    for draws, name, score in rows:
        cells = []
        for key, _ in _COLUMNS:
            value = score[key]
            cells.append(f"{100 * value:.2f} %" if key.endswith("saturated_share")
                         else f"{value:.0f}" if key == "failures" else f"{value:.5f}")
        lines.append(f"| {draws} | {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_outputs(result: dict, out: Path, figures: bool = True) -> list[Path]:
    """tuned.yaml, report.md, trials.csv, tune.json and (``figures``) the two PNGs."""
    from hipwalk_sim.core import tuning

    written = []
    command = (f"tune --gait {result['gait']} --controller {result['controller']} --draws "
               f"{result['draws']} --trials {result['trials']} --seed {result['seed']}"
               + (" --knee-stops" if result["knee_stops"] else ""))
    best = result["tuning"]["tuned"]
    comment = (f"Gains of the {result['controller']} controller tuned for the {result['gait']} "
               f"gait by\n  {command}\nobjective {best['objective']:.5g} rad over "
               f"{result['draws']} plant draws (the configured gains: "
               f"{result['tuning']['configured']['objective']:.5g} rad). Use with\n"
               f"  offline_sim --gait {result['gait']} --params-file tuned.yaml\n"
               f"  bringup --params-file tuned.yaml")
    path = out / "tuned.yaml"
    path.write_text(tuning.params_file_text(result["tuned"], result["controller"], comment),
                    encoding="utf-8")
    written.append(path)
    keys = [d["key"] for d in result["space"]]
    lines = [f"# Gain tuning: {result['controller']} controller, {result['gait']} gait", "",
             f"`{command}`: {result['trials']} trials of {result['draws']} plant draws "
             f"(+-{100 * result['spread']:g} %{', knee stop drawn' if result['knee_stops'] else ''}"
             f"), {result['duration_s']:g} s each, on {result['workers']} worker(s) "
             f"({result['engine']}), {result['wall_s']:.0f} s.", "",
             report_table(result), "",
             "| parameter | configured | tuned |", "|---|---|---|"]
    lines += [f"| `{key}` | {result['configured'][key]:.6g} | {result['tuned'][key]:.6g} |"
              for key in keys]
    if figures:
        lines += ["", "![convergence](convergence.png)", "", "![robustness](robustness.png)"]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    written.append(path)
    path = out / "trials.csv"
    with path.open("w", newline="", encoding="utf-8") as stream:
        names = ["trial", *keys, "objective", "median_rms_rad", "p90_rms_rad", "max_rms_rad",
                 "saturated_share", "valve_saturated_share", "failures", "refused"]
        writer = csv.DictWriter(stream, fieldnames=names, restval="", extrasaction="ignore")
        writer.writeheader()
        writer.writerows(result["trial_table"])
    written.append(path)
    path = out / "tune.json"
    path.write_text(json.dumps(result, indent=1, default=float), encoding="utf-8")
    written.append(path)
    if figures:
        written += _figures(result, out)
    return written


def _figures(result: dict, out: Path) -> list[Path]:
    import matplotlib.pyplot as plt

    objective = np.array([row["objective"] for row in result["trial_table"]], dtype=float)
    best = np.fmin.accumulate(np.where(np.isfinite(objective), objective, np.inf))
    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.plot(np.arange(objective.size), objective, "o", ms=3, alpha=0.6, label="trial")
    ax.step(np.arange(best.size), best, where="post", color="k", label="best so far")
    ax.set(xlabel="trial (0: the configured gains)", ylabel="objective (rad)", yscale="log",
           title=f"{result['controller']}, {result['gait']}: {result['draws']} draws per trial")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    convergence = out / "convergence.png"
    fig.savefig(convergence, dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(4.5, 3.8))
    data = [np.asarray(result["validation"][name]["rms_rad"], dtype=float)
            for name in ("configured", "tuned")]
    ax.boxplot([d[np.isfinite(d)] for d in data], whis=(0, 100), tick_labels=["configured", "tuned"])
    for i, d in enumerate(data, start=1):
        ax.plot(i, np.nanpercentile(d, 90), "k_", ms=14)
    ax.set(yscale="log", ylabel="RMS theta1 error after settling (rad)",
           title=f"{result['draws']} fresh draws (whiskers: min-max, -: p90)")
    ax.grid(True, which="both", axis="y", alpha=0.3)
    fig.tight_layout()
    robustness = out / "robustness.png"
    fig.savefig(robustness, dpi=110)
    plt.close(fig)
    return [convergence, robustness]


if __name__ == "__main__":
    sys.exit(main())
