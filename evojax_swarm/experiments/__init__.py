"""The experiments of Ben Zion et al. (2023), one module per experiment.

Each module has ``run(out_dir, profile="default", overrides=(), progress=print)``
that simulates, writes ``<stem>.jsonl``, ``<stem>.md`` (our numbers beside the
paper's) and ``<stem>.png`` under ``out_dir``, and returns a dict with the paths.
Their parameters are ``scenarios/morphobots/<name>.toml``. The command line is
``python benchmarks/morphobots.py {wall,transport,phototaxis,scaling,social,evolved,all}``.
"""

import importlib

#: experiment name -> module (imported on demand: each pulls in its own pieces)
EXPERIMENTS = {}

__all__ = ["EXPERIMENTS", "get"]


def get(name: str):
    """The module of experiment ``name``."""
    try:
        return importlib.import_module(EXPERIMENTS[name])
    except KeyError:
        raise KeyError(f"unknown experiment {name!r} (known: {', '.join(EXPERIMENTS)})") from None
