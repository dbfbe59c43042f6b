"""The evolution under ``task.zones_full=6`` on the physics holes beside the pilot under the default count
(``../cpu_pilot``: same seed, same GA, same first population), generation by generation. The two fitnesses are
not on one scale (the exploration term is normalised by 6 zones here, 25 there), so what is compared is what
both measure alike: the survival in e2 and the zones visited, of the best genotype and of the population, and
F_e1 (coordinated motion, the same term in both).

    python benchmarks/results/hole_avoidance_physics/cpu_zones6/compare.py

Writes ``compare.jsonl`` (one line per generation of this run, the pilot's beside it where the pilot reached that
generation), ``compare_windows.jsonl`` (means over windows of 10 generations ending at this run's last; the pilot's
where it has the whole window) and ``compare.png`` (each run to its own last generation).
"""
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

HERE = Path(__file__).resolve().parent
PILOT = HERE.parent / "cpu_pilot" / "evolution" / "metrics.jsonl"
KEYS = ("fitness_best", "fitness_mean", "best/survival", "mean/survival", "best/zones", "mean/zones", "best/f_e1")


def rows(path):
    return {r["generation"]: r for r in map(json.loads, Path(path).read_text().splitlines())}


z6, pilot = rows(HERE / "evolution" / "metrics.jsonl"), rows(PILOT)
gens = sorted(z6)
out = [{"generation": g, **{f"zones6/{k}": z6[g][k] for k in KEYS},
        **({f"pilot/{k}": pilot[g][k] for k in KEYS} if g in pilot else {})} for g in gens]
(HERE / "compare.jsonl").write_text("".join(json.dumps(x) + "\n" for x in out))
windows = []
for lo in sorted(range(gens[-1] - 10, -1, -10)):
    span = [x for x in out if lo < x["generation"] <= lo + 10]
    runs = ("zones6", "pilot") if all("pilot/fitness_best" in x for x in span) else ("zones6",)
    line = {"generations": [lo + 1, lo + 10],
            **{f"{run}/{k}": float(np.mean([x[f"{run}/{k}"] for x in span])) for run in runs for k in KEYS}}
    windows.append(line)
    print(f"generations {lo + 1}-{lo + 10}: " + ", ".join(
        f"{k} {line[f'zones6/{k}']:.3f}" + (f" (pilot {line[f'pilot/{k}']:.3f})" if "pilot" in runs else "")
        for k in KEYS))
(HERE / "compare_windows.jsonl").write_text("".join(json.dumps(x) + "\n" for x in windows))

fig, axes = plt.subplots(1, 4, figsize=(17, 3.8))
panels = (("fitness (each under its own reading)", "fitness_best", "fitness_mean"),
          ("survival in e2", "best/survival", "mean/survival"), ("zones visited (of 25)", "best/zones", "mean/zones"),
          ("F_e1 of the best", "best/f_e1", None))
for ax, (title, kb, km) in zip(axes, panels):
    for run, colour, label in (("zones6", "C3", "zones_full=6"), ("pilot", "C0", "default count (pilot)")):
        src = z6 if run == "zones6" else pilot
        g = sorted(src)
        ax.plot(g, [src[i][kb] for i in g], color=colour, label=f"{label}, best")
        if km:
            ax.plot(g, [src[i][km] for i in g], color=colour, ls="--", label=f"{label}, population")
    ax.set_title(title)
    ax.set_xlabel("generation")
axes[0].legend(fontsize=7)
fig.suptitle("Hole avoidance on the physics holes, this 2-core CPU, 1 replication each (same seed)")
fig.tight_layout()
fig.savefig(HERE / "compare.png", dpi=110)
