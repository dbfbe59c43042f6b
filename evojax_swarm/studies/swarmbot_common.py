"""What the swarm-bot studies (seeds 001 and 002) share: reading an evolution's
post-evaluation and last generation back from files, in the one run-directory format
and in the format of the committed runs made before it, and the post-evaluation table.

A study run directory of :mod:`.coordinated_motion` or :mod:`.hole_avoidance` holds the
evolution as a run directory of the one run loop under ``evolution/`` (``metrics.jsonl``,
``best_genome.npy`` f32[R, dim], ``post.jsonl`` of the scenario's ``[post]``, ...). The
runs committed before the one run loop (``benchmarks/results/swarmbot/``,
``benchmarks/results/hole_avoidance_h100/``) hold, at their top level,
``evolution.jsonl`` (one line per replication and generation, the same fields as
``metrics.jsonl``), ``best_genomes.npy``, ``posteval.jsonl`` (one line per replication:
``mean``, ``std``, ``min``, sometimes ``components``) and sometimes
``posteval_fitness.npy`` (f32[R, trials]); :func:`read_post` and
:func:`read_last_generation` read either, the one run loop's first.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from evojax_swarm.config import ConfigError
from evojax_swarm.io import metrics as metrics_io
from evojax_swarm.io.report import markdown_table

__all__ = [
    "EVOLUTION",
    "PostEvaluation",
    "read_post",
    "read_last_generation",
    "write_posteval_table",
    "canvas",
    "figure",
    "plain",
    "write_jsonl",
    "read_jsonl",
    "conditions_to_run",
]

#: the evolution's run directory inside a study run directory
EVOLUTION = "evolution"


@dataclasses.dataclass(frozen=True)
class PostEvaluation:
    """Each replication's post-evaluated genome, as the files give it."""

    means: np.ndarray  # f64[R]: mean fitness over the post-evaluation's trials
    trials: np.ndarray | None  # f64[R, n]: every trial's fitness, where the files keep it
    during_evolution: np.ndarray | None  # f64[R]: the same genome's fitness in evolution (its trials there)
    components: dict[str, np.ndarray]  # name -> f64[R]: mean fitness components
    n_trials: int
    source: str  # the file read


def read_jsonl(path: Path) -> list[dict]:
    return metrics_io.read_metrics(path) if Path(path).exists() else []


def plain(x):
    """JSON-ready: numpy scalars and arrays to Python, non-finite floats to None."""
    if isinstance(x, dict):
        return {k: plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, (np.generic, np.ndarray)):
        x = np.asarray(x)
        return plain(x.item()) if x.ndim == 0 else plain(x.tolist())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_jsonl(path: Path, records: list[dict]) -> Path:
    tmp = Path(path).with_name(Path(path).name + ".tmp")
    with open(tmp, "w") as f:
        for r in records:
            f.write(json.dumps(plain(r)) + "\n")
    tmp.replace(path)
    return Path(path)


def _by_replication(rows: list[dict]) -> list[dict]:
    return sorted(rows, key=lambda r: r.get("replication", 0))


def read_post(out_dir: Path) -> PostEvaluation | None:
    """The post-evaluation of a study run directory (``evolution/post.jsonl``), or of a
    committed run of the old layout (``posteval.jsonl``); None if neither is there."""
    out_dir = Path(out_dir)
    rows = _by_replication(read_jsonl(out_dir / EVOLUTION / "post.jsonl"))
    if rows:
        trials = np.asarray([r["post_fitness"] for r in rows], np.float64)
        comps = {k[len("post_"):]: np.asarray([r[k] for r in rows], np.float64)
                 for k in rows[0] if k.startswith("post_") and k not in ("post_fitness", "post_fitness_mean",
                                                                          "post_fitness_std")}  # fmt: skip
        return PostEvaluation(
            means=np.asarray([r["post_fitness_mean"] for r in rows], np.float64), trials=trials,
            during_evolution=np.asarray([r["fitness_during_evolution"] for r in rows], np.float64),
            components=comps, n_trials=int(rows[0]["episodes"]), source=f"{EVOLUTION}/post.jsonl")  # fmt: skip
    rows = _by_replication(read_jsonl(out_dir / "posteval.jsonl"))
    if not rows:
        return None
    means = np.asarray([r["mean"] for r in rows], np.float64)
    trials = None
    if (out_dir / "posteval_fitness.npy").exists():
        trials = np.asarray(np.load(out_dir / "posteval_fitness.npy"), np.float64)
        if trials.shape[0] != len(rows) or not np.allclose(trials.mean(axis=1), means, rtol=1e-5, atol=1e-6):
            trials = None  # not the trials of these means
    last = read_last_generation(out_dir)
    during = last.get("best_so_far") if last else None
    names = rows[0].get("components", {})
    comps = {k: np.asarray([r["components"][k] for r in rows], np.float64) for k in names}
    return PostEvaluation(means=means, trials=trials, during_evolution=during, components=comps,
                          n_trials=int(rows[0]["n_trials"]), source="posteval.jsonl")  # fmt: skip


