"""One episode of one candidate team: a ``lax.scan`` over control steps.

Robot tasks subclass :class:`EpisodeTask` and write the physics and the fitness for
*one* world; the episode loop, the genome -> robot mapping and the evaluator
contract of :mod:`evojax_swarm.tasks.base` come from here::

    @register_task("my_task")
    @dataclasses.dataclass(frozen=True)
    class MyTask(EpisodeTask):
        n_agents: int = 4
        n_steps: int = 150
        def reset(self, key): ...                        -> world
        def observe(self, key, world): ...               -> f32[n_agents, obs_dim]
        def step(self, key, world, actions): ...         -> world
        def init_score(self, world): ...                 -> score pytree
        def score(self, score, world, new_world, actions): ... -> score (once per step)
        def finalize(self, score, world): ...            -> (f32[team_size], {name: f32[team_size]})
        def record(self, key, theta): ...                -> {name: np.ndarray} for pictures (optional)

Episodes have a fixed length; a task that ends early (a robot falls) keeps an
``alive`` flag in its world and stops scoring when it drops: a masked scan, never
an early exit, so every episode of a batch runs in lock-step.

Team mapping (DESIGN.md): ``team_size == 1`` is *homogeneous* — the one genome is
cloned on every robot; ``team_size == n_agents`` is *heterogeneous* — robot i
carries candidate i of the team.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from evojax_swarm.policies import Policy, make_policy
from evojax_swarm.ranges import Range
from evojax_swarm.tasks.base import Evaluation, Evaluator

Array = jax.Array

__all__ = ["EpisodeTask", "rollout"]


@dataclasses.dataclass(frozen=True)
class EpisodeTask(Evaluator):
    """Base of robot tasks. ``policy`` is a Policy, or ``(name, kwargs)`` from a scenario."""

    policy: Any = None
    n_agents: int = 1
    n_steps: int = 100
    heterogeneous: bool = False

    #: policy fields the task sets itself (the scenario must not)
    policy_fixes = ("n_inputs", "n_outputs")
    #: default policy when the scenario names none: (name, kwargs)
    default_policy = ("perceptron", {})

    #: at most 2^20 robots and 10^6 control steps an episode: beyond is a typo, not a study
    ranges = {
        "n_agents": Range(lo=1, hi=2**20),
        "n_steps": Range(lo=1, hi=10**6),
    }

    def __post_init__(self):
        if self.n_agents < 1:
            raise ValueError(f"n_agents must be >= 1, got {self.n_agents}")
        if self.n_steps < 1:
            raise ValueError(f"n_steps must be >= 1, got {self.n_steps}")
        policy = self.policy if self.policy is not None else self.default_policy
        if not isinstance(policy, Policy):
            name, kwargs = policy
            policy = make_policy(name, n_inputs=self.obs_dim, n_outputs=self.act_dim, **kwargs)
            object.__setattr__(self, "policy", policy)
        if policy.n_inputs != self.obs_dim or policy.n_outputs != self.act_dim:
            raise ValueError(
                f"policy maps {policy.n_inputs} -> {policy.n_outputs}, the task needs {self.obs_dim} -> {self.act_dim}"
            )

    @property
    def episode_steps(self) -> int | None:
        return self.n_steps  # an episode that ends early reports a "steps" component instead

    # -- what a task defines ----------------------------------------------------
    @property
    def obs_dim(self) -> int:  # pragma: no cover - abstract
        raise NotImplementedError("abstract")

    @property
    def act_dim(self) -> int:  # pragma: no cover - abstract
        raise NotImplementedError("abstract")

    def reset(self, key: Array) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError("abstract")

    def observe(self, key: Array, world: Any) -> Array:  # pragma: no cover - abstract
        raise NotImplementedError("abstract")

    def step(self, key: Array, world: Any, actions: Array) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError("abstract")

    def init_score(self, world: Any) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError("abstract")

    def score(self, score: Any, world: Any, new_world: Any, actions: Array) -> Any:  # pragma: no cover
        raise NotImplementedError("abstract")

    def finalize(self, score: Any, world: Any) -> tuple[Array, dict]:  # pragma: no cover - abstract
        raise NotImplementedError("abstract")

    def act(self, key: Array, world: Any, thetas: Array, obs: Array) -> Array:
        """Observations -> actions for every robot; override to add actuator noise."""
        return jax.vmap(self.policy.apply)(thetas, obs)

    # -- the evaluator contract ---------------------------------------------------
    @property
    def dim(self) -> int:
        return self.policy.n_params

    @property
    def team_size(self) -> int:
        return self.n_agents if self.heterogeneous else 1

    def robot_params(self, thetas: Array) -> Array:
        """f32[team_size, dim] -> f32[n_agents, dim]: the genome each robot runs."""
        if self.heterogeneous:
            return thetas
        return jnp.broadcast_to(thetas[0], (self.n_agents, thetas.shape[-1]))

    def evaluate(self, key: Array, thetas: Array) -> Evaluation:
        fitness, components, _ = rollout(self, key, thetas)
        return Evaluation(fitness=fitness, components=components)


def rollout(task: EpisodeTask, key: Array, thetas: Array, record_every: int = 0, record=None):
    """Run one episode. Returns (fitness, components, trajectory or None).

    ``record_every > 0`` also returns the world every ``record_every`` steps
    (a pytree with a leading time axis), for pictures and replays; ``record`` maps
    the world to what is kept (default: all of it), so that long or batched
    recordings store only what they analyse.
    """
    k_reset, k_run = jax.random.split(key)
    world = task.reset(k_reset)
    robot_params = task.robot_params(thetas)

    def body(carry, step_key):
        world, score = carry
        k_obs, k_act, k_step = jax.random.split(step_key, 3)
        obs = task.observe(k_obs, world)
        actions = task.act(k_act, world, robot_params, obs)
        new_world = task.step(k_step, world, actions)
        score = task.score(score, world, new_world, actions)
        return (new_world, score), None

    keys = jax.random.split(k_run, task.n_steps)
    carry = (world, task.init_score(world))
    if record_every > 0:
        if task.n_steps % record_every:
            raise ValueError(f"record_every {record_every} must divide n_steps {task.n_steps}")
        keys = keys.reshape(task.n_steps // record_every, record_every)

        def outer(carry, block):
            carry, _ = jax.lax.scan(body, carry, block)
            return carry, carry[0] if record is None else record(carry[0])

        (world, score), trajectory = jax.lax.scan(outer, carry, keys)
    else:
        (world, score), _ = jax.lax.scan(body, carry, keys)
        trajectory = None
    fitness, components = task.finalize(score, world)
    return fitness, components, trajectory
