"""Environments of the brax interface as tasks: ``task.name = "brax:ant"``.

A policy (:mod:`evojax_swarm.policies`) controls one robot of a single-agent
reinforcement-learning environment and is scored by its episode return, as in
neuroevolution on MuJoCo locomotion (Salimans et al. 2017, "Evolution strategies as a
scalable alternative to reinforcement learning": OpenAI-ES on MuJoCo's ant and
humanoid; brax's own ``brax.training.agents.es``). Tested with brax 0.14.2 on its
MuJoCo MJX pipeline (mujoco and mujoco-mjx 4.1.0).

The environment is duck-typed on brax's ``Env`` interface, so any object with

- ``reset(key) -> state`` and ``step(state, action: f32[action_size]) -> state``, pure
  and traceable, ``state`` a pytree with ``.obs: f32[observation_size]``,
  ``.reward: f32[]`` and ``.done: f32[]`` (brax's ``State``);
- ``action_size`` (an int; the observation size is read from the shape of ``reset``'s
  ``obs``)

can stand in for brax's (:class:`EnvTask`; the tests use a tiny one of their own). The
``brax`` namespace of ``TASKS`` builds brax's registered environments
(``brax.envs.get_environment(name, backend="mjx")``) on demand (:class:`BraxTask`);
brax is imported only then.

One episode is our episode loop (:func:`evojax_swarm.tasks.rollout.rollout`):
``n_steps`` control steps; at each the policy maps the observation to an action,
which is held for ``action_repeat`` environment steps (brax's ``action_repeat``: the
rewards of the repeated steps are summed), so an episode is ``n_steps *
action_repeat`` environment steps. Fitness is the return, the summed reward, masked
after ``done``: the step that raises ``done`` still counts (its reward is the one the
environment gave for reaching that state, as brax's ES and PPO count it), every later
step counts nothing. The episode runs in lock-step to the end (a masked scan, never
an early exit); what the environment does after ``done`` (brax's raw environments go
on simulating) only costs time. Components: ``return`` (the fitness) and ``steps``,
the environment steps up to and including the one that raised ``done``, so that
``budget_eval_steps`` counts the environment steps that scored.

Assumptions, with why:

- the policy sees the environment's observation as it is: no running observation
  normalization (Salimans et al. and brax's ES use one), since our policies are pure
  functions of one step and such statistics would have to live in the optimizer's state;
- the default policy is an MLP with ``tanh`` outputs: brax's locomotion actions live in
  ``[-1, 1]`` (the models' ``ctrlrange``), and actions are clipped to it as well so a
  linear-output policy cannot pay brax's control cost for torque the motors never
  apply;
- one robot per episode (``n_agents = 1``, homogeneous teams of one): the brax
  environments are single-agent;
- the environment's own randomness comes from the reset key only (brax's ``step``
  takes no key); trials differ by their reset keys.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp

from evojax_swarm import struct
from evojax_swarm.tasks.base import TASKS
from evojax_swarm.tasks.rollout import EpisodeTask

Array = jax.Array

__all__ = ["EnvTask", "BraxTask", "EnvWorld", "brax_task_factory", "BRAX_EXTRA"]

#: the pip extra that brings brax
BRAX_EXTRA = "brax"


@struct.dataclass
class EnvWorld:
    """env_state: the environment's state pytree (``.obs``, ``.reward``, ``.done``);
    alive: bool[], no ``done`` raised yet; reward: f32[], the masked reward of the last
    control step (summed over its action repeats); steps: i32[], environment steps that
    scored so far."""

    env_state: Any
    alive: Array
    reward: Array
    steps: Array


@dataclasses.dataclass(frozen=True)
class EnvTask(EpisodeTask):
    """A policy evolved on one environment of the brax interface (see module docstring).

    ``env`` is the environment object (hashable: brax's hash by identity), ``n_steps``
    the control steps per episode, ``action_repeat`` the environment steps each action
    is held for.
    """

    env: Any = None
    n_steps: int = 1000
    action_repeat: int = 1
    # a brax environment holds one robot: not scenario keys
    n_agents: int = dataclasses.field(default=1, init=False)
    heterogeneous: bool = dataclasses.field(default=False, init=False)

    default_policy = ("mlp", {"n_hidden": 32, "hidden_activation": "tanh", "output_activation": "tanh"})

    def __post_init__(self):
        if self.env is None:
            raise ValueError("env is required (an object with reset, step and action_size)")
        if self.action_repeat < 1:
            raise ValueError(f"action_repeat must be >= 1, got {self.action_repeat}")
        super().__post_init__()

    # -- structure -------------------------------------------------------------
    @property
    def obs_dim(self) -> int:
        return _observation_size(self.env)

    @property
    def act_dim(self) -> int:
        return int(self.env.action_size)

    @property
    def episode_steps(self) -> int | None:
        return None  # episodes end at ``done``: the ``steps`` component counts them

    # -- the episode --------------------------------------------------------------
    def reset(self, key: Array) -> EnvWorld:
        env_state = self.env.reset(key)
        return EnvWorld(env_state=env_state, alive=jnp.ones((), bool),
                        reward=jnp.zeros((), jnp.float32), steps=jnp.zeros((), jnp.int32))  # fmt: skip

    def observe(self, key: Array, world: EnvWorld) -> Array:
        del key
        return jnp.asarray(world.env_state.obs, jnp.float32)[None]  # f32[1, obs]

    def act(self, key: Array, world: EnvWorld, thetas: Array, obs: Array) -> Array:
        return jnp.clip(super().act(key, world, thetas, obs), -1.0, 1.0)

    def step(self, key: Array, world: EnvWorld, actions: Array) -> EnvWorld:
        del key
        action = actions[0]

        def env_step(carry, _):
            env_state, alive, reward, steps = carry
            env_state = self.env.step(env_state, action)
            # where, not a product: a diverged (NaN) step after done must not leak in
            reward = reward + jnp.where(alive, env_state.reward, 0.0)
            steps = steps + alive.astype(jnp.int32)
            alive = alive & (env_state.done == 0)
            return (env_state, alive, reward, steps), None

        carry = (world.env_state, world.alive, jnp.zeros((), jnp.float32), world.steps)
        (env_state, alive, reward, steps), _ = jax.lax.scan(env_step, carry, None, length=self.action_repeat)
        return EnvWorld(env_state=env_state, alive=alive, reward=reward, steps=steps)

    def init_score(self, world: EnvWorld) -> Array:
        return jnp.zeros((), jnp.float32)

    def score(self, score: Array, world: EnvWorld, new_world: EnvWorld, actions: Array) -> Array:
        return score + new_world.reward

    def finalize(self, score: Array, world: EnvWorld) -> tuple[Array, dict]:
        steps = world.steps.astype(jnp.float32)
        return score[None], {"return": score[None], "steps": steps[None]}


@dataclasses.dataclass(frozen=True)
class BraxTask(EnvTask):
    """A registered brax environment on the MJX pipeline (``env_name``, a class
    attribute of each ``brax:<env>`` factory)."""

    # derived from the class, so left out of eq and hash: equal tasks share compiles
    env: Any = dataclasses.field(default=None, init=False, repr=False, compare=False)

    env_name = "ant"

    def __post_init__(self):
        object.__setattr__(self, "env", _brax_env(self.env_name))
        super().__post_init__()


@functools.lru_cache(maxsize=64)
def _observation_size(env) -> int:
    """The length of ``reset``'s observation, from its shape alone (traced, never run):
    brax's ``observation_size`` property runs a whole reset eagerly, op by op."""
    obs = jax.eval_shape(env.reset, jax.random.key(0)).obs
    if len(obs.shape) != 1:
        raise ValueError(f"the environment's observation must be a vector, got shape {obs.shape}")
    return int(obs.shape[0])


@functools.lru_cache(maxsize=None)
def _brax_env(name: str):
    """One environment object per name, so that equal tasks hash alike. Always brax's
    MJX pipeline: its others ("generalized", "positional", "spring") read
    ``MjModel.geom_solmix``, which mujoco 4 no longer has."""
    from brax import envs

    return envs.get_environment(name, backend="mjx")


def _brax_names() -> list[str]:
    from brax import envs

    return sorted(envs._envs)  # brax's registry (register_environment fills it); no public listing


@functools.lru_cache(maxsize=None)
def brax_task_factory(name: str) -> type[BraxTask]:
    """The ``brax:<name>`` factory: a BraxTask subclass whose fields are the [task] keys."""
    try:
        import brax.envs  # noqa: F401
    except ImportError:
        raise LookupError(f"task 'brax:{name}' needs brax: pip install 'evojax_swarm[{BRAX_EXTRA}]'") from None
    except Exception as e:  # an installed brax (or its flax) that does not import with this jax
        first = str(e).splitlines()[0] if str(e) else ""
        raise LookupError(f"task 'brax:{name}': brax does not import ({type(e).__name__}: {first})") from None
    known = _brax_names()
    if name not in known:
        raise LookupError(f"unknown brax environment {name!r} (known: {', '.join(known)})")
    cls_name = f"Brax_{name}"
    return type(cls_name, (BraxTask,), {"env_name": name, "name": f"brax:{name}", "__module__": __name__,
                                        "__qualname__": cls_name})  # fmt: skip


TASKS.register_namespace("brax", brax_task_factory)
