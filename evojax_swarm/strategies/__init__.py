"""Optimizers, one module per family, registered by name in ``STRATEGIES``."""

from evojax_swarm.strategies.base import (
    STRATEGIES,
    Strategy,
    make_strategy,
    register_strategy,
    sanitize_fitness,
)

# Importing the modules registers them.
from evojax_swarm.strategies import ga, noise_resistant_ga, pso, noise_resistant_pso, openai_es  # noqa: E402,F401
from evojax_swarm.strategies import evosax_adapter  # noqa: E402

STRATEGIES.register_namespace("evosax", evosax_adapter.resolve)  # evosax is imported on first use

__all__ = ["STRATEGIES", "Strategy", "make_strategy", "register_strategy", "sanitize_fitness"]
