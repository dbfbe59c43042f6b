"""Sensitivity of experiment d (aligner/fronter T_1/2) at one N: kappa scaled, other keys overridden.

    python benchmarks/morphobots_sensitivity.py LABEL KAPPA_FACTOR [key=value ...]
    e.g. python benchmarks/morphobots_sensitivity.py stopmob_0.1 1.0 'sizes=[256]' chunk=4.0 record_dt=0.5 stopped_mobility=0.1

Scales both designs' kappa by KAPPA_FACTOR (Table 1's values otherwise), runs
``scaling`` with the ``[full]`` profile and the overrides, and appends one JSON line
to benchmarks/results/morphobots_scaling_sensitivity.jsonl.
"""
from __future__ import annotations

import json
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from evojax_swarm.experiments import scaling  # noqa: E402
from evojax_swarm.physics.active2d import constants as C  # noqa: E402
from evojax_swarm.tasks import morphobots as M  # noqa: E402

# kappa is a constant of the designs, not a parameter-file key: the designs' table
# is scaled in place for this process only.
if len(sys.argv) < 3:
    sys.exit("usage: python benchmarks/morphobots_sensitivity.py LABEL KAPPA_FACTOR [key=value ...]")
label = sys.argv[1]
kfac = float(sys.argv[2])
overrides = sys.argv[3:]
M.DESIGNS["aligner"] = kfac * C.KAPPA_ALIGNER
M.DESIGNS["fronter"] = kfac * C.KAPPA_FRONTER
out = Path(tempfile.gettempdir()) / f"sensitivity_{label}"
ROWS = ROOT / "benchmarks" / "results" / "morphobots_scaling_sensitivity.jsonl"
t0 = time.time()
res = scaling.run(out, "full", overrides, progress=lambda s: None)
wall = time.time() - t0
recs = {r["design"]: r for r in res["records"]}
f, a = recs["fronter"], recs["aligner"]
row = {
    "label": label, "n_agents": f["n_agents"], "kappa_factor": kfac,
    "kappa_aligner_per_m": M.DESIGNS["aligner"], "kappa_fronter_per_m": M.DESIGNS["fronter"],
    "overrides": overrides, "physics": f["physics"],
    "t_half_fronter_s": f["t_half_s"], "t_half_aligner_s": a["t_half_s"],
    "t_half_fronter_mean_s": f["t_half_mean_s"], "t_half_aligner_mean_s": a["t_half_mean_s"],
    "censored_fronter": f["censored"], "censored_aligner": a["censored"],
    "ratio_aligner_over_fronter": (a["t_half_mean_s"] / f["t_half_mean_s"]) if not (f["censored"] or a["censored"]) else None,
    "F_final_fronter": f["F_final"], "F_final_aligner": a["F_final"], "simulated_s": f["simulated_s"],
    "t_half_diffusion_limited_s": f["t_half_diffusion_limited_s"],
    "command": "python benchmarks/morphobots_sensitivity.py " + " ".join(sys.argv[1:]),
    "machine": f"{platform.node()} {platform.processor() or platform.machine()}, "
               f"{len(os.sched_getaffinity(0))} core(s), {f['device']}",
    "wall_s": wall,
}


def clean(x):
    """NaN (a censored T_1/2) as JSON null."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, list):
        return [clean(v) for v in x]
    if isinstance(x, dict):
        return {k: clean(v) for k, v in x.items()}
    return x


with open(ROWS, "a") as fh:
    fh.write(json.dumps(clean(row)) + "\n")
print(label, "fronter", f["t_half_s"], "aligner", a["t_half_s"], "ratio", row["ratio_aligner_over_fronter"], "wall", round(wall))
