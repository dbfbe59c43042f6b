"""Result writers the swarm-bot experiment (:mod:`evojax_swarm.experiments.swarmbot`) still
uses: JSON lines, a markdown table, a PNG.

The Morphobot experiments that shared this module are studies now
(:mod:`evojax_swarm.studies.morphobots_common` and the ``morphobots_*`` studies); this
module goes when the swarm-bot experiment is ported too.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import jax
import numpy as np

from evojax_swarm.io.report import device_label, markdown_table

__all__ = ["device_label", "markdown_table", "write_results", "figure"]


def write_results(out_dir, stem: str, records: list[dict], table: str, fig=None, notes: str = "") -> dict:
    """``<stem>.jsonl`` (one line per record), ``<stem>.md`` (the table and notes) and
    ``<stem>.png`` (``fig``) under ``out_dir``; prints the table. Returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"jsonl": out / f"{stem}.jsonl", "table": out / f"{stem}.md"}
    with open(paths["jsonl"], "w") as f:
        for r in records:
            f.write(json.dumps(_plain(r)) + "\n")
    text = table + ("\n\n" + notes.strip() + "\n" if notes else "\n")
    paths["table"].write_text(text)
    if fig is not None:
        paths["png"] = out / f"{stem}.png"
        fig.savefig(paths["png"], dpi=110)
    print(f"\n== {stem} ==\n{text}")
    return {k: str(v) for k, v in paths.items()}


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.generic, np.ndarray, jax.Array)):
        x = np.asarray(x)
        return x.item() if x.ndim == 0 else x.tolist()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def figure(n_cols: int = 2, width: float = 5.5, height: float = 4.5):
    """A bare Agg figure with ``n_cols`` axes side by side: ``(fig, axes)``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * n_cols, height))
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(1, n_cols, i + 1) for i in range(n_cols)]
    return fig, axes
