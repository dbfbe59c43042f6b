"""Tracking sinks: the scalars of ``metrics.jsonl``, mirrored to an experiment tracker.

    sinks = make_sinks(["tensorboard"], run_dir)     # run_dir/tensorboard/events.out.tfevents...
    experiment.run(exp, run_dir, sinks=sinks)
    close_sinks(sinks)

A sink receives exactly the rows the run loop appends to ``metrics.jsonl`` (one per
generation, and per replication), after they are written, and writes every numeric
field of them as a scalar at step ``generation``; ``metrics.jsonl`` is the same with
or without sinks. With replications each one is its own series,
``replication_<r>/<field>``. A tracker whose package is missing is a
:class:`SinkError` naming the extra that installs it.

Weights & Biases is not offered: its offline mode still pulls the whole client in;
``tensorboard --logdir runs/`` reads what this writes, and so does W&B's own
``wandb sync --sync-tensorboard``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Protocol

import numpy as np

__all__ = ["Sink", "SinkError", "TensorBoardSink", "SINKS", "check_sinks", "make_sinks", "close_sinks"]


class SinkError(Exception):
    """A sink that cannot be made (an unknown name, a missing package): one line."""


class Sink(Protocol):
    def append(self, rows: dict[str, np.ndarray]) -> None:
        """Rows as :meth:`~evojax_swarm.io.metrics.MetricsLog.append` takes them: name -> [n]."""

    def close(self) -> None: ...


#: fields of a metrics row that index it rather than measure something
_INDEX_FIELDS = ("generation", "replication")


class TensorBoardSink:
    """TensorBoard event files through tensorboardX, in ``log_dir``."""

    @staticmethod
    def check() -> None:
        """SinkError (one line, naming the extra) when tensorboardX is missing."""
        try:
            import tensorboardX  # noqa: F401
        except ImportError:
            raise SinkError("--log tensorboard needs tensorboardX: pip install 'evojax_swarm[tensorboard]' "
                            "(or pip install tensorboardX)") from None  # fmt: skip

    def __init__(self, log_dir: str | os.PathLike):
        self.check()
        from tensorboardX import SummaryWriter

        self.log_dir = Path(log_dir)
        self._writer = SummaryWriter(logdir=str(self.log_dir), flush_secs=10)

    def append(self, rows: dict[str, np.ndarray]) -> None:
        if not rows:
            return
        generation = np.asarray(rows["generation"])
        replication = rows.get("replication")
        for i in range(len(generation)):
            prefix = "" if replication is None else f"replication_{int(replication[i])}/"
            for name, values in rows.items():
                if name in _INDEX_FIELDS:
                    continue
                value = np.asarray(values[i])
                if value.ndim or not (np.issubdtype(value.dtype, np.number) or value.dtype == bool):
                    continue
                self._writer.add_scalar(prefix + name, float(value), global_step=int(generation[i]))

    def close(self) -> None:
        self._writer.close()


#: ``--log NAME`` -> the sink's class and the subdirectory of the run directory it writes
SINKS = {"tensorboard": (TensorBoardSink, "tensorboard")}


def check_sinks(names) -> None:
    """:class:`SinkError` for an unknown tracker or a missing package; writes nothing."""
    for name in names or ():
        if name not in SINKS:
            raise SinkError(f"--log {name!r}: unknown tracker (known: {', '.join(sorted(SINKS))})")
        SINKS[name][0].check()


def make_sinks(names, out_dir: str | os.PathLike) -> list[Sink]:
    """One sink per name (``SINKS``), writing under ``out_dir``; :class:`SinkError` first if one cannot be."""
    check_sinks(names)
    return [SINKS[name][0](Path(out_dir) / SINKS[name][1]) for name in names or ()]


def close_sinks(sinks) -> None:
    for sink in sinks:
        sink.close()
