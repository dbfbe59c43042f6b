"""Controllers: a flat parameter vector <-> ``apply(params, obs) -> action`` for one agent.

Written for one agent; the task ``vmap``s over robots. ``n_params`` is the genome
length the strategy searches over.

- ``perceptron``: inputs + bias -> outputs through a logistic sigmoid (Baldassarre
  et al. 2006, eq. 1; Trianni et al. hole avoidance), optionally linear outputs.
- ``mlp``: inputs -> hidden (tanh) -> outputs (linear), e.g. the 28-50-8 network
  of Pagliuca et al. (seed 004, Table 3).
- ``elman``: a simple recurrent network (Elman 1990): sensors and the previous hidden
  activations (the context) -> hidden -> motors, the new hidden activations returned
  beside the motors so that the task carries them to the next control step; e.g. the
  12-5-2 network of Floreano & Mondada 1996 (seed 000, "Evolving homing behavior").

A policy is a pure function of one control step. Recurrent state is not hidden inside
it: as in Elman's own formulation the context units are inputs, and the task keeps
them in its world (``khepera_homing``; ``khepera_obstacle_avoidance`` does the same
with its recurrent motor outputs).
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Callable

import jax
import jax.numpy as jnp

Array = jax.Array

__all__ = ["Policy", "Perceptron", "MLP", "Elman", "POLICIES", "make_policy"]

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


@dataclasses.dataclass(frozen=True)
class Elman(Policy):
    """Simple recurrent network (Elman 1990, "Finding structure in time")::

        h_t = act(W_in s_t + W_rec h_{t-1} + b_h)
        m_t = act(W_out h_t + b_m)

    ``n_inputs = n_sensors + n_hidden``: ``obs`` is ``[s_t, h_{t-1}]``, the last
    ``n_hidden`` entries being the context (the hidden activations of the previous
    step). ``n_outputs = n_motors + n_hidden``: ``apply`` returns ``[m_t, h_t]``, and the
    task feeds ``h_t`` back as the next context. Every hidden unit sees every hidden
    unit of the previous step (full recurrent connections, self-connections included).

    Params, in order: ``W_in [h, s]``, ``W_rec [h, h]``, ``b_h [h]``, ``W_out [m, h]``,
    ``b_m [m]`` (row-major), so ``n_params = h s + h h + h + m h + m``. Floreano &
    Mondada 1996 (seed 000, "Evolving homing behavior": "chromosome length: 102
    parameters") used 12 sensors (8 IR proximity, 2 ambient light, 1 floor
    brightness, 1 battery level), 5 recurrent hidden units and 2 motor neurons:
    ``12*5 + 5*5 + 5 + 5*2 + 2 = 102``.
    """

    n_hidden: int = 5
    activation: str = "sigmoid"

    def __post_init__(self):
        _activation(self.activation)
        if self.n_hidden < 1:
            raise ValueError(f"n_hidden must be >= 1, got {self.n_hidden}")
        if self.n_sensors < 0 or self.n_motors < 1:
            raise ValueError(
                f"elman: n_inputs ({self.n_inputs}) and n_outputs ({self.n_outputs}) must include "
                f"the {self.n_hidden} context units and leave at least one motor"
            )

    @property
    def n_sensors(self) -> int:
        return self.n_inputs - self.n_hidden

    @property
    def n_motors(self) -> int:
        return self.n_outputs - self.n_hidden

    @property
    def n_params(self) -> int:
        s, h, m = self.n_sensors, self.n_hidden, self.n_motors
        return h * s + h * h + h + m * h + m

    def apply(self, params: Array, obs: Array) -> Array:
        s, h, m = self.n_sensors, self.n_hidden, self.n_motors
        sizes = (h * s, h * h, h, m * h, m)
        w_in, w_rec, b_h, w_out, b_m = jnp.split(params[: sum(sizes)], list(itertools.accumulate(sizes))[:-1])
        act = _activation(self.activation)
        sensors, context = obs[:s], obs[s:]
        hidden = act(w_in.reshape(h, s) @ sensors + w_rec.reshape(h, h) @ context + b_h)
        motors = act(w_out.reshape(m, h) @ hidden + b_m)
        return jnp.concatenate([motors, hidden])


POLICIES: dict[str, type[Policy]] = {"perceptron": Perceptron, "mlp": MLP, "elman": Elman}


def make_policy(name: str, **config) -> Policy:
    try:
        cls = POLICIES[name]
    except KeyError:
        raise KeyError(f"unknown policy {name!r} (known: {', '.join(sorted(POLICIES))})") from None
    return cls(**config)
