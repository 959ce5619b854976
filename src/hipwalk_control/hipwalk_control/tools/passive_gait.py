"""``passive_gait``: print the compass-gait limit cycle of gaits.yaml's passive gait.

The solver is :mod:`hipwalk_control.core.passive_gait`; this is its command
line (one-line errors, exit code 2).
"""
from __future__ import annotations

import math
import sys

from hipwalk_control.core import cli
from hipwalk_control.core.param_schema import check_values, load_schema
from hipwalk_control.core.params import (CONFIG_FILES, ConfigError, PassiveGaitParams, RobotParams,
                                         apply_override, build_section, load_sections)
from hipwalk_control.core.passive_gait import compute_passive_reference
from hipwalk_control.ros.config_location import config_dir

def main(argv: list[str] | None = None) -> int:
    """Print the limit cycle of gaits.yaml's passive gait.

    Run as ``passive_gait [--slope RAD] [--config-dir DIR]``.
    """
    parser = cli.ArgumentParser(prog="passive_gait", description=main.__doc__)
    parser.add_argument("--slope", type=float, default=None, help="slope (rad), default gaits.yaml")
    parser.add_argument("--config-dir", default=None,
                        help="configuration folder (default $HIPWALK_CONFIG_DIR, else the "
                             "installed share/hipwalk_bringup/config)")
    args = parser.parse_args(argv)
    try:
        # Only the two sections needed, checked (hipwalk_control.core.config sits above this).
        directory = config_dir(args.config_dir)
        schema = load_schema(directory)
        sections = load_sections([directory / name for name in CONFIG_FILES])
        if args.slope is not None:
            apply_override(sections, "gaits.passive.slope_rad", args.slope)
        robot = build_section(RobotParams, sections["robot"], "robot",
                              lambda values: check_values(schema["robot"], values, "RobotParams"))
        passive = build_section(
            PassiveGaitParams, sections["gaits"]["passive"], "gaits.passive",
            lambda values: check_values(schema["gaits.passive"], values, "PassiveGaitParams"))
        ref = compute_passive_reference(robot, passive)
    except (ConfigError, KeyError) as exc:
        print(f"passive_gait: {exc}", file=sys.stderr)
        return 2
    moduli = [math.hypot(*e) for e in ref.eigenvalues]
    print(f"compass gait, slope {passive.slope_rad} rad, hip mass {passive.hip_mass_kg} kg")
    print("fixed point (qs rad, qs' rad/s, qw' rad/s):",
          ", ".join(f"{v:.6g}" for v in ref.fixed_point))
    print("eigenvalues:", ", ".join(f"{re:.4g}{im:+.4g}j" for re, im in ref.eigenvalues),
          "| moduli:", ", ".join(f"{v:.4g}" for v in moduli),
          "(stable)" if max(moduli) < 1 else "(unstable)")
    print(f"step {ref.step_time_s:.4f} s, stride {ref.stride_time_s:.4f} s "
          f"(omega {ref.gait.omega_radps:.4f} rad/s), step length {ref.step_length_m:.4f} m")
    print(f"heel-strike loss {ref.kinetic_loss_j:.6g} J, gravity work per step "
          f"{ref.gravity_work_j:.6g} J")
    print(f"reference: amplitude {ref.gait.amplitude_rad:.4f} rad, {passive.harmonics} harmonics, "
          f"fit RMS {ref.fit_rms_rad:.2e} rad")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
