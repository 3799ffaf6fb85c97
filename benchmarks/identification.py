"""Regenerate the exciting trajectories of the identification notebook and report their condition numbers.

    python benchmarks/identification.py               # check the stored trajectories (seconds)
    python -m course_lib regenerate identification    # re-optimise and rewrite them (minutes)

The optimisation (course_lib.identification.optimize_excitation) takes minutes on a 2-core machine, longer
than a notebook may, so the notebook loads its result from the package data (identification/);
tests/test_identification.py checks the stored trajectories (condition number, joint ranges and speeds)
on every run.
"""
import argparse

import numpy as np

from course_lib import load_robot
from course_lib import identification as I
from course_lib.resources import data_path

DATA = data_path("identification")
SETTINGS = I.EXCITATION_SETTINGS


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.parse_args()
    for name in ("irb140", "puma600"):
        robot = load_robot(name)
        base = I.base_parameters(robot)
        path = DATA / f"{name}_excitation.toml"
        t = np.arange(1000) / (1000 * SETTINGS["f"])
        traj = I.FourierTrajectory.from_toml(path)
        q, qd, _ = traj(t)
        lo, hi, vmax = I.joint_bounds(robot)
        rng = np.random.default_rng(1)
        conds = []
        for _ in range(20):
            a, b = rng.uniform(-1, 1, (2, robot.n, SETTINGS["harmonics"])) * 0.5 * vmax[:, None] / SETTINGS["harmonics"]
            conds.append(I.condition_number(robot, base, I.FourierTrajectory(0.5 * (lo + hi), a, b, SETTINGS["f"]), t))
        print(f"{name}: {base.count} base parameters; stored trajectory: condition number "
              f"{I.condition_number(robot, base, traj, t):.1f} (scaled columns "
              f"{I.condition_number(robot, base, traj, t, scaled=True):.1f}); 20 random trajectories: median "
              f"{np.median(conds):.0f}, best {np.min(conds):.0f}; max |qd|/qd_max {np.max(np.abs(qd) / vmax):.2f}; "
              f"within q_limits: {bool(np.all((q >= lo) & (q <= hi)))}")


if __name__ == "__main__":
    main()
