"""evojax_swarm: evolve controllers for robot swarms, one compiled XLA function per generation.

    from evojax_swarm import Trainer, STRATEGIES, TASKS, make_strategy, make_task
    task = make_task("rastrigin", dim=10)
    strategy = make_strategy("openai_es", dim=10)
    trainer = Trainer(strategy, task, n_trials=1)
    state, history = trainer.run(trainer.init(jax.random.key(0)), 100)
"""

from evojax_swarm.physics import mjx as _mjx  # noqa: F401  (first: it silences mujoco-mjx's two warp lines)
from evojax_swarm.policies import POLICIES, make_policy
from evojax_swarm.strategies import STRATEGIES, Strategy, make_strategy, register_strategy
from evojax_swarm.tasks import TASKS, Evaluation, Evaluator, make_task, register_task
from evojax_swarm.trainer import Trainer, TrainState

__version__ = "0.1.0"

__all__ = [
    "Trainer",
    "TrainState",
    "STRATEGIES",
    "TASKS",
    "POLICIES",
    "Strategy",
    "Evaluator",
    "Evaluation",
    "make_strategy",
    "make_task",
    "make_policy",
    "register_strategy",
    "register_task",
]
