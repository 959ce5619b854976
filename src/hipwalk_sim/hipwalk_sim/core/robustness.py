"""Robustness study: the tracking error over many plant-parameter draws, per gait and controller.

The paper tests its controllers once with the model off by 10-20 %
(eqs 26-28). Here the *plant* is drawn instead: N uniform draws of the masses,
inertias, piston friction (viscous and Coulomb) and supply pressure, each
nominal x U(1 - spread, 1 + spread) (:func:`hipwalk_sim.core.draws.draw_parameters`),
while the controllers keep the nominal parameters (and the model error of
gains.yaml). Every gait x controller combination runs the *same* draws and
the same sensor noise (common random numbers), in the vectorised mode
(:func:`hipwalk_sim.core.draws.run_draws`), so their differences are the
controllers', not the luck of the draw. With ``knee_stops`` the plant's knee
stop is drawn too (:func:`hipwalk_sim.core.draws.draw_knee_stops`: its angle
+-0.02 rad off the calibrated one, stiffness and damping +-50 %, no stop in
a fifth of the draws), while the controllers are told the calibrated stop:
a contact model that is only right at its calibration shows here. The table
then also gives each controller's median and p90 against the first
controller's (``paper``).

Output (:func:`write_study`): ``robustness.png`` (the distribution of the
RMS theta1 error after settling, per gait and controller, log scale),
``robustness.md`` (the table of :func:`markdown_table`) and
``robustness.json`` (the summary, the options, and every draw's RMS error).
Statistics over the draws that completed: median, 90th percentile and max
of the RMS error; ``failures`` counts the draws whose run stopped early
(piston out of its stroke, pressure collapse or a non-finite state; see
closed_loop). ``nominal`` is the single run at the nominal parameters.

Run it with ``offline_sim --study --draws 1000 --out DIR`` (about a minute
on two cores for 1000 draws x 3 gaits x 2 controllers x 10 s), with
``--knee-stops`` for the knee-stop draws.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from hipwalk_control.core.params import CONTROLLERS, Config, replace
from hipwalk_sim.core import closed_loop as cl
from hipwalk_sim.core import draws as dr

#: Statistics of the table, in order.
STAT_NAMES = ("nominal", "median", "p90", "max", "failures")


def _summary(rms: np.ndarray, failed: np.ndarray, nominal: float) -> dict:
    ok = np.isfinite(rms) & (failed == 0.0)
    values = rms[ok]
    return {
        "nominal": float(nominal),
        "median": float(np.median(values)) if values.size else math.nan,
        "p90": float(np.percentile(values, 90)) if values.size else math.nan,
        "max": float(np.max(values)) if values.size else math.nan,
        "failures": int(np.count_nonzero(~ok)),
        "draws": int(rms.size),
    }


def run_study(cfg: Config, n_draws: int, spread: float = 0.2,
              gaits: Sequence[str] = ("stroll", "average", "brisk"),
              controllers: Sequence[str] = CONTROLLERS, duration_s: float = 10.0,
              settle_s: float = 2.0, seed: int | None = None, knee_stops: bool = False,
              progress: Callable[[str], None] | None = None) -> dict:
    """RMS tracking error over ``n_draws`` plant draws for every gait and controller.

    Parameters
    ----------
    cfg : Config
        Nominal configuration (the controllers' parameters and the draws' centre).
    n_draws : int
        Number of draws (>= 1), shared by every combination.
    spread : float
        Relative half-width of the uniform draws (0.2: +-20 %).
    gaits, controllers : sequences of str
        Gait names of gaits.yaml and trajectory controllers (``paper``, ``hybrid``).
    duration_s, settle_s : float
        Simulated time and settling time excluded from the metrics (s).
    seed : int, optional
        Seed of the draws and of the sensor noise (default ``sim.seed``).
    knee_stops : bool
        Draw the plant's knee stop too (:func:`hipwalk_sim.core.draws.draw_knee_stops`).
    progress : callable, optional
        Called with one line of text per finished combination.

    Returns
    -------
    dict
        ``options``, ``parameters`` (the draws, SI units), ``rms`` (gait ->
        controller -> array of the RMS errors, rad) and ``summary`` (gait ->
        controller -> :data:`STAT_NAMES` and ``draws``).
    """
    for name in controllers:
        if name not in CONTROLLERS:
            raise ValueError(f"unknown controller {name!r}, expected some of {', '.join(CONTROLLERS)}")
    if not gaits or not controllers:
        raise ValueError("the study needs at least one gait and one controller")
    draws = dr.plant_draws(cfg, n_draws, spread, seed, knee_stops)
    rms: dict = {}
    summary: dict = {}
    for gait in gaits:
        rms[gait], summary[gait] = {}, {}
        for controller in controllers:
            c_cfg = replace(cfg, trajectory=replace(cfg.trajectory, controller=controller))
            start = time.perf_counter()
            metrics = dr.run_draws(c_cfg, draws, gait, duration_s=duration_s, settle_s=settle_s,
                                   seed=seed)
            nominal = cl.run_closed_loop(c_cfg, gait, duration_s=duration_s, settle_s=settle_s,
                                         seed=seed).metrics["rms_error_rad"]
            values = metrics["rms_error_rad"]
            rms[gait][controller] = values
            summary[gait][controller] = _summary(values, metrics["failed"], nominal)
            if progress is not None:
                s = summary[gait][controller]
                progress(f"{gait} / {controller}: median {s['median']:.4g} rad, p90 "
                         f"{s['p90']:.4g}, max {s['max']:.4g}, {s['failures']} failed "
                         f"({time.perf_counter() - start:.1f} s)")
    options = {"draws": int(n_draws), "spread": float(spread), "duration_s": float(duration_s),
               "settle_s": float(settle_s), "seed": cfg.sim.seed if seed is None else int(seed),
               "gaits": list(gaits), "controllers": list(controllers),
               "drawn": list(cl.DRAW_FIELDS), "knee_stops": bool(knee_stops)}
    return {"options": options, "parameters": draws, "rms": rms, "summary": summary}


def markdown_table(study: dict) -> str:
    """The summary as a Markdown table (RMS theta1 error after settling, rad).

    With the knee-stop draws, two more columns: median and p90 against the
    first controller's.
    """
    o = study["options"]
    knee = o.get("knee_stops", False)
    stops = f"; the knee stop drawn too: {dr.knee_stop_draws_text()}" if knee else ""
    lines = [f"RMS theta1 error after {o['settle_s']:g} s (rad), {o['draws']} plant draws "
             f"(+-{100 * o['spread']:g} % uniform: {', '.join(o['drawn'])}{stops}), "
             f"{o['duration_s']:g} s each, seed {o['seed']}:", "",
             "| gait | controller | nominal | median | p90 | max | failures |"
             + (" median / first | p90 / first |" if knee else ""),
             "|---|---|---|---|---|---|---|" + ("---|---|" if knee else "")]
    for gait, per_controller in study["summary"].items():
        first = next(iter(per_controller.values()))
        for controller, s in per_controller.items():
            cells = [f"{s[k]:.4f}" if math.isfinite(s[k]) else "n/a"
                     for k in ("nominal", "median", "p90", "max")]
            line = f"| {gait} | {controller} | " + " | ".join(cells) + \
                f" | {s['failures']} / {s['draws']} |"
            if knee:
                line += "".join(f" {s[k] / first[k]:.3f} |" for k in ("median", "p90"))
            lines.append(line)
    return "\n".join(lines)


def write_figure(study: dict, path: Path) -> Path:
    """Box plot of the RMS error per gait and controller (log scale), as PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gaits = list(study["rms"])
    controllers = study["options"]["controllers"]
    fig, ax = plt.subplots(figsize=(1.6 + 1.9 * len(gaits), 3.8))
    width = 0.8 / len(controllers)
    for j, controller in enumerate(controllers):
        data, positions = [], []
        for i, gait in enumerate(gaits):
            v = study["rms"][gait][controller]
            data.append(v[np.isfinite(v)])
            positions.append(i + (j - (len(controllers) - 1) / 2) * width)
        parts = ax.boxplot(data, positions=positions, widths=0.9 * width, whis=(0, 100),
                           patch_artist=True, manage_ticks=False,
                           medianprops={"color": "k", "lw": 1.5})
        for box in parts["boxes"]:
            box.set_facecolor(f"C{j}")
            box.set_alpha(0.6)
        for k, values in enumerate(data):
            ax.plot(positions[k], np.percentile(values, 90) if values.size else np.nan, "k_",
                    ms=12)
        ax.plot([], [], "s", color=f"C{j}", alpha=0.6, label=controller)
    ax.plot([], [], "k_", ms=12, label="90th percentile")
    ax.set_xticks(range(len(gaits)), gaits)
    ax.set_yscale("log")
    o = study["options"]
    ax.set(ylabel="RMS theta1 error after settling (rad)",
           title=f"{o['draws']} plant draws, +-{100 * o['spread']:g} % (whiskers: min-max)")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_study(study: dict, out: str | Path, figure: bool = True) -> list[Path]:
    """Write robustness.md, robustness.json and (``figure``) robustness.png into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    md = out / "robustness.md"
    md.write_text(markdown_table(study) + "\n")
    paths.append(md)

    def clean(value):
        return None if isinstance(value, float) and not math.isfinite(value) else value

    record = {
        "options": study["options"],
        "summary": {g: {c: {k: clean(v) for k, v in s.items()} for c, s in per.items()}
                    for g, per in study["summary"].items()},
        "rms_error_rad": {g: {c: [clean(float(x)) for x in v] for c, v in per.items()}
                          for g, per in study["rms"].items()},
        "parameters": {k: [float(x) for x in v] for k, v in study["parameters"].items()},
    }
    js = out / "robustness.json"
    js.write_text(json.dumps(record, indent=1))
    paths.append(js)
    if figure:
        paths.append(write_figure(study, out / "robustness.png"))
    return paths
