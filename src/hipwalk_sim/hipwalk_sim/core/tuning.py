"""Gain tuning's core: the search space, the robust objective, the tuned parameters file.

No optimiser and no engine here: :mod:`hipwalk_sim.tools.tune` asks an
optimiser for candidates and runs their draws on a runner of
:mod:`hipwalk_sim.tools.draw_runners`; this module says what a candidate
may be (:func:`load_space`, checked against the parameter schema), what it
costs (:func:`robust_objective`, from the metrics of
:func:`hipwalk_sim.core.draws.run_draws`) and how the winner is written
(:func:`params_file_text`, a ROS parameters file that ``bringup
--params-file`` and ``offline_sim --params-file`` take).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from hipwalk_control.core.config import load_config
from hipwalk_control.core.params import CONTROLLERS, TUNE_SPACE_FILE, Config, ConfigError

#: The search space file in the configuration folder.
SPACE_FILE = TUNE_SPACE_FILE


@dataclass(frozen=True)
class Dimension:
    """One searched parameter: a dotted configuration key and its interval (SI units)."""

    key: str
    low: float
    high: float
    log: bool = False


@dataclass(frozen=True)
class Objective:
    """How a candidate's draws are judged (tune.yaml, ``objective``).

    ``rms_percentile``: the percentile of the per-draw RMS theta1 error (rad)
    that is minimised; ``failure_rms_rad``: the RMS a failed draw counts as;
    the mean share of samples at the torque limit beyond
    ``saturation_allowed_share`` costs ``saturation_penalty_rad`` per unit, and
    the mean share at the valve's stroke limit beyond
    ``valve_saturation_allowed_share`` ``valve_saturation_penalty_rad``. No
    defaults: config/tune.yaml is their one home.
    """

    rms_percentile: float
    failure_rms_rad: float
    saturation_allowed_share: float
    saturation_penalty_rad: float
    valve_saturation_allowed_share: float
    valve_saturation_penalty_rad: float


def _fail(where: str, message: str) -> ConfigError:
    return ConfigError(f"{where}: {message}")


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(where, f"must be a finite number, got {value!r}")
    return float(value)


def load_space(path: str | Path, controller: str, config_dir: str | Path
               ) -> tuple[tuple[Dimension, ...], Objective]:
    """The search space of ``controller`` and the objective, from a tune.yaml-shaped file.

    Parameters
    ----------
    path : str or Path
        The file (default: :data:`SPACE_FILE` of the configuration folder).
    controller : str
        ``paper`` or ``hybrid``: which list of ``space`` is searched.
    config_dir : str or Path
        The configuration folder: each interval's ends must load there
        (the schema's ranges and relations).

    Raises
    ------
    ConfigError
        One line naming the file and the entry.
    """
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise _fail(str(path), f"cannot read: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise _fail(str(path), f"not YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(document, dict) or set(document) - {"objective", "space"}:
        raise _fail(str(path), "must hold 'objective' and 'space' only")
    objective = _objective(str(path), document.get("objective") or {})
    spaces = document.get("space")
    if controller not in CONTROLLERS:
        raise _fail(str(path), f"unknown controller {controller!r} (one of {', '.join(CONTROLLERS)})")
    if not isinstance(spaces, dict) or not isinstance(spaces.get(controller), dict) \
            or not spaces[controller]:
        raise _fail(str(path), f"space.{controller} must map parameters to intervals")
    dimensions = []
    for key, entry in spaces[controller].items():
        where = f"{path} space.{controller}.{key}"
        if not isinstance(entry, dict) or set(entry) - {"low", "high", "log"} \
                or not {"low", "high"} <= set(entry):
            raise _fail(where, "must be {low: L, high: H[, log: true]}")
        low, high = _number(where + ".low", entry["low"]), _number(where + ".high", entry["high"])
        log = entry.get("log", False)
        if not isinstance(log, bool):
            raise _fail(where + ".log", f"must be true or false, got {log!r}")
        if not low < high:
            raise _fail(where, f"low must be below high, got [{low:g}, {high:g}]")
        if log and low <= 0.0:
            raise _fail(where, f"a log scale needs low > 0, got {low:g}")
        for end in (low, high):
            try:
                base = load_config(config_dir, {key: end})
            except ConfigError as exc:
                raise _fail(where, str(exc).splitlines()[0]) from None
            if not isinstance(_value(base, key), float):
                raise _fail(where, "is not a real-valued parameter")
        dimensions.append(Dimension(str(key), low, high, log))
    return tuple(dimensions), objective


def _objective(where: str, entry: Any) -> Objective:
    if not isinstance(entry, dict) or set(entry) != set(Objective.__dataclass_fields__):
        raise _fail(where, f"objective needs exactly {', '.join(Objective.__dataclass_fields__)}")
    values = {name: _number(f"{where} objective.{name}", value) for name, value in entry.items()}
    objective = Objective(**values)
    if not 0.0 < objective.rms_percentile <= 100.0:
        raise _fail(where, "objective.rms_percentile must be in (0, 100]")
    if objective.failure_rms_rad <= 0.0 or objective.saturation_penalty_rad < 0.0 \
            or objective.valve_saturation_penalty_rad < 0.0 \
            or not 0.0 <= objective.saturation_allowed_share <= 1.0 \
            or not 0.0 <= objective.valve_saturation_allowed_share <= 1.0:
        raise _fail(where, "objective: failure_rms_rad > 0, the penalties >= 0, "
                    "the allowed shares in [0, 1]")
    return objective


def _value(cfg: Config, key: str) -> Any:
    section, _, name = key.partition(".")
    return getattr(getattr(cfg, section), name)


def current_values(cfg: Config, dimensions: tuple[Dimension, ...]) -> dict[str, float]:
    """The values ``cfg`` holds for the searched keys (the starting point), SI units."""
    return {d.key: float(_value(cfg, d.key)) for d in dimensions}


def robust_objective(metrics: Mapping[str, np.ndarray], objective: Objective) -> dict[str, float]:
    """The objective of one candidate from its per-draw metrics, and what it is made of.

    Parameters
    ----------
    metrics : mapping of str -> ndarray, shape (N,)
        :func:`hipwalk_sim.core.draws.run_draws`' result.
    objective : Objective

    Returns
    -------
    dict of str -> float
        ``objective`` (rad), ``median_rms_rad``, ``p90_rms_rad``, ``max_rms_rad``,
        ``percentile_rms_rad`` (the objective's percentile), ``saturated_share``
        and ``valve_saturated_share`` (means over draws; a failed draw counts as
        saturated throughout), ``failures`` (count).
    """
    rms = np.asarray(metrics["rms_error_rad"], dtype=float)
    failed = (np.asarray(metrics["failed"]) != 0.0) | ~np.isfinite(rms)
    judged = np.where(failed, objective.failure_rms_rad, rms)
    saturated = np.where(failed, 1.0, np.asarray(metrics["torque_saturated_share"], dtype=float))
    share = float(np.mean(saturated))
    valve = np.where(failed, 1.0, np.asarray(metrics["valve_saturated_share"], dtype=float))
    valve_share = float(np.mean(valve))
    at_percentile = float(np.percentile(judged, objective.rms_percentile))
    excess = max(0.0, share - objective.saturation_allowed_share)
    valve_excess = max(0.0, valve_share - objective.valve_saturation_allowed_share)
    return {
        "objective": (at_percentile + objective.saturation_penalty_rad * excess
                      + objective.valve_saturation_penalty_rad * valve_excess),
        "percentile_rms_rad": at_percentile,
        "median_rms_rad": float(np.median(judged)),
        "p90_rms_rad": float(np.percentile(judged, 90.0)),
        "max_rms_rad": float(np.max(judged)),
        "saturated_share": share,
        "valve_saturated_share": valve_share,
        "failures": float(np.count_nonzero(failed)),
    }


def params_file_text(values: Mapping[str, float], controller: str, comment: str) -> str:
    """A ROS parameters file (``/**: ros__parameters:``) setting ``values`` and the controller.

    Parameters
    ----------
    values : mapping of str -> float
        Dotted keys (``trajectory.lambda_per_s``) to their values, SI units.
    controller : str
        Written as ``trajectory.controller``: the gains are that law's.
    comment : str
        Lines put on top, each prefixed with ``# ``.
    """
    sections: dict[str, dict[str, Any]] = {"trajectory": {"controller": controller}}
    for key, value in values.items():
        section, _, name = key.partition(".")
        sections.setdefault(section, {})[name] = float(value)
    body = yaml.safe_dump({"/**": {"ros__parameters": sections}}, sort_keys=False)
    header = "".join(f"# {line}\n" if line else "#\n" for line in comment.splitlines())
    return header + body
