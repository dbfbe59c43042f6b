"""Pictures of a run: the fitness curve."""

from __future__ import annotations

import math
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["fitness_curve"]


def _num(v):
    if isinstance(v, str):
        return float(v)
    return math.nan if v is None else float(v)


def fitness_curve(rows: list[dict], path: str | os.PathLike, title: str = "") -> Path:
    """Best, mean (with std band) and best-so-far fitness against generation."""
    path = Path(path)
    gen = [r["generation"] for r in rows]
    best = [_num(r["fitness_best"]) for r in rows]
    mean = [_num(r["fitness_mean"]) for r in rows]
    std = [_num(r["fitness_std"]) for r in rows]
    so_far = [_num(r["best_so_far"]) for r in rows]
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    ax.plot(gen, mean, color="tab:blue", label="population mean")
    ax.plot(gen, best, color="tab:orange", label="generation best")
    ax.plot(gen, so_far, color="k", ls="--", lw=1, label="strategy's best")
    if rows and "mean/true" in rows[0]:
        ax.plot(gen, [_num(r["best/true"]) for r in rows], color="tab:green", lw=1,
                label="noise-free value of generation best")
    finite = [abs(v) for v in best + mean + so_far if math.isfinite(v) and v != 0]
    if finite and max(finite) / min(finite) > 1e3:  # spans decades: show them all
        ax.set_yscale("symlog", linthresh=max(min(abs(v) for v in so_far if math.isfinite(v)) or 1.0, 1e-6))
    else:  # a std band is only meaningful on a linear axis
        ax.fill_between(gen, [m - s for m, s in zip(mean, std)], [m + s for m, s in zip(mean, std)],
                        color="tab:blue", alpha=0.15, lw=0)
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness")
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    os.replace(tmp, path)
    return path
