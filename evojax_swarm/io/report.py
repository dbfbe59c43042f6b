"""Reports: the device a result was measured on, and markdown tables of results."""

from __future__ import annotations

import math
from typing import Any, Sequence

import jax

__all__ = ["device_label", "markdown_table"]


def device_label() -> str:
    """``platform:device_kind`` of the first device, e.g. ``gpu:NVIDIA_H100_80GB_HBM3`` or ``cpu:cpu``."""
    d = jax.devices()[0]
    return f"{d.platform}:{getattr(d, 'device_kind', 'unknown')}".replace(" ", "_")


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    def cell(v):
        if isinstance(v, float):
            if math.isnan(v):
                return "–"
            return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.0f}"
        return str(v)

    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)
