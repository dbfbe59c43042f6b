"""Reproduce Baldassarre et al. 2006 (seed 001): evolve, post-evaluate, generalize.

    python benchmarks/swarmbot_reproduction.py evolve --replications 30 --out DIR   # GPU: minutes
    python benchmarks/swarmbot_reproduction.py posteval --out DIR                  # 100 trials per run
    python benchmarks/swarmbot_reproduction.py generalize --out DIR                # Tables I-VI
    python benchmarks/swarmbot_reproduction.py all --replications 3 --out DIR

Each step writes JSON lines, a markdown table with the paper's numbers beside ours
and a PNG under ``--out`` (see :mod:`evojax_swarm.experiments.swarmbot`);
``--set key=value`` overrides the scenario (e.g. ``--set generations=20``). JAX's
persistent compilation cache is on (:mod:`evojax_swarm.io.xla_cache`).
"""

from __future__ import annotations

import argparse
import sys

from evojax_swarm.experiment import ConfigError
from evojax_swarm.experiments import swarmbot
from evojax_swarm.io import xla_cache


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("step", choices=("evolve", "posteval", "generalize", "all"))
    ap.add_argument("--out", default="benchmarks/results/swarmbot")
    ap.add_argument("--replications", type=int, default=3)
    ap.add_argument("--budget-s", type=float, default=None, help="stop evolving after this wall time")
    ap.add_argument("--trials", type=int, default=100, help="post-evaluation trials per controller")
    ap.add_argument("--gen-trials", type=int, default=20, help="trials per generalization condition")
    ap.add_argument("--conditions", nargs="*", default=None, help=f"subset of {list(swarmbot.CONDITIONS)}")
    ap.add_argument("--scenario", default="coordinated_motion")
    ap.add_argument("--resume", action="store_true", help="evolve: go on from state.npz in --out (same arguments)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--tag", default="", help="posteval: write posteval_<tag>.* (e.g. genomes rescored under --set)")
    args = ap.parse_args(argv)
    xla_cache.enable()  # a resumed evolution loads its compiled chunk (EVOJAX_SWARM_CACHE=0: off)
    try:
        if args.step in ("evolve", "all"):
            swarmbot.evolve(args.out, args.replications, args.scenario, args.set, args.budget_s, resume=args.resume)
        if args.step in ("posteval", "all"):
            swarmbot.posteval(args.out, args.trials, args.scenario, args.set, tag=args.tag)
        if args.step in ("generalize", "all"):
            swarmbot.generalize(args.out, n_trials=args.gen_trials, conditions=args.conditions,
                                scenario=args.scenario, overrides=args.set)
    except (ConfigError, FileNotFoundError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
