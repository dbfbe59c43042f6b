"""Tasks: one module per task, registered by name in ``TASKS``."""

from evojax_swarm.tasks.base import TASKS, Evaluation, Evaluator, make_task, post_evaluate, register_task
from evojax_swarm.tasks import functions  # noqa: F401  (registers sphere, rastrigin, rosenbrock)
from evojax_swarm.tasks import morphobots  # noqa: F401  (registers phototaxis)
from evojax_swarm.tasks import khepera  # noqa: F401  (registers khepera_obstacle_avoidance)
from evojax_swarm.tasks import khepera_aggregation  # noqa: F401  (registers khepera_aggregation)
from evojax_swarm.tasks import khepera_homing  # noqa: F401  (registers khepera_homing)
from evojax_swarm.tasks import coordinated_motion  # noqa: F401  (registers coordinated_motion; loads mujoco.mjx)
from evojax_swarm.tasks import ant_aggregation  # noqa: F401  (registers ant_aggregation)
from evojax_swarm.tasks import hole_avoidance  # noqa: F401  (registers hole_avoidance)
from evojax_swarm.tasks import brax_env  # noqa: F401  (registers the brax:<env> namespace; imports brax on demand)

__all__ = ["TASKS", "Evaluation", "Evaluator", "make_task", "post_evaluate", "register_task"]
