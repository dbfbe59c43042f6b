"""``metrics.jsonl``: one JSON object per generation, deterministic (no wall-clock fields)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

__all__ = ["MetricsLog", "read_metrics"]


def _py(value):
    value = np.asarray(value).item()
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return value


class MetricsLog:
    """Append-only JSON-lines log; ``truncate(g)`` drops lines past generation g (resume)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def append(self, history: dict[str, np.ndarray]) -> None:
        if not history:
            return
        n = len(next(iter(history.values())))
        with open(self.path, "a") as f:
            for i in range(n):
                f.write(json.dumps({k: _py(v[i]) for k, v in history.items()}) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def truncate(self, generation: int) -> None:
        if not self.path.exists():
            return
        kept = [r for r in read_metrics(self.path) if r["generation"] <= generation]
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "w") as f:
            for r in kept:
                f.write(json.dumps(r) + "\n")
        os.replace(tmp, self.path)


def read_metrics(path: str | os.PathLike) -> list[dict]:
    rows = []
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                break  # a line torn by a kill: everything before it is intact
    return rows
