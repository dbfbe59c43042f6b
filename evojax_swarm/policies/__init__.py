"""Controllers: a flat parameter vector <-> ``apply(params, obs) -> action`` for one agent.

Written for one agent; the task ``vmap``s over robots. ``n_params`` is the genome
length the strategy searches over.

- ``perceptron``: inputs + bias -> outputs through a logistic sigmoid (Baldassarre
  et al. 2006, eq. 1; Trianni et al. hole avoidance), optionally linear outputs.
- ``mlp``: inputs -> hidden (tanh) -> outputs (linear), e.g. the 28-50-8 network
  of Pagliuca et al. (seed 004, Table 3).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp

Array = jax.Array

__all__ = ["Policy", "Perceptron", "MLP", "POLICIES", "make_policy"]

ACTIVATIONS: dict[str, Callable[[Array], Array]] = {
    "sigmoid": jax.nn.sigmoid,
    "tanh": jnp.tanh,
    "linear": lambda x: x,
    "relu": jax.nn.relu,
}


def _activation(name: str) -> Callable[[Array], Array]:
    if name not in ACTIVATIONS:
        raise ValueError(f"unknown activation {name!r} (known: {', '.join(ACTIVATIONS)})")
    return ACTIVATIONS[name]


@dataclasses.dataclass(frozen=True)
class Policy:
    n_inputs: int
    n_outputs: int

    @property
    def n_params(self) -> int:  # pragma: no cover - abstract
        raise NotImplementedError("abstract")

    def apply(self, params: Array, obs: Array) -> Array:  # pragma: no cover - abstract
        raise NotImplementedError("abstract")


@dataclasses.dataclass(frozen=True)
class Perceptron(Policy):
    """y = act(W x + b); params laid out as W (row-major, [out, in]) then b."""

    activation: str = "sigmoid"

    def __post_init__(self):
        _activation(self.activation)

    @property
    def n_params(self) -> int:
        return self.n_outputs * (self.n_inputs + 1)

    def apply(self, params: Array, obs: Array) -> Array:
        n_w = self.n_outputs * self.n_inputs
        w = params[:n_w].reshape(self.n_outputs, self.n_inputs)
        b = params[n_w : n_w + self.n_outputs]
        return _activation(self.activation)(w @ obs + b)


@dataclasses.dataclass(frozen=True)
class MLP(Policy):
    """One hidden layer: y = out_act(W2 hid_act(W1 x + b1) + b2); params W1, b1, W2, b2."""

    n_hidden: int = 50
    hidden_activation: str = "tanh"
    output_activation: str = "linear"

    def __post_init__(self):
        _activation(self.hidden_activation)
        _activation(self.output_activation)

    @property
    def n_params(self) -> int:
        return self.n_hidden * (self.n_inputs + 1) + self.n_outputs * (self.n_hidden + 1)

    def apply(self, params: Array, obs: Array) -> Array:
        i, h, o = self.n_inputs, self.n_hidden, self.n_outputs
        w1 = params[: h * i].reshape(h, i)
        b1 = params[h * i : h * i + h]
        rest = params[h * i + h :]
        w2 = rest[: o * h].reshape(o, h)
        b2 = rest[o * h : o * h + o]
        hidden = _activation(self.hidden_activation)(w1 @ obs + b1)
        return _activation(self.output_activation)(w2 @ hidden + b2)


POLICIES: dict[str, type[Policy]] = {"perceptron": Perceptron, "mlp": MLP}


def make_policy(name: str, **config) -> Policy:
    try:
        cls = POLICIES[name]
    except KeyError:
        raise KeyError(f"unknown policy {name!r} (known: {', '.join(sorted(POLICIES))})") from None
    return cls(**config)