def read_last_generation(out_dir: Path) -> dict[str, np.ndarray]:
    """Every replication's row of its last generation ({field: f64[R]}, plus ``generation``):
    ``evolution/metrics.jsonl`` of a study run directory, or ``evolution.jsonl`` of the old
    layout; {} if neither is there."""
    out_dir = Path(out_dir)
    rows = read_jsonl(out_dir / EVOLUTION / "metrics.jsonl") or read_jsonl(out_dir / "evolution.jsonl")
    if not rows:
        return {}
    last: dict[int, dict] = {}
    for r in rows:
        rep = int(r.get("replication", 0))
        if rep not in last or r["generation"] >= last[rep]["generation"]:
            last[rep] = r
    reps = [last[k] for k in sorted(last)]
    keys = [k for k in reps[0] if isinstance(reps[0][k], (int, float)) and not isinstance(reps[0][k], bool)]
    return {k: np.asarray([r.get(k, math.nan) for r in reps], np.float64) for k in keys}


def canvas(width: float, height: float):
    """A bare Agg figure of ``width`` x ``height`` inches (no pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def figure(n_cols: int = 1, width: float = 6.0, height: float = 4.0):
    """An Agg figure with ``n_cols`` axes side by side: ``(fig, axes)``."""
    fig = canvas(width * n_cols, height)
    return fig, [fig.add_subplot(1, n_cols, i + 1) for i in range(n_cols)]


def write_posteval_table(out_dir: Path, post: PostEvaluation, paper: tuple[float, float], paper_text: str,
                         what: str) -> None:
    """``posteval.md`` (one row per replication, the paper's range beside) and
    ``posteval.png`` (each replication's trials, the paper's range shaded)."""
    out_dir = Path(out_dir)
    rows = []
    for i, m in enumerate(post.means):
        std = float(post.trials[i].std()) if post.trials is not None else math.nan
        worst = float(post.trials[i].min()) if post.trials is not None else math.nan
        during = float(post.during_evolution[i]) if post.during_evolution is not None else math.nan
        rows.append([i, float(m), std, worst, during, *(float(c[i]) for c in post.components.values())])
    table = markdown_table(["replication", "mean fitness", "std", "worst trial", "in evolution",
                            *post.components], rows)  # fmt: skip
    lo, hi = paper
    notes = (f"{what}: {len(post.means)} genomes, each over {post.n_trials} trials: means in "
             f"[{post.means.min():.3f}, {post.means.max():.3f}] (paper, {paper_text}: [{lo:g}, {hi:g}]). "
             f"Read from {post.source}; 'in evolution': its fitness over its trials in evolution.")  # fmt: skip
    (out_dir / "posteval.md").write_text(table + "\n\n" + notes + "\n")
    fig, (ax,) = figure()
    if post.trials is not None:
        ax.boxplot(list(post.trials), showfliers=True)
    else:
        ax.plot(np.arange(1, len(post.means) + 1), post.means, "o")
    ax.axhspan(lo, hi, color="tab:green", alpha=0.15, label=f"paper: range of the means ({paper_text})")
    ax.set_xlabel("replication")
    ax.set_ylabel(f"fitness over {post.n_trials} trials")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / "posteval.png", dpi=110)


def conditions_to_run(out_dir: Path, run: list[str], conditions: dict, records: list[dict], resume: bool,
                      progress=print) -> tuple[list[str], dict]:
    """The generalization conditions of ``run`` not in ``records`` yet, and the kept trial
    paths (``generalization_paths.npz`` with ``resume``). An unknown condition is a
    one-line ConfigError."""
    unknown = [c for c in run if c not in conditions]
    if unknown:
        raise ConfigError(f"generalization: unknown conditions {unknown} (known: {', '.join(conditions)})")
    paths_file = Path(out_dir) / "generalization_paths.npz"
    paths = dict(np.load(paths_file)) if resume and paths_file.exists() else {}
    done = {r["condition"] for r in records}
    for name in run:
        if name in done:
            progress(f"generalization: {name}: done, kept")
    return [name for name in run if name not in done], paths
