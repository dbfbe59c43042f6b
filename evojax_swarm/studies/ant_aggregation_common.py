"""What the two ant studies (seed 004) share: an ant run read back from its files, the ES
centre's post-evaluation, the drawn episodes of Fig. 5, and the component plots.

Not a study (it registers nothing). :mod:`.ant_aggregation` (the paper's experiment) and
:mod:`.ant_aggregation_variants` (our fitness and sensor variants) run their scenarios
through the one run loop; an evolution's run directory holds ``metrics.jsonl``,
``post.jsonl`` (``[post]``: each replication's genome over 3 episodes, Table 3),
``post_genome.npy`` and the checkpoints. The runs committed before the one run loop
(``benchmarks/results/mjx_ants_gpu_h100/<variant>/``, ``mjx_ants_cpu/<variant>/``, written
by ``benchmarks/mjx_ants.py reproduce``) hold ``generations_<variant>.jsonl`` (the same
fields as ``metrics.jsonl``, plus ``variant``), ``post_<variant>.jsonl`` (one line per
replication: ``post_fitness``, ``post_fitness_mean``, ``best_during_evolution``,
``post_<component>``; the post-evaluation key was ``jax.random.key(10_000)``) and
``tracks_<variant>.npz`` (one episode of the best post-evaluated replication, drawn on
``jax.random.key(20_000)``, not one of the post-evaluation's: ``xy`` f32[T, n, 2],
``alive`` bool[T], ``replication``). :func:`read_run` reads either (the one run loop's first) and gives
both in the one run loop's row format (:func:`convert_old_post`, :func:`convert_old_metrics`).

A drawn episode (Fig. 5) is :func:`~evojax_swarm.tasks.ant_aggregation.torso_tracks` of a
post-evaluated genome on the key of the first post-evaluation episode (``split(key(post
seed), episodes)[0]``), so it is that episode, recorded. Tracks files (``tracks*.npz``) hold
``xy`` f32[k, T, n, 2], ``alive`` bool[k, T], ``replication`` int[k], ``target`` f32[2].
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from pathlib import Path

import jax
import numpy as np

from evojax_swarm import config, experiment
from evojax_swarm.io import checkpoint
from evojax_swarm.io import metrics as metrics_io
from evojax_swarm.physics.mjx import ants as ants_lib
from evojax_swarm.studies.base import StudyContext
from evojax_swarm.studies.runner import load_study_scenario
from evojax_swarm.tasks.ant_aggregation import AntAggregation, mean_pair_distance, torso_tracks

__all__ = [
    "COMPONENTS",
    "GROUP",
    "OLD_POST_SEED",
    "OLD_TASK",
    "OLD_PAPER_TASK",
    "AntRun",
    "Tracks",
    "read_run",
    "convert_old_post",
    "convert_old_metrics",
    "post_evaluate_center",
    "record_tracks",
    "write_tracks",
    "read_tracks",
    "heading_to_target",
    "start_spread",
    "spread_ratio",
    "by_replication",
    "plot_generations",
    "figure",
]

#: the fitness components drawn and tabled (per-ant sums over an episode; G came with "formation")
COMPONENTS = ("F", "P", "D", "D_wide", "G", "S", "J")
#: logged, not scored: the swarm centre's travel, the mean pair distance where the episode ended,
#: the ants' courses against the target's bearing (``on_course``, a cosine)
GROUP = ("travel", "spread", "on_course")
#: the key ``benchmarks/mjx_ants.py reproduce`` post-evaluated on (``jax.random.key(10_000)``)
OLD_POST_SEED = 10_000
#: the task keys every committed old-format run had (issue 23 changed the scenarios' defaults):
#: the standard ant's numbers (``ant_model = "v1"``, not AntBullet's), the standing start pose
#: and the torso's floor contact; and the paper scenario's P, eq. 2's displacement (its
#: variants' files keep theirs)
OLD_TASK = {"ant_model": "v1", "start_pose": "rest", "torso_floor": True}
OLD_PAPER_TASK = {**OLD_TASK, "progress": "displacement"}


@dataclasses.dataclass(frozen=True)
class Tracks:
    """Drawn episodes: ``xy`` f32[k, T, n, 2] (torso positions), ``alive`` bool[k, T],
    ``replication`` int[k] (whose genome), ``target`` f32[2] (the ants' walk target)."""

    xy: np.ndarray
    alive: np.ndarray
    replication: np.ndarray
    target: np.ndarray

    def episode(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(xy f32[T', n, 2], alive bool[T']) of episode i, cut after its last live frame."""
        alive = self.alive[i]
        last = int(np.argmin(alive)) if not alive.all() else len(alive) - 1
        return self.xy[i, : last + 1], alive[: last + 1]


@dataclasses.dataclass(frozen=True)
class AntRun:
    """One evolution read back: rows in the one run loop's format, whichever format the files were."""

    metrics: list[dict]  # one row per generation and replication (``replication`` always set)
    post: list[dict]  # one row per replication (post.jsonl's fields), sorted by replication
    post_center: list[dict]  # the ES centres' post-evaluation (empty where none was run)
    tracks: Tracks | None
    config: dict  # the resolved scenario (an old run: its scenario file as it is now)
    source: str  # which files

    def last_rows(self) -> list[dict]:
        """Each replication's row of its last generation, by replication."""
        last: dict[int, dict] = {}
        for r in self.metrics:
            if r["replication"] not in last or r["generation"] >= last[r["replication"]]["generation"]:
                last[r["replication"]] = r
        return [last[k] for k in sorted(last)]

    def first_rows(self) -> list[dict]:
        """Each replication's row of generation 1, by replication."""
        first = {r["replication"]: r for r in self.metrics if r["generation"] == 1}
        return [first[k] for k in sorted(first)]

    def post_values(self, key: str, rows: list[dict] | None = None) -> np.ndarray:
        """f64[R]: a post.jsonl field (``post_fitness_mean``, ``post_P`` ...) per replication, NaN where absent."""
        rows = self.post if rows is None else rows
        return np.asarray([r.get(key, math.nan) if r.get(key) is not None else math.nan for r in rows], np.float64)


def _jsonl(path: Path) -> list[dict]:
    return metrics_io.read_metrics(path) if path.exists() else []


def convert_old_post(row: dict) -> dict:
    """A ``post_<variant>.jsonl`` row of ``benchmarks/mjx_ants.py reproduce`` -> a ``post.jsonl`` row."""
    fitness = [float(x) for x in row["post_fitness"]]
    out = {"replication": int(row["replication"]), "generation": int(row["generations"]),
           "genome": row.get("genome", "best"), "episodes": len(fitness), "seed": OLD_POST_SEED,
           "fitness_during_evolution": float(row["best_during_evolution"]),
           "post_fitness_mean": float(row["post_fitness_mean"]), "post_fitness_std": float(np.std(fitness)),
           "post_fitness": fitness}  # fmt: skip
    out.update({k: v for k, v in row.items() if k.startswith("post_") and k not in out})
    return out


def convert_old_metrics(row: dict, variant: str) -> dict:
    """A ``generations_<variant>.jsonl`` row -> a ``metrics.jsonl`` row (``stage``: the stage's index)."""
    out = {k: v for k, v in row.items() if k != "variant"}
    if "stage" in out:  # the old logs name the stage's variant; a staged run had one stage before its own
        out["stage"] = 1 if out["stage"] == variant else 0
    return out


def read_run(run_dir: Path, old_dir: Path, variant: str, scenario: str, tracks: Path | None = None,
             center_dir: Path | None = None) -> AntRun | None:
    """An ant evolution from ``run_dir`` (the one run loop's directory) or, failing that, the
    old benchmark's ``<kind>_<variant>.*`` files in ``old_dir`` (run from ``scenario``); None
    if neither is there. ``tracks``: the study's tracks file (an old run's:
    ``old_dir/tracks_<variant>.npz``); ``center_dir``: the ES centres' post-only run directory."""
    run_dir, old_dir = Path(run_dir), Path(old_dir)
    metrics = _jsonl(run_dir / "metrics.jsonl")
    if metrics:
        post = _jsonl(run_dir / "post.jsonl")
        cfg = json.loads((run_dir / "config.json").read_text())
        source = str(run_dir)
    else:
        old = _jsonl(old_dir / f"generations_{variant}.jsonl")
        if not old:
            return None
        metrics = [convert_old_metrics(r, variant) for r in old]
        post = [convert_old_post(r) for r in _jsonl(old_dir / f"post_{variant}.jsonl")]
        cfg = config.load(scenario)
        cfg["task"].update(OLD_PAPER_TASK if scenario == "ant_aggregation" else OLD_TASK)  # as they were run
        source = f"{old_dir}/*_{variant}.* (benchmarks/mjx_ants.py reproduce, read by the converter)"
        tracks = old_dir / f"tracks_{variant}.npz"
    for r in metrics:
        r.setdefault("replication", 0)
    center = _jsonl(Path(center_dir) / "post.jsonl") if center_dir is not None else []
    by_rep = lambda rows: sorted(rows, key=lambda r: r.get("replication", 0))  # noqa: E731
    target = cfg["task"].get("target", (1000.0, 0.0))
    return AntRun(metrics=metrics, post=by_rep(post), post_center=by_rep(center),
                  tracks=read_tracks(tracks, target) if tracks is not None else None, config=cfg,
                  source=source)  # fmt: skip


# -- the ES centre's post-evaluation -------------------------------------------------------
def post_evaluate_center(ctx: StudyContext, scenario: str, run_dir: Path, out: Path, extra=()) -> Path | None:
    """Post-evaluate the ES centre of every replication of ``run_dir``'s last checkpoint into
    ``out`` (a post-only run of the one run loop: ``post.jsonl``, ``post_genome.npy``), on the
    same episodes as the scenario's own ``[post]``. None where the scenario has no ``[post]``.
    With ``ctx.resume`` a post-evaluation of the same generation is kept."""
    latest = checkpoint.latest(Path(run_dir) / "checkpoints")
    if latest is None:
        return None
    generation = int(checkpoint.read_meta(latest)["generation"])
    done = _jsonl(Path(out) / "post.jsonl")
    if ctx.resume and done and done[0]["generation"] == generation and done[0]["genome"] == "center":
        return Path(out)
    exp = experiment.build(load_study_scenario(ctx, scenario, (*extra, 'post.genome="center"')))
    if exp.config["post"]["episodes"] == 0:
        return None
    experiment.run(exp, Path(out), resume_from=latest, post_only=True, draw=False)
    return Path(out)


# -- drawn episodes (Fig. 5) -----------------------------------------------------------------
def record_tracks(task: AntAggregation, genomes: np.ndarray, replications, post_seed: int,
                  episodes: int) -> Tracks:
    """The first post-evaluation episode of each genome (f32[k, dim]), recorded."""
    key = jax.random.split(jax.random.key(post_seed), episodes)[0]  # post_evaluate's trial 0
    runs = [torso_tracks(task, g, key) for g in np.atleast_2d(genomes)]
    return Tracks(xy=np.stack([xy for xy, _ in runs]), alive=np.stack([a for _, a in runs]),
                  replication=np.asarray(replications, np.int64).reshape(-1),
                  target=np.asarray(task.target, np.float64))  # fmt: skip


def write_tracks(path: Path, tracks: Tracks) -> Path:
    np.savez(path, xy=tracks.xy, alive=tracks.alive, replication=tracks.replication, target=tracks.target)
    return Path(path)


def read_tracks(path: Path, target=(1000.0, 0.0)) -> Tracks | None:
    """A tracks file of a study, or an old ``tracks_<variant>.npz`` (one episode, no target:
    AntBullet's, every old variant but the rendezvous ones; ``target`` says otherwise)."""
    path = Path(path)
    if not path.exists():
        return None
    z = np.load(path)
    xy, alive, rep = np.asarray(z["xy"]), np.asarray(z["alive"]), np.asarray(z["replication"])
    if xy.ndim == 3:  # the old benchmark's single episode
        xy, alive, rep = xy[None], alive[None], rep.reshape(1)
    tgt = np.asarray(z["target"]) if "target" in z.files else np.asarray(target, np.float64)
    return Tracks(xy=xy, alive=alive.astype(bool), replication=rep.astype(np.int64), target=tgt)


def heading_to_target(xy: np.ndarray, target: np.ndarray) -> float:
    """Mean over the ants of the cosine between each ant's displacement over the episode
    (first to last frame of ``xy`` f32[T, n, 2]) and its bearing to ``target`` at the first."""
    moved = xy[-1] - xy[0]
    to_target = np.asarray(target, np.float64)[None] - xy[0]
    norm = np.linalg.norm(moved, axis=1) * np.linalg.norm(to_target, axis=1)
    cos = np.sum(moved * to_target, axis=1) / np.where(norm > 0, norm, np.nan)
    return float(np.nanmean(cos)) if np.any(np.isfinite(cos)) else math.nan


def start_spread(task_config: dict) -> float:
    """The mean pair distance of the start formation a resolved ``[task]`` places the ants in (m)."""
    xy = ants_lib.cross_formation(task_config.get("spacing", 2.0))[: task_config.get("n_agents", 5)]
    return float(mean_pair_distance(xy))


def spread_ratio(xy: np.ndarray) -> float:
    """Mean pair distance at the last frame of ``xy`` f32[T, n, 2] over that at the first."""
    return float(mean_pair_distance(xy[-1]) / mean_pair_distance(xy[0]))


# -- plots -------------------------------------------------------------------------------
def figure(n_cols: int, width: float, height: float):
    """An Agg figure with ``n_cols`` axes side by side, no pyplot state: ``(fig, axes)``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * n_cols, height), dpi=110)
    FigureCanvasAgg(fig)
    return fig, [fig.add_subplot(1, n_cols, i + 1) for i in range(n_cols)]


def by_replication(rows: list[dict], key: str) -> tuple[list[int], np.ndarray]:
    """``(generations, f64[replications, generations])`` of one logged quantity (NaN where absent)."""
    gens = sorted({r["generation"] for r in rows})
    reps = sorted({r["replication"] for r in rows})
    table = np.full((len(reps), len(gens)), np.nan)
    col = {g: i for i, g in enumerate(gens)}
    row = {r: i for i, r in enumerate(reps)}
    for r in rows:
        v = r.get(key)
        table[row[r["replication"]], col[r["generation"]]] = np.nan if v is None else v
    return gens, table


def plot_generations(rows: list[dict], path: Path, title: str) -> Path:
    """Fig. 3 over the evolution: each component of the best and of the mean of a generation
    against the generation (line: mean over replications; band: their min..max)."""
    reps = sorted({r["replication"] for r in rows})
    fig, axes = figure(len(COMPONENTS), 3.4, 3.2)
    for ax, c in zip(axes, COMPONENTS):
        for which, color in (("best", "tab:red"), ("mean", "tab:blue")):
            gens, table = by_replication(rows, f"{which}/{c}")
            with warnings.catch_warnings():  # all-NaN columns: generations before a component was logged
                warnings.simplefilter("ignore", RuntimeWarning)
                lo, mid, hi = np.nanmin(table, 0), np.nanmean(table, 0), np.nanmax(table, 0)
            ax.plot(gens, mid, color=color, label=f"{which} of generation")
            ax.fill_between(gens, lo, hi, color=color, alpha=0.15, lw=0)
        ax.set_title(c)
        ax.set_xlabel("generation")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"fitness components, {title} ({len(reps)} replications; band = min..max)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    return Path(path)
