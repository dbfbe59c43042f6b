"""The short CPU evolution on the physics holes (issue 20: "a short CPU evolution") beside the committed
rule-model evolution on the H100 (benchmarks/results/hole_avoidance_h100, 10 replications), generation by
generation: the best and the population's mean fitness, and the survival in e2 of the best and of the population.

    python benchmarks/results/hole_avoidance_physics/cpu_pilot/compare.py

Reads ``cpu_pilot/evolution/metrics.jsonl`` (written by the command in ``cpu_pilot/README.md``); writes
``compare.jsonl`` (one line per generation: the pilot's numbers and the rule model's mean, min and max over its
10 replications at that generation), ``compare_windows.jsonl`` (the same numbers averaged over windows of 10
generations that end at the pilot's last: the pilot's, the rule model's mean of its 10 replications and its best
replication's; the table in
``../../NOTES.md``) and ``compare.png``.
"""
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

HERE = Path(__file__).resolve().parent
RULE = HERE.parents[1] / "hole_avoidance_h100" / "evolution.jsonl"
KEYS = ("fitness_best", "fitness_mean", "best/survival", "mean/survival", "best/f_e1", "best/exploration")


def rows(path):
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]


pilot = {r["generation"]: r for r in rows(HERE / "evolution" / "metrics.jsonl")}
rule: dict[int, list[dict]] = {}
for r in rows(RULE):
    rule.setdefault(r["generation"], []).append(r)
gens = sorted(g for g in pilot if g in rule)
out = []
for g in gens:
    line = {"generation": g}
    for k in KEYS:
        v = np.array([r[k] for r in rule[g]])
        line[f"physics_cpu/{k}"] = pilot[g][k]
        line[f"rule_h100/{k}"] = {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max()), "n": len(v)}
    out.append(line)
(HERE / "compare.jsonl").write_text("".join(json.dumps(x) + "\n" for x in out))

windows = []
for lo in sorted(range(gens[-1] - 10, -1, -10)):  # windows that end at the pilot's last generation
    span = [x for x in out if lo < x["generation"] <= lo + 10]
    line = {"generations": [lo + 1, lo + 10]}
    for k in KEYS:
        line[f"physics_cpu/{k}"] = float(np.mean([x[f"physics_cpu/{k}"] for x in span]))
        per_rep = np.mean([[r[k] for r in rule[x["generation"]]] for x in span], axis=0)  # each replication's mean
        line[f"rule_h100/{k}"] = {"mean": float(per_rep.mean()), "best": float(per_rep.max()), "n": len(per_rep)}
    windows.append(line)
    print(f"generations {lo + 1}-{lo + 10}: " + ", ".join(
        f"{k} {line[f'physics_cpu/{k}']:.3f} (rule {line[f'rule_h100/{k}']['mean']:.3f}, best "
        f"{line[f'rule_h100/{k}']['best']:.3f})" for k in KEYS))
(HERE / "compare_windows.jsonl").write_text("".join(json.dumps(x) + "\n" for x in windows))

fig, axes = plt.subplots(1, 2, figsize=(11, 4))
for ax, (k_best, k_mean, title) in zip(axes, (("fitness_best", "fitness_mean", "fitness F_e"),
                                              ("best/survival", "mean/survival", "survival in e2 (F_s)"))):
    for k, style in ((k_best, "-"), (k_mean, "--")):
        m = np.array([x[f"rule_h100/{k}"]["mean"] for x in out])
        lo = np.array([x[f"rule_h100/{k}"]["min"] for x in out])
        hi = np.array([x[f"rule_h100/{k}"]["max"] for x in out])
        ax.plot(gens, m, style, color="tab:gray", label=f"rule model, H100: {k} (mean, range of 10)")
        ax.fill_between(gens, lo, hi, color="tab:gray", alpha=0.15)
        ax.plot(gens, [x[f"physics_cpu/{k}"] for x in out], style, color="tab:red",
                label=f"physics holes, CPU: {k} (1 replication)")
    ax.set_xlabel("generation")
    ax.set_title(title)
    ax.legend(fontsize=7)
axes[0].axhline(0.8, color="k", lw=0.6, ls=":")  # Fig. 2a: the best reach 80 % of the maximum (1)
fig.suptitle(f"Hole avoidance: {gens[-1]} generations on the physics holes (CPU, 1 replication) beside the rule-model "
             "evolution (H100, 10)")
fig.tight_layout()
fig.savefig(HERE / "compare.png", dpi=110)
print(f"{len(gens)} generations compared -> {HERE / 'compare.jsonl'}, compare.png")
