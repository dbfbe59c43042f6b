"""The five-ant swarm (seed 004): MJX against C MuJoCo, and the evolution reproduced.

``speed`` (default) prints one JSON line per measurement, on the task's model and
solver options (CG, 4 iterations, 4 line-search steps; :mod:`evojax_swarm.physics.mjx.ants`
gives the measurements behind them; ``--solver newton --iterations 4 --ls-iterations 8``
times the previous default):

- ``engine = "mjx"``: ``jit(scan(vmap(substeps)))`` through :mod:`evojax_swarm.physics.mjx.stepping`
  (the pure-JAX Cholesky on CPU), one control step = 4 physics steps, random
  constant controls per world; compile time apart, timed after ``block_until_ready``
  on a warm executable. ``env_steps_per_s`` counts physics steps of one 5-ant world;
- ``engine = "c_mj_step"``: ``mujoco.mj_step`` on one thread, same model and options;
- ``engine = "c_rollout"``: ``mujoco.rollout`` over all cores at each batch size.

``reproduce`` runs OpenAI-ES on each ``--variants`` scenario (``SCENARIOS``, each a
``scenarios/ant_aggregation*.toml``; the task's ``fitness`` key names the fitness
function, :data:`evojax_swarm.tasks.ant_aggregation.ANT_FITNESS`): ``paper``, eq. 6
(``fitness = "eq6"``); ours: ``cohesion`` (``_variant.toml``), ``formation``,
``formation_cap`` (its gate capped at 1) and ``formation_net`` (J gated too), and
``staged``: eq. 6 for ``--stage-generations`` generations, then ``formation_cap`` from
the same ES state (``STAGES``; ``_staged.toml`` for the run loop); ``rendezvous``, a
shared waypoint 10 m ahead with eq. 5's kernel widened (``fitness = "wide"``), its
control ``rendezvous_eq6`` under eq. 6, and ``staged_rendezvous``: ``formation_net``
first, then ``rendezvous`` (likewise, ``_staged_rendezvous.toml``); ``mates``, each ant
also sensing the range and bearing of its mates' centroid, under eq. 6 with the widened
kernel, and its blind control ``wide``; all eleven by default) for ``--generations``
generations and ``--replications`` vmapped replications, post-evaluates every
replication's best genome over 3 episodes
(``--post-genome center``: its ES centre), and writes into ``--out``:
``generations_<variant>.jsonl`` (one line per generation and replication, every
fitness component, appended after each chunk), ``post_<variant>.jsonl``, ``components_<variant>.png`` (Fig. 3) and
``tracks_<variant>.png`` (Fig. 5: the ants' paths in a post-evaluation episode of
the best replication). ``--budget-s`` bounds the wall-clock time of the evolution
(split between the variants; a variant stops after the chunk that would overrun).
The trainer states are saved after every chunk (``state_<variant>.npz``): ``--resume``
with the same arguments goes on from there, so the paper's 5e7-step budget can be
spread over several device sessions::

    python benchmarks/mjx_ants.py speed --batches 1 16 64
    python benchmarks/mjx_ants.py reproduce --generations 50 --replications 8 --budget-s 900 --out results/ants
    python benchmarks/mjx_ants.py reproduce --generations 2 --replications 2 --set task.n_steps=50 --out /tmp/ants

``compare DIR [DIR ...] --out PREFIX`` puts the variants found in those directories
side by side from the files alone: ``PREFIX_components.png`` (best-of-generation
components against evaluation steps), ``PREFIX_tracks.png`` (each variant's
``tracks_<variant>.npz``) and ``PREFIX.md`` (post-evaluation means, and the swarm's
spread at the start and end of the drawn episode).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from evojax_swarm import struct
from evojax_swarm.io import checkpoint
from evojax_swarm.physics.mjx import stepping
from evojax_swarm.tasks import post_evaluate
from evojax_swarm.io.pictures import plot_tracks
from evojax_swarm.tasks.ant_aggregation import AntAggregation, mean_pair_distance, torso_tracks

ROOT = Path(__file__).resolve().parent.parent
CPU_BATCHES = (1, 16, 64, 256)
GPU_BATCHES = (1, 64, 256, 1024, 4096)
TRACKS_SEED = 20_000  # the post-evaluation episode drawn in tracks_<variant>.png
SCENARIOS = {"paper": "ant_aggregation", "cohesion": "ant_aggregation_variant",
             "formation": "ant_aggregation_formation", "formation_cap": "ant_aggregation_formation_cap",
             "formation_net": "ant_aggregation_formation_net", "staged": "ant_aggregation_formation_cap",
             "rendezvous": "ant_aggregation_rendezvous", "rendezvous_eq6": "ant_aggregation_rendezvous_eq6",
             "staged_rendezvous": "ant_aggregation_rendezvous", "mates": "ant_aggregation_mates",
             "wide": "ant_aggregation_wide"}
# Staged weighting: a variant named here evolves under the first stage's fitness (with that
# variant's keys, so its first --stage-generations generations are exactly that run's) and
# then under its own scenario's, from the same ES state with the best-so-far forgotten.
# scenarios/ant_aggregation_staged{,_rendezvous}.toml say the same as [[stages]] for the run loop.
STAGES = {"staged": "paper", "staged_rendezvous": "formation_net"}
COMPONENTS = ("F", "P", "D", "D_wide", "G", "S", "J")
GROUP = ("travel", "spread")  # logged, not scored: the swarm centre's travel, the end's mean pair distance


def emit(record: dict, out=None) -> None:
    line = json.dumps(record)
    print(line, flush=True)
    if out is not None:
        out.write(line + "\n")
        out.flush()


def device_name() -> str:
    d = jax.devices()[0]
    if d.platform == "cpu":
        return f"cpu ({platform.processor() or platform.machine()}, {stepping.cpu_threads()} threads)"
    return f"{d.platform} ({d.device_kind})"


# -- speed ------------------------------------------------------------------------
def initial_states(task: AntAggregation, batch: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    sw = task.swarm
    qpos = np.tile(sw.qpos_init, (batch, 1))
    qpos[:, sw.hinge_qpos.reshape(-1)] += rng.uniform(-0.1, 0.1, (batch, sw.hinge_qpos.size))
    ctrl = rng.uniform(-1, 1, (batch, sw.model.nu))
    return qpos, ctrl


def bench_mjx(task: AntAggregation, batch: int, n_control: int):
    mx, options = task.mjx_model, task.solver_options
    qpos, ctrl = initial_states(task, batch)
    d0 = mjx.make_data(mx)
    data = jax.vmap(lambda q, c: d0.replace(qpos=q, ctrl=c))(jnp.asarray(qpos, jnp.float32), jnp.asarray(ctrl, jnp.float32))

    def run(d):
        step = jax.vmap(lambda d: stepping.substeps(mx, d, task.n_substeps, options))
        return jax.lax.scan(lambda d, _: (step(d), None), d, None, length=n_control)[0]

    t0 = time.perf_counter()
    compiled = jax.jit(run).lower(data).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(data))  # warm-up
    t0 = time.perf_counter()
    out = compiled(data)
    jax.block_until_ready(out)
    run_s = time.perf_counter() - t0
    nstep = n_control * task.n_substeps
    return {"engine": "mjx", "batch": batch, "nstep": nstep, "compile_s": round(compile_s, 2), "run_s": round(run_s, 4),
            "env_steps_per_s": round(batch * nstep / run_s, 1),
            "control_steps_per_s": round(batch * n_control / run_s, 1),
            "finite": bool(np.all(np.isfinite(np.asarray(out.qpos))))}


def bench_c_step(model, task, nstep):
    qpos, ctrl = initial_states(task, 1)
    d = mujoco.MjData(model)
    d.qpos[:], d.ctrl[:] = qpos[0], ctrl[0]
    for _ in range(20):
        mujoco.mj_step(model, d)
    t0 = time.perf_counter()
    for _ in range(nstep):
        mujoco.mj_step(model, d)
    run_s = time.perf_counter() - t0
    return {"engine": "c_mj_step", "batch": 1, "nstep": nstep, "threads": 1, "run_s": round(run_s, 4),
            "env_steps_per_s": round(nstep / run_s, 1), "finite": bool(np.all(np.isfinite(d.qpos)))}


def bench_c_rollout(model, task, batch, nstep, nthread):
    from mujoco import rollout as mj_rollout

    qpos, ctrl = initial_states(task, batch)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    d = mujoco.MjData(model)
    state = np.zeros((batch, mujoco.mj_stateSize(model, spec)))
    for b in range(batch):
        d.qpos[:] = qpos[b]
        mujoco.mj_getState(model, d, state[b], spec)
    control = np.repeat(ctrl[:, None, :], nstep, axis=1)
    datas = [mujoco.MjData(model) for _ in range(nthread)]
    with mj_rollout.Rollout(nthread=nthread) as runner:
        runner.rollout(model, datas, state, control[:, :2], nstep=2)  # warm-up
        t0 = time.perf_counter()
        runner.rollout(model, datas, state, control, nstep=nstep)
        run_s = time.perf_counter() - t0
    return {"engine": "c_rollout", "batch": batch, "nstep": nstep, "threads": nthread, "run_s": round(run_s, 4),
            "env_steps_per_s": round(batch * nstep / run_s, 1)}


def speed(args):
    backend = jax.default_backend()
    batches = args.batches or (CPU_BATCHES if backend == "cpu" else GPU_BATCHES)
    n_control = args.n_control or (25 if backend == "cpu" else 250)
    overrides = {k: v for k, v in (("solver", args.solver), ("solver_iterations", args.iterations),
                                   ("ls_iterations", args.ls_iterations)) if v is not None}
    task = AntAggregation(**overrides)
    model = stepping.configure(task.swarm.model, task.solver_options)
    common = {"bench": "mjx_ants", "device": device_name(), "backend": backend, "n_ants": task.n_agents,
              "nv": model.nv, "timestep": model.opt.timestep, "solver": task.solver,
              "iterations": task.solver_iterations, "ls_iterations": task.ls_iterations,
              "jacobian": task.solver_options.resolved_jacobian(), "cholesky": task.solver_options.resolved_cholesky(),
              "jax": jax.__version__, "mujoco": mujoco.__version__}
    emit({**common, "event": "start", "batches": list(batches), "argv": sys.argv[1:],
          "loadavg": [round(x, 2) for x in os.getloadavg()]})
    nthread = os.cpu_count() or 1
    if not args.no_c:
        emit({**common, **bench_c_step(model, task, args.c_nstep)})
    for b in batches:
        emit({**common, **bench_mjx(task, b, n_control)})
        if not args.no_c:
            emit({**common, **bench_c_rollout(model, task, b, args.c_rollout_nstep, nthread)})
    emit({**common, "event": "end", "loadavg": [round(x, 2) for x in os.getloadavg()]})


# -- reproduce --------------------------------------------------------------------
def _forget_best(states):
    """The ES state with its best-so-far sample reset to the centre (fitness scales differ
    between stages, so a best from the first would outrank every one of the second)."""
    ss = states.strategy_state
    ss = struct.replace(ss, best_theta=ss.center, best_fitness=jnp.full_like(ss.best_fitness, -jnp.inf))
    return struct.replace(states, strategy_state=ss)


def reproduce_variant(variant: str, args, budget_s: float, out_dir: Path) -> dict:
    from evojax_swarm import experiment

    chunk = max(1, min(args.chunk, args.generations))

    def build(v):
        overrides = [*args.set, f"chunk={chunk}"]
        return experiment.build(experiment.apply_overrides(experiment.load_scenario(SCENARIOS[v]), overrides))

    exp = build(variant)
    trainer, task = exp.trainer, exp.task
    first = STAGES.get(variant)
    stage_end = min(args.stage_generations, args.generations) if first else 0
    first_trainer = build(first).trainer if first else None
    pop = trainer.n_teams * trainer.n_trials
    key_of = first or variant
    keys = jax.random.split(jax.random.key(exp.seed + 1000 * list(SCENARIOS).index(key_of)), args.replications)
    states = trainer.init_many(keys)
    log_path = out_dir / f"generations_{variant}.jsonl"
    state_path = out_dir / f"state_{variant}.npz"
    history: list[dict] = []
    eval_steps = np.zeros(args.replications)
    done = 0
    if args.resume and state_path.exists():
        # Go on from the last saved chunk (e.g. a run cut off by a device session's end).
        try:
            states, meta = checkpoint.load(state_path, states)
        except checkpoint.CheckpointError as e:
            raise SystemExit(f"--resume: {e} (other --replications or scenario overrides?)") from None
        done, eval_steps = int(meta["generation"]), np.asarray(meta["eval_steps"], float)
        if first and meta.get("stage_generations", stage_end) != stage_end:
            raise SystemExit(f"--resume: {state_path} was staged at generation {meta['stage_generations']}, "
                             f"not --stage-generations {stage_end}")
        if log_path.exists():
            history = [r for r in map(json.loads, log_path.read_text().splitlines()) if r["generation"] <= done]
        print(f"[{variant}] resuming from generation {done} ({state_path})", flush=True)
    log = open(log_path, "w")
    for row in history:
        log.write(json.dumps(row) + "\n")
    t_start = time.perf_counter()
    compile_s, last = None, 0.0
    while done < args.generations:
        if done and time.perf_counter() - t_start + last > budget_s:
            print(f"[{variant}] wall-clock budget {budget_s:.0f} s reached after {done} generations", flush=True)
            break
        n = min(chunk, args.generations - done)
        stage = first if done < stage_end else variant  # stage_end is 0 without a first stage
        if stage != variant:
            n = min(n, stage_end - done)
        elif first and done == stage_end:
            states = _forget_best(states)  # the second stage starts (also on a resume saved at its start)
            print(f"[{variant}] generation {done}: {first} fitness -> {variant}'s", flush=True)
        t0 = time.perf_counter()
        # one compiled chunk; a shorter last one reuses it
        states, metrics = (trainer if stage == variant else first_trainer).run_many(states, n)
        last = time.perf_counter() - t0
        if compile_s is None:
            compile_s = last
        for g in range(n):
            for r in range(args.replications):
                eval_steps[r] += float(metrics["mean/steps"][r, g]) * pop
                row = {"variant": variant, "replication": r, "generation": int(metrics["generation"][r, g]),
                       "eval_steps": int(eval_steps[r]), **({"stage": stage} if first else {})}
                for k, v in metrics.items():
                    if k.startswith(("mean/", "best/", "fitness_")) or k in ("best_so_far", "n_nonfinite"):
                        row[k] = float(v[r, g])
                history.append(row)
                log.write(json.dumps(row) + "\n")
        log.flush()
        done += n
        checkpoint.save(state_path, states, {"variant": variant, "generation": done, "eval_steps": eval_steps.tolist(),
                                             **({"stage_generations": stage_end} if first else {})})
        gen_rows = [h for h in history if h["generation"] == done]
        print(json.dumps({"variant": variant, "generation": done, "chunk_s": round(last, 2),
                          "elapsed_s": round(time.perf_counter() - t_start, 1),
                          "F_best_mean": round(float(np.mean([h["fitness_best"] for h in gen_rows])), 3),
                          **{f"mean/{c}": round(float(np.mean([h.get(f"mean/{c}", np.nan) for h in gen_rows])), 4)
                             for c in COMPONENTS + GROUP}}), flush=True)
    log.close()
    train_s = time.perf_counter() - t_start

    _plot_components(history, out_dir / f"components_{variant}.png", variant)
    summary = {"variant": variant, "generations": done, "replications": args.replications, "train_s": round(train_s, 1),
               "first_chunk_s": round(compile_s or 0.0, 1), "eval_steps_mean": float(eval_steps.mean())}
    if args.post_episodes == 0:  # the evolution only (e.g. a chunk of a run resumed later)
        return summary

    # post-evaluation of each replication's best genome (Table 3: 3 episodes), or of the ES centre: the
    # best is the luckiest of one noisy episode each, the centre what the search converged on
    best_theta, best_fit = jax.vmap(trainer.strategy.best)(states.strategy_state)
    theta = states.strategy_state.center if args.post_genome == "center" else best_theta
    post_rows = []
    t0 = time.perf_counter()
    fits, comps = jax.device_get(post_evaluate(task, theta, jax.random.key(10_000), args.post_episodes))
    post_s = time.perf_counter() - t0  # every replication in one compiled call
    with open(out_dir / f"post_{variant}.jsonl", "w") as post:
        for r in range(args.replications):
            fit = fits[r]
            row = {"variant": variant, "replication": r, "generations": done, "genome": args.post_genome,
                   "best_during_evolution": float(best_fit[r]),
                   "post_fitness": np.asarray(fit).tolist(), "post_fitness_mean": float(np.mean(fit)),
                   **{f"post_{k}": float(np.mean(v[r])) for k, v in comps.items()}}
            post_rows.append(row)
            emit(row, post)
    best_r = int(np.argmax([r["post_fitness_mean"] for r in post_rows]))
    np.save(out_dir / f"best_genome_{variant}.npy", np.asarray(theta[best_r]))  # the post-evaluated genome
    tracks = torso_tracks(task, theta[best_r], jax.random.key(TRACKS_SEED))
    np.savez(out_dir / f"tracks_{variant}.npz", xy=tracks[0], alive=tracks[1], replication=best_r)
    plot_tracks({f"{variant}: replication {best_r}": tracks}, out_dir / f"tracks_{variant}.png")
    return {**summary, "post_eval_s": round(post_s, 1),
            "post_fitness_mean": float(np.mean([r["post_fitness_mean"] for r in post_rows])),
            "post_fitness_std": float(np.std([r["post_fitness_mean"] for r in post_rows])),
            **{f"post_{c}_mean": float(np.mean([r[f"post_{c}"] for r in post_rows])) for c in COMPONENTS + GROUP + ("steps",)}}


def track_spread(xy: np.ndarray, alive: np.ndarray) -> tuple[float, float]:
    """Mean pairwise distance of the ants (f32[frames, n, 2]) at the first and the last live frame."""
    last = int(np.flatnonzero(alive)[-1]) if np.any(alive) else 0
    return float(mean_pair_distance(xy[0])), float(mean_pair_distance(xy[last]))


def _by_replication(history: list[dict], key: str):
    """``(generations, f32[replications, generations])`` of one logged quantity."""
    gens = sorted({h["generation"] for h in history})
    reps = sorted({h["replication"] for h in history})
    table = np.full((len(reps), len(gens)), np.nan)
    for h in history:
        # NaN where a run predates a component (G came with the "formation" variant)
        table[reps.index(h["replication"]), gens.index(h["generation"])] = h.get(key, np.nan)
    return gens, table


def _plot_components(history: list[dict], path: Path, variant: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    reps = sorted({h["replication"] for h in history})
    fig, axes = plt.subplots(1, len(COMPONENTS), figsize=(3.4 * len(COMPONENTS), 3.2), dpi=110)
    for ax, c in zip(axes, COMPONENTS):
        for which, color in (("best", "tab:red"), ("mean", "tab:blue")):
            gens, table = _by_replication(history, f"{which}/{c}")
            with warnings.catch_warnings():  # all-NaN columns: generations before a component was logged
                warnings.simplefilter("ignore", RuntimeWarning)
                lo, mid, hi = np.nanmin(table, 0), np.nanmean(table, 0), np.nanmax(table, 0)
            ax.plot(gens, mid, color=color, label=f"{which} of generation")
            ax.fill_between(gens, lo, hi, color=color, alpha=0.15, lw=0)
        ax.set_title(c)
        ax.set_xlabel("generation")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"fitness components, {variant} fitness ({len(reps)} replications; band = min..max)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _variant_files(dirs: list[str]) -> dict:
    """``{variant: directory}`` for every ``generations_<variant>.jsonl`` in ``dirs``."""
    found = {}
    for d in map(Path, dirs):
        if not d.is_dir():
            raise SystemExit(f"compare: no directory {d}")
        for v in SCENARIOS:
            if (d / f"generations_{v}.jsonl").exists():
                if v in found:
                    raise SystemExit(f"compare: variant {v!r} in both {found[v]} and {d}")
                found[v] = d
    if not found:
        raise SystemExit(f"compare: no generations_<variant>.jsonl in {', '.join(dirs)}")
    return found


def compare(args):
    """Both fitness variants side by side, from the files ``reproduce`` wrote: components
    against evaluation steps (Fig. 3), the best replication's paths (Fig. 5), and a table."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from evojax_swarm.experiments.common import markdown_table

    found = _variant_files(args.dirs)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(COMPONENTS), figsize=(3.4 * len(COMPONENTS), 3.2), dpi=110)
    rows, runs = [], {}
    colors = plt.get_cmap("tab20").colors  # more variants than the default cycle's 10 colours
    for i, (v, d) in enumerate(found.items()):
        color = colors[i % len(colors)]
        hist = [json.loads(x) for x in (d / f"generations_{v}.jsonl").read_text().splitlines()]
        gens, steps = _by_replication(hist, "eval_steps")
        own = min((h["generation"] for h in hist if h.get("stage") == v), default=None)  # a staged run's switch
        for ax, c in zip(axes, COMPONENTS):
            if own is not None and own > gens[0]:  # dotted: where the staged run's own fitness starts
                ax.axvline(steps[:, gens.index(own)].mean(), color=color, lw=0.8, ls=":")
            best = _by_replication(hist, f"best/{c}")[1]
            if np.isnan(best).all():  # a component this variant's run did not log
                continue
            with warnings.catch_warnings():  # all-NaN columns: a staged run's first stage has no G
                warnings.simplefilter("ignore", RuntimeWarning)
                ax.plot(steps.mean(0), np.nanmean(best, 0), color=color, label=f"{v} ({len(steps)} repl.)")
            ax.set_title(f"{c} (best of generation)", fontsize=9)
            ax.set_xlabel("evaluation steps")
            ax.grid(alpha=0.3)
        post_path, tracks_path = d / f"post_{v}.jsonl", d / f"tracks_{v}.npz"
        post = [json.loads(x) for x in post_path.read_text().splitlines()] if post_path.exists() else []
        spread = (float("nan"),) * 2
        if tracks_path.exists():
            z = np.load(tracks_path)
            runs[f"{v}: replication {int(z['replication'])}"] = (z["xy"], z["alive"])
            spread = track_spread(z["xy"], z["alive"])
        rows.append([v, len(steps), gens[-1], float(steps[:, -1].mean())]
                    + [float(np.mean([p.get(f"post_{c}", np.nan) for p in post])) if post else float("nan")
                       for c in COMPONENTS + ("steps",) + GROUP] + list(spread))
    axes[0].legend(fontsize=7)
    fig.suptitle("fitness components of each fitness variant (mean over replications)", fontsize=9)
    fig.tight_layout()
    fig.savefig(f"{out}_components.png")
    plt.close(fig)
    if runs:
        plot_tracks(runs, f"{out}_tracks.png")
    header = ["variant", "replications", "generations", "evaluation steps"] + [
        f"post {c}" for c in COMPONENTS + ("steps",)] + ["post travel (m)", "post spread (m)",
                                                         "spread at start (m)", "spread at end (m)"]
    table = markdown_table(header, rows)
    Path(f"{out}.md").write_text(
        f"Post-evaluation means over replications ({args.dirs}); per-ant sums over an episode. Post travel: "
        f"how far the swarm's centre got; post spread: the mean distance between two ants where the episode "
        f"ended (NaN: a run from before they were logged). Spread at start / end: the same in the drawn "
        f"episode (tracks_<variant>.npz), at its first and last live frame (the 2 m start cross: 2.73 m; "
        f"eq. 5's target: 1.5 m).\n\n{table}\n")
    print(table)


