"""Experiment f: the phototaxis perceptron evolved offline through the trainer, beside (e).

The controller of Fig. 7B (one sigmoid unit on the light sensor, binarized:
drive or stop) with one genome cloned on every robot, evolved by the binary GA
(``scenarios/phototaxis.toml``: the paper's byte weights) and by OpenAI-ES
(``scenarios/phototaxis_openai_es.toml``), with fitness = F averaged over a
2-minute episode (eq. 5). Each best genome is then run for ``duration`` on fresh
placements, beside the calibrated policy of Fig. 6 (stop where P > 0.5) and the
decentralized social learning of experiment e (random byte weights, learned
online), all with 64 robots of the trained design in the 150-cm arena.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from evojax_swarm import experiment as exp_lib
from evojax_swarm.experiments import common
from evojax_swarm.experiments import social as social_lib
from evojax_swarm.tasks.social_learning import correct_policy

__all__ = ["run"]

COLOURS = {"calibrated": "k", "GA": "tab:orange", "OpenAI-ES": "tab:purple", "social learning": "tab:green"}


def _train(scenario: str, out_dir, overrides, progress):
    raw = exp_lib.apply_overrides(exp_lib.load_scenario(scenario), list(overrides))
    ex = exp_lib.build(raw)
    progress(f"evolved: training {scenario} ({ex.config['generations']} generations)")
    summary = exp_lib.run(ex, out_dir)
    theta = np.load(out_dir / "best_genome.npy")
    shutil.rmtree(out_dir / "checkpoints", ignore_errors=True)  # the result is the genome, the curves, the picture
    return ex, summary, theta


def run(out_dir, profile: str = "default", overrides=(), progress=print) -> dict:
    cfg = common.load_params("evolved", profile, overrides)
    out_dir = Path(out_dir)
    runs = {}
    for label, scenario in (("GA", cfg["ga_scenario"]), ("OpenAI-ES", cfg["es_scenario"])):
        ex, summary, theta = _train(scenario, out_dir / f"morphobots_evolved_{label.lower()}", cfg["train_overrides"],
                                    progress)  # fmt: skip
        runs[label] = {"theta": theta, "train_fitness": summary["best_fitness"],
                       "episode_s": ex.task.n_steps * ex.task.control_dt, "tau_run": ex.task.tau_run,
                       "generations": summary["generations"], "episodes": summary["episodes"],
                       "design": ex.task.design, "pictures": summary.get("pictures", [])}  # fmt: skip
    design = runs["GA"]["design"]
    controllers = {"calibrated": np.asarray(common.CALIBRATED_WEIGHTS, np.float32)}
    controllers.update({k: v["theta"].astype(np.float32) for k, v in runs.items()})

    # post-evaluation: every controller on the same fresh placements
    labels = list(controllers)
    n, seeds = cfg["n_agents"], cfg["seeds"]
    system = {k: cfg[k] for k in ("dt", "k_rep", "capacity", "v0", "rot_diffusion")}
    system["tau_run"] = runs["GA"]["tau_run"]
    batch = common.phototaxis_batch(
        cfg["seed"], n, [design] * len(labels), seeds, weights=np.stack([controllers[k] for k in labels]),
        scale_with_agents=False, **system,
    )  # fmt: skip
    progress(f"evolved: post-evaluating {', '.join(labels)} ({seeds} placements, {cfg['duration']} s)")
    _, times, lit, _ = common.run_phototaxis(batch, cfg["duration"], cfg["record_dt"], chunk=cfg["chunk"])
    lit = lit.reshape(len(labels), seeds, -1)
    curves = {k: (times, lit[i]) for i, k in enumerate(labels)}

    # social learning, same design and size
    social_cfg = common.load_params("social", "default", [])
    social_cfg.update({k: cfg[k] for k in system if k != "tau_run"})
    social_cfg["persistence_s"] = cfg["persistence_s"]
    swarms, params, keys, _ = social_lib.learning_batch(cfg["seed"], n, [design], seeds, social_cfg)
    progress(f"evolved: social learning beside it ({seeds} swarms, {cfg['duration']} s)")
    _, s_times, rec, _ = social_lib.run_learning(swarms, params, keys, cfg["duration"], cfg["record_dt"], cfg["chunk"])
    curves["social learning"] = (s_times, rec["lit"])

    records, rows = [], []
    marks = [m for m in cfg["table_minutes"] if 60 * m <= times[-1] + 1e-6]
    for label, (t, f) in curves.items():
        at = {m: float(f[:, int(np.argmin(np.abs(t - 60 * m)))].mean()) for m in marks}
        w = controllers.get(label)
        correct = "learned online" if w is None else ("yes" if bool(correct_policy(np.asarray(w))) else "no")
        train = runs.get(label, {}).get("train_fitness", float("nan"))
        rows.append([label, "random → learned" if w is None else f"({w[0]:.2f}, {w[1]:.2f})", correct, train]
                    + [at[m] for m in marks] + [float(f.mean())])  # fmt: skip
        records.append({"experiment": "evolved", "controller": label, "design": design,
                        "weights": None if w is None else w.tolist(), "correct": correct,
                        "train_fitness": train, **{f"F_{m}min": v for m, v in at.items()},
                        "F_time_average": float(f.mean()), "device": common.device_label(),
                        **({k: v for k, v in runs[label].items() if k not in ("theta", "design", "tau_run")}
                           if label in runs else {})})  # fmt: skip
    table = common.markdown_table(
        ["controller", "(w, b)", "stops in light, drives in dark",
         f"training fitness (F̄ over {runs['GA']['episode_s'] / 60:.3g}-min episodes)"]
        + [f"F({m} min)" for m in marks] + [f"F̄ over {cfg['duration'] / 60:.0f} min"],
        rows,
    )  # fmt: skip
    p = cfg["paper"]
    table += "\n\n" + common.markdown_table(
        ["", "paper", "ours"],
        [["offline evolution (central selection)", p["offline"],
          "; ".join(f"{r['controller']}: {'correct' if r['correct'] == 'yes' else 'not correct'} after "
                    f"{r['episodes']} episodes" for r in records if r["controller"] in runs)],
         ["social learning vs calibrated", p["social_vs_calibrated"],
          f"F̄ {records[-1]['F_time_average']:.2f} vs {records[0]['F_time_average']:.2f}"]],
    )  # fmt: skip
    fig, axes = common.figure(1, width=7.0)
    ax = axes[0]
    for label, (t, f) in curves.items():
        ax.plot(t / 60, f.mean(0), color=COLOURS[label], label=label)
    ax.set_xlabel("t (min)")
    ax.set_ylabel("F")
    ax.set_ylim(0, 1)
    ax.set_title(f"{n} {design}s: evolved offline (one genome on all) vs learned online")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    stem = "morphobots_evolved" + ("" if profile == "default" else f"_{profile}")
    return {"paths": common.write_results(out_dir, stem, records, table, fig), "records": records}
