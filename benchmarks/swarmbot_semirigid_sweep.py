"""Sweep of the semi-rigid links' pivot range: "line 4, semi-rigid" (Table IV) per range.

    python benchmarks/swarmbot_semirigid_sweep.py --ranges 5 10 15 20 30 45 90 180 --trials 20

The best controller (``benchmarks/results/swarmbot/best_controller.npy``), the generalization
condition "line 4, semi-rigid" of :mod:`evojax_swarm.experiments.swarmbot` (turret
rotational limit and front inversion, 20 trials of 250 cycles = 25 s, the same trial
keys as ``generalize``), with ``pivot_range`` set to each value (180: the free pivot,
the model of the first reproduction). Writes ``semirigid_sweep.jsonl`` (one line per
range) and ``semirigid_sweep.png`` into ``--out`` (default: that folder).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from evojax_swarm.experiments import common, swarmbot  # noqa: E402

HERE = ROOT / "benchmarks" / "results" / "swarmbot"
CONDITION = "line 4, semi-rigid"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ranges", type=float, nargs="*", default=[5, 10, 15, 20, 30, 45, 90, 180])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--out", default=str(HERE))
    args = ap.parse_args(argv)
    out = Path(args.out)
    theta = np.load(HERE / "best_controller.npy")
    base = swarmbot.load("coordinated_motion").task
    command = "python benchmarks/swarmbot_semirigid_sweep.py " + " ".join(sys.argv[1:])
    records, examples = [], {}
    for pivot in args.ranges:
        task = dataclasses.replace(base, n_steps=250, **{**swarmbot.CONDITIONS[CONDITION], "pivot_range": pivot})
        t = time.perf_counter()
        fitness, comps, traj = swarmbot.record_trials(task, theta, args.trials)
        wall = time.perf_counter() - t
        trials = swarmbot.trial_measures(task, fitness, comps, traj)
        d = np.array([r["distance_cm"] for r in trials])
        conv = np.array([r["convergence_s"] for r in trials])
        ok = conv[np.isfinite(conv)]
        rec = {
            "condition": CONDITION,
            "pivot_range_deg": pivot,
            "model": "free pivot (connect equalities + turret contacts)" if pivot >= 180 else "limited hinge tree",
            "n_trials": args.trials,
            "seconds": 250 * task.control_dt,
            "avg_cm": float(d.mean()),
            "std_cm": float(d.std(ddof=1)),
            "se_cm": float(d.std(ddof=1) / math.sqrt(len(d))),
            "ratio": float(d.mean() / (task.max_distance * 100.0)),
            "rot_eq": int(sum(r["rotational_equilibrium"] for r in trials)),
            "not_converged": int(np.sum(~np.isfinite(conv))),
            "convergence_s": float(ok.mean()) if ok.size else float("nan"),
            "distances_cm": [round(float(x), 2) for x in d],
            "wall_s": wall,
            "device": common.device_label(),
            "command": command,
        }
        records.append(rec)
        examples[pivot] = (traj["turret_xy"][0], traj["centre"][0], task.geometry.turret_radius)
        print(f"pivot {pivot:g} deg: {rec['avg_cm']:.1f} +- {rec['std_cm']:.1f} cm, rot. eq. {rec['rot_eq']}, "
              f"not conv. {rec['not_converged']}, {wall:.0f} s", flush=True)
        with open(out / "semirigid_sweep.jsonl", "w") as f:
            for r in records:
                f.write(json.dumps(common._plain(r)) + "\n")
    _plot(out / "semirigid_sweep.png", records, examples)
    return 0


def _our_rigid():
    """Our "line 4" (rigid) distance from generalization.jsonl, if it is there."""
    try:
        for line in (HERE / "generalization.jsonl").read_text().splitlines():
            r = json.loads(line)
            if r["condition"] == "line 4":
                return r["avg_cm"]
    except (OSError, ValueError, KeyError):
        pass
    return None


def _plot(path, records, examples):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paper = swarmbot.PAPER_TABLES[CONDITION]
    rigid = swarmbot.PAPER_TABLES["line 4"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    ax = axes[0]
    labels = [("free" if r["pivot_range_deg"] >= 180 else f"{r['pivot_range_deg']:g}") + f"\n{r['rot_eq']} r.e."
              for r in records]
    x = np.arange(len(records))
    ax.bar(x, [r["avg_cm"] for r in records], 0.6, yerr=[r["se_cm"] for r in records], label="ours (mean, s.e.)")
    ax.axhline(paper["avg_cm"], color="tab:red", ls="--", lw=1, label=f"paper, semi-rigid ({paper['avg_cm']:.0f} cm)")
    ax.axhline(rigid["avg_cm"], color="0.4", ls=":", lw=1, label=f"paper, rigid ({rigid['avg_cm']:.0f} cm)")
    ours_rigid = _our_rigid()
    if ours_rigid is not None:
        ax.axhline(ours_rigid, color="tab:blue", ls=":", lw=1, label=f"ours, rigid ({ours_rigid:.0f} cm)")
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_ylim(0, 215)
    ax.set_xlabel("pivot range (degrees either way); r.e.: rotational equilibria")
    ax.set_ylabel("distance in 25 s (cm)")
    ax.set_title(f"line 4, semi-rigid: {records[0]['n_trials']} trials ({records[0]['device']})", fontsize=9)
    ax.legend(fontsize=7, loc="upper right", ncol=2)
    ax = axes[1]
    for (pivot, (xy, centre, radius)), colour in zip(examples.items(), plt.cm.viridis(np.linspace(0, 0.9, len(examples)))):
        ax.plot(centre[:, 0], centre[:, 1], color=colour, lw=1, label="free" if pivot >= 180 else f"{pivot:g} deg")
        for i in range(xy.shape[1]):
            ax.add_patch(plt.Circle(xy[-1, i], radius, color=colour, alpha=0.35))
    ax.set_aspect("equal")
    ax.set_title("trial 1: path of the centre, final s-bots", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
