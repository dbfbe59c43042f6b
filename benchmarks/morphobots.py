"""The experiments of Ben Zion et al. (2023), Figs. 5-7, on active2d.

    python benchmarks/morphobots.py {wall,transport,phototaxis,scaling,social,evolved,all}
        [--quick | --full] [--set key=value ...] [--out DIR]

Each experiment reads ``scenarios/morphobots/<name>.toml`` (top level: the CPU-sized
default; ``[quick]``: a smoke test; ``[full]``: the paper's sizes, for a GPU) and
writes ``morphobots_<name>[_profile].{jsonl,md,png}`` under ``--out`` (default
benchmarks/results/), printing its table with the paper's numbers beside ours.
``--set key=value`` overrides a key of the parameter file (TOML values), e.g.
``--set sizes=[8192] --set seeds=2``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from evojax_swarm.experiments import EXPERIMENTS, get  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("experiment", choices=list(EXPERIMENTS) + ["all"])
    size = parser.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="seconds-long smoke run")
    size.add_argument("--full", action="store_true", help="the paper's sizes (meant for a GPU)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a parameter")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results"), help="output directory")
    args = parser.parse_args(argv)
    profile = "quick" if args.quick else "full" if args.full else "default"
    names = list(EXPERIMENTS) if args.experiment == "all" else [args.experiment]
    if args.set and len(names) > 1:
        parser.error("--set applies to one experiment at a time")
    timings = {}
    for name in names:
        t0 = time.perf_counter()
        result = get(name).run(args.out, profile, args.set)
        timings[name] = round(time.perf_counter() - t0, 1)
        print(json.dumps({"experiment": name, "profile": profile, "wall_s": timings[name], **result["paths"]}))
    if len(names) > 1:
        print(json.dumps({"all": timings, "total_s": round(sum(timings.values()), 1)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
