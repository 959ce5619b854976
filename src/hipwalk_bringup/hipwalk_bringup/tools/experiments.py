"""experiments: the paper's three gaits in the simulator, a bag of each, one report.

    experiments                                # what `make demo` runs
    experiments --out /tmp/x --duration 5 --gaits average brisk
    experiments --legs 2 --timing realtime

For each gait, ``bringup --gait G --duration D --record OUT/bags`` (which
prints that gait's tracking metrics), then ``report`` of all the bags into
OUT: per gait the paper's figures (``<gait>_tracking.png``, ``_torque``,
``_s``, ``_force``), side by side ``compare_tracking.png``,
``compare_force.png``, ``compare_metrics.png``, and one table
(``metrics.md``, ``metrics.json``), printed at the end, with the robustness
study over ``--robustness`` plant draws (``robustness.png``, ``.md``). The finding of the
paper is visible in ``compare_tracking.png``: stroll and average follow
theta1d closely, brisk loses it where the knee hits its stop.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import math
import sys
from pathlib import Path

from hipwalk_bringup.ros import bag_names
from hipwalk_control.core import cli

GAITS = ("stroll", "average", "brisk")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = cli.ArgumentParser(prog="experiments", description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="output folder (default out/experiments/<date>)")
    parser.add_argument("--gaits", nargs="+", choices=("stroll", "average", "brisk", "custom"),
                        default=list(GAITS), help="gaits to run, in order (default: the paper's three)")
    parser.add_argument("--duration", type=float, default=10.0,
                        help="simulated seconds per gait (default 10)")
    parser.add_argument("--legs", type=int, choices=(1, 2), default=1, help="legs (default 1)")
    parser.add_argument("--timing", choices=("lockstep", "realtime"), default="lockstep",
                        help="sim timing mode (default lockstep: results independent of load)")
    parser.add_argument("--settle", type=float, default=2.0,
                        help="metrics ignore the first SETTLE s (default 2)")
    parser.add_argument("--params-file", action="append", default=[],
                        help="ROS parameter file forwarded to bringup (repeatable)")
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NAME:=VALUE",
                        help="parameter forwarded to bringup (repeatable)")
    parser.add_argument("--robustness", type=int, default=1000, metavar="N",
                        help="the report's robustness study: N plant draws, offline "
                             "(default 1000, about a minute; 0: none)")
    options = parser.parse_args(argv)
    if options.robustness < 0:
        parser.error("--robustness must be >= 0")
    if not (math.isfinite(options.duration) and options.duration > 0.0):
        parser.error("--duration must be > 0")
    if len(set(options.gaits)) != len(options.gaits):
        parser.error("--gaits: each gait once")
    return options


def main(argv: list[str] | None = None) -> int:
    options = parse_args(sys.argv[1:] if argv is None else argv)
    from hipwalk_bringup.ros.children import start_process
    from hipwalk_control.ros.install_paths import executable
    from hipwalk_bringup.tools.report import metrics_table, run_robustness, write_report
    from hipwalk_bringup.tools.report_runs import load_run

    started = _dt.datetime.now()
    out = Path(options.out or Path("out") / "experiments" / f"{started:%Y-%m-%d_%H-%M-%S}")
    bags = {gait: out / "bags" / bag_names.bag_name(gait, options.legs, started) for gait in options.gaits}
    try:
        for path in bags.values():
            bag_names.check_target(path)  # every target refused now, not after two runs
        bringup = str(executable("hipwalk_bringup", "bringup"))
    except (bag_names.TargetError, FileNotFoundError) as exc:
        print(f"experiments: {exc}", file=sys.stderr)
        return 2
    done: list[str] = []
    code = 0
    for i, gait in enumerate(options.gaits):
        path = bags[gait]
        print(f"experiments: {gait} walk ({i + 1}/{len(options.gaits)}): {options.duration:g} s "
              f"simulated, {options.timing}, {options.legs} leg(s) -> {path}", flush=True)
        command = [bringup, "--gait", gait, "--duration", str(options.duration), "--legs",
                   str(options.legs), "--timing", options.timing, "--settle", str(options.settle),
                   "--quiet", "--record", str(path.parent), "--bag-name", path.name]
        for item in options.params_file:
            command += ["--params-file", item]
        for item in options.param:
            command += ["-p", item]
        child = start_process(command)  # killed with experiments, bringup stops its graph
        try:
            status = child.wait()
        except KeyboardInterrupt:
            # The terminal's Ctrl-C reached bringup too: it stops its graph and closes the bag.
            status = child.wait()
            print("experiments: interrupted", flush=True)
            code = 130
        if status != 0 and code == 0:
            print(f"experiments: bringup for the {gait} walk exited with code {status}",
                  file=sys.stderr, flush=True)
            code = 1
        if (path / "metadata.yaml").is_file():
            done.append(gait)
        if code != 0:
            break
    if not done:
        return code or 1
    runs = [load_run(bags[gait], gait, options.settle) for gait in done]
    study = None
    if options.robustness and code == 0:
        print(f"experiments: robustness study, {options.robustness} plant draws x 2 "
              f"controllers x 3 gaits, {options.duration:g} s each (offline)", flush=True)
        study = run_robustness(runs, options.robustness, options.settle, options.duration)
    written = write_report(runs, out, study=study)
    print(f"\nexperiments: {len(done)} gait(s); report, figures and bags in {out} "
          f"({len(written)} files)", flush=True)
    print(metrics_table(runs), flush=True)
    if study is not None:
        from hipwalk_sim.core.robustness import markdown_table

        print(markdown_table(study), flush=True)
    print(f"experiments: see {out / 'compare_tracking.png'} (tracking side by side) and "
          f"{out / 'metrics.md'}", flush=True)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