def reproduce(args):
    from evojax_swarm.io import xla_cache

    cache = xla_cache.enable()  # a resumed run loads its compiled chunk (EVOJAX_SWARM_CACHE=0: off)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = open(out_dir / "summary.jsonl", "a")
    emit({"bench": "mjx_ants_reproduce", "event": "start", "device": device_name(), "argv": sys.argv[1:],
          "variants": args.variants, "xla_cache": str(cache) if cache else None}, summary)
    per_variant = args.budget_s / len(args.variants)
    for variant in args.variants:
        emit({"bench": "mjx_ants_reproduce", "device": device_name(),
              **reproduce_variant(variant, args, per_variant, out_dir)}, summary)
    summary.close()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command")
    s = sub.add_parser("speed", help="MJX vs C MuJoCo env-steps/s (default)")
    s.add_argument("--batches", type=int, nargs="*", default=None)
    s.add_argument("--n-control", type=int, default=None, help="control steps (x4 physics steps) per timed MJX run")
    s.add_argument("--c-nstep", type=int, default=4000, help="mj_step steps on one thread")
    s.add_argument("--c-rollout-nstep", type=int, default=200, help="steps per world for mujoco.rollout")
    s.add_argument("--no-c", action="store_true")
    s.add_argument("--solver", choices=("newton", "cg"), default=None, help="override the task's solver")
    s.add_argument("--iterations", type=int, default=None, help="override the task's solver iterations")
    s.add_argument("--ls-iterations", type=int, default=None, help="override the task's line-search steps")
    r = sub.add_parser("reproduce", help="OpenAI-ES evolution, post-evaluation, Fig. 3 / Fig. 5 plots")
    r.add_argument("--generations", type=int, default=20)
    r.add_argument("--replications", type=int, default=4)
    r.add_argument("--chunk", type=int, default=5, help="generations per compiled call")
    r.add_argument("--post-episodes", type=int, default=3, help="per replication's post-evaluated genome; 0: none")
    r.add_argument("--post-genome", choices=("best", "center"), default="best",
                   help="post-evaluate the best sample of the evolution (default) or the ES centre")
    r.add_argument("--variants", nargs="+", default=list(SCENARIOS), choices=list(SCENARIOS))
    r.add_argument("--budget-s", type=float, default=1e9, help="wall-clock budget of the evolutions, all variants")
    r.add_argument("--set", nargs="*", default=[], help="scenario overrides, e.g. task.n_steps=200")
    r.add_argument("--stage-generations", type=int, default=80,
                   help="staged variants: generations under the first stage's fitness (STAGES)")
    r.add_argument("--resume", action="store_true",
                   help="go on from state_<variant>.npz in --out (saved after every chunk), same arguments")
    r.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "mjx_ants"))
    c = sub.add_parser("compare", help="both variants side by side from reproduce's files")
    c.add_argument("dirs", nargs="+", help="reproduce --out directories (one per variant, or one with both)")
    c.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "mjx_ants" / "compare"),
                   help="prefix of <out>_components.png, <out>_tracks.png and <out>.md")
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] not in ("speed", "reproduce", "compare", "-h", "--help"):
        argv = ["speed"] + list(argv)
    args = p.parse_args(argv)
    if args.command == "reproduce" and (args.post_episodes < 0 or args.stage_generations < 0):
        p.error("--post-episodes and --stage-generations must be >= 0")
    {"speed": speed, "reproduce": reproduce, "compare": compare}[args.command](args)


if __name__ == "__main__":
    main()
