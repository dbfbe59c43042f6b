"""The task side of the trainer: an *evaluator* scores candidate teams.

An evaluator turns decoded parameter vectors into fitness for one trial::

    evaluation = evaluator.evaluate(key, thetas)   # thetas: f32[team_size, dim]
    evaluation.fitness     # f32[team_size], maximized
    evaluation.components  # dict name -> f32[team_size], logged per generation
    evaluation.aux         # dict of extra per-trial outputs (e.g. "neighbours")

``team_size`` is how many population members share one episode: 1 for the
homogeneous swarm-bot / ant-swarm setting (the task clones the genome onto every
robot itself), N for heterogeneous teams (each robot carries a different member).
The trainer ``vmap``s ``evaluate`` over trials and teams; an evaluator is written
for one trial of one team.

Robot tasks (reset/step/observe, DESIGN.md) are turned into evaluators by
``evojax_swarm.rollout``; the optimizer benchmark functions implement it directly.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, ClassVar

import jax

from evojax_swarm import struct

Array = jax.Array

__all__ = ["Evaluation", "Evaluator", "TASKS", "register_task", "make_task"]


@struct.dataclass
class Evaluation:
    fitness: Array  # f32[team_size]
    components: dict  # name -> f32[team_size]
    aux: dict = struct.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class Evaluator:
    """Base class of evaluators: frozen, hashable structure; static under jit."""

    name: ClassVar[str] = "evaluator"

    @property
    def dim(self) -> int:  # pragma: no cover - abstract
        raise NotImplementedError("abstract")

    @property
    def team_size(self) -> int:
        return 1

    def evaluate(self, key: Array, thetas: Array) -> Evaluation:  # pragma: no cover - abstract
        raise NotImplementedError("abstract")


TASKS: dict[str, Callable[..., Evaluator]] = {}


def register_task(name: str):
    def deco(factory):
        if name in TASKS:
            raise ValueError(f"task {name!r} registered twice")
        TASKS[name] = factory
        if isinstance(factory, type):
            factory.name = name
        return factory

    return deco


def make_task(name: str, **config: Any) -> Evaluator:
    try:
        factory = TASKS[name]
    except KeyError:
        raise KeyError(f"unknown task {name!r} (known: {', '.join(sorted(TASKS))})") from None
    return factory(**config)
