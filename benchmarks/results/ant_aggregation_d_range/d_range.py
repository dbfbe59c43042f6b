"""Eq. 5's D over the start configurations of the five-ant cross (seed 004, issue 23).

For each start pose (``antbullet``: AntBullet's reset; ``rest``: the standing pose of the runs
before issue 23) and cross spacing s, ``--samples`` joint-noise draws U(-0.1, 0.1) rad on every
hinge (the task's reset), and for each:

- ``reset``: the ants' positions at the reset (the mean of each ant's bodies' centres of
  mass, the task's ``ant_xy``, from C MuJoCo's kinematics);
- ``settled``: the same after ``--settle`` control steps (4 physics steps each) of zero
  motor commands, the ants dropped and standing (C MuJoCo, the task's solver options).

D_i = exp(-100 mean_j |1.5 - d_ij|) per ant (the task's ``pair_deviation``), and the swarm's
mean over the ants: what eq. 6 adds per step (``D_per_step``), times 1000 the most an episode
that keeps this formation can collect (``D_episode_if_held``). One JSON line per
(pose, spacing, phase), with the machine and the command::

    python benchmarks/results/ant_aggregation_d_range/d_range.py \
        --out benchmarks/results/ant_aggregation_d_range/d_range_cpu.jsonl
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys

import mujoco
import numpy as np

from evojax_swarm.physics.mjx import ants as ants_lib
from evojax_swarm.physics.mjx import stepping

SPACINGS = (1.45, 1.48, 1.5, 1.52, 1.55, 1.6, 1.76, 1.8, 1.9, 2.0, 2.25, 2.5, 3.0)


def deviation(xy: np.ndarray, target: float = 1.5) -> np.ndarray:
    """f64[n, 2] -> f64[n]: mean over the mates of |target - d_ij| (eq. 5's exponent, /100)."""
    n = len(xy)
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    off = ~np.eye(n, dtype=bool)
    return np.sum(np.where(off, np.abs(target - d), 0.0), axis=1) / (n - 1)


def positions(data: mujoco.MjData, bodies: np.ndarray) -> np.ndarray:
    """f64[n, 2]: the mean of each ant's bodies' centres of mass (the task's ``ant_xy``)."""
    return data.xipos[bodies][..., :2].mean(axis=1)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--spacings", type=float, nargs="+", default=SPACINGS)
    p.add_argument("--samples", type=int, default=50)
    p.add_argument("--settle", type=int, default=60, help="control steps of zero commands before 'settled'")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    out = open(args.out, "a") if args.out else None
    machine = f"{platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores".replace(" ,", ",")
    command = "python " + " ".join([os.path.relpath(__file__)] + sys.argv[1:])
    for pose in ("antbullet", "rest"):
        for s in args.spacings:
            # the task's model and solver options; spacings below the task's check are measured too
            sw = ants_lib.build(s, ants_lib.ANTBULLET_DT / 4)
            model = stepping.configure(sw.model, ants_lib.SOLVER)
            rng = np.random.default_rng(args.seed)
            base = ants_lib.start_qpos(sw, pose)
            dev = {"reset": [], "settled": []}
            for _ in range(args.samples):
                data = mujoco.MjData(model)
                data.qpos[:] = base
                data.qpos[sw.hinge_qpos.reshape(-1)] += rng.uniform(-0.1, 0.1, sw.hinge_qpos.size)
                mujoco.mj_kinematics(model, data)
                dev["reset"].append(deviation(positions(data, sw.ant_bodies)))
                mujoco.mj_step(model, data, nstep=4 * args.settle)
                mujoco.mj_kinematics(model, data)
                dev["settled"].append(deviation(positions(data, sw.ant_bodies)))
            for phase, rows in dev.items():
                dv = np.asarray(rows)  # [samples, n]
                d = np.exp(-100.0 * dv)
                swarm = d.mean(axis=1)
                line = {"bench": "ant_aggregation_d_range", "machine": machine, "command": command,
                        "mujoco": mujoco.__version__, "pose": pose, "spacing": s, "phase": phase,
                        "settle_control_steps": args.settle if phase == "settled" else 0, "samples": args.samples,
                        "legs_overlap_at_start": bool(s < ants_lib.min_spacing(pose)),
                        "deviation_centre_m": [round(float(dv[:, 0].min()), 4), round(float(dv[:, 0].max()), 4)],
                        "deviation_outer_min_m": round(float(dv[:, 1:].min()), 4),
                        "D_centre": [float(f"{d[:, 0].min():.3g}"), float(f"{d[:, 0].max():.3g}")],
                        "D_outer_max": float(f"{d[:, 1:].max():.3g}"),
                        "D_per_step": [float(f"{swarm.min():.3g}"), float(f"{swarm.mean():.3g}"),
                                       float(f"{swarm.max():.3g}")],
                        "D_episode_if_held": float(f"{1000 * swarm.mean():.3g}")}  # fmt: skip
                text = json.dumps(line)
                print(text, flush=True)
                if out is not None:
                    out.write(text + "\n")
    if out is not None:
        out.close()


if __name__ == "__main__":
    main()
