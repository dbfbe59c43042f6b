"""Light field and light sensor: lit disc-shaped spots on a dark floor.

Ben Zion et al. (2023), "Collective phototaxis in the presence of steric
interactions": the arena (D = 150 cm) has one lit spot of diameter b = 36 cm
(sigma = 6 % of the area); the light comes from above, so the field is flat inside
the spot and there is no gradient to climb. Each robot reads its ambient light
sensor and compares it with a threshold P_th. The swarm's score is the fraction in
the light, F = N_1 / N (eq. 5); a robot's reward is the time average of its own
sensor (eq. 6).

The field here is a union of ``k`` spots, each flat with its own intensity; the
floor has a background intensity. The sensor reads the field at the disc's centre.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm import struct

Array = jax.Array

__all__ = ["Light", "light_spot", "no_light", "light_intensity", "in_light", "lit_fraction"]


@struct.dataclass
class Light:
    """centre: f32[k, 2]; radius: f32[k]; intensity: f32[k]; background: f32[]."""

    centre: Array
    radius: Array
    intensity: Array
    background: Array


def light_spot(
    centre=(0.0, 0.0), radius: float = 0.18, intensity: float = 1.0, background: float = 0.0
) -> Light:
    """One flat lit disc (defaults: the paper's 36-cm spot, centred)."""
    return Light(
        centre=jnp.asarray(np.array([centre], np.float32).reshape(1, 2)),
        radius=jnp.asarray([radius], jnp.float32),
        intensity=jnp.asarray([intensity], jnp.float32),
        background=jnp.asarray(background, jnp.float32),
    )


def no_light(background: float = 0.0) -> Light:
    return Light(
        centre=jnp.zeros((0, 2), jnp.float32),
        radius=jnp.zeros((0,), jnp.float32),
        intensity=jnp.zeros((0,), jnp.float32),
        background=jnp.asarray(background, jnp.float32),
    )


def _inside(light: Light, position: Array) -> Array:
    """bool[n, k]: centre of disc i lies in spot k."""
    rel = position[:, None, :] - light.centre[None, :, :]
    return jnp.sum(rel * rel, axis=-1) <= light.radius[None, :] ** 2


def light_intensity(light: Light, position: Array) -> Array:
    """Sensor reading ``f32[n]`` at ``position: f32[n, 2]`` (brightest spot wins)."""
    lit = jnp.where(_inside(light, position), light.intensity[None, :], light.background)
    return jnp.max(lit, axis=-1, initial=light.background)


def in_light(light: Light, position: Array) -> Array:
    """``bool[n]``: the disc's centre is inside some spot."""
    return jnp.any(_inside(light, position), axis=-1)


def lit_fraction(light: Light, position: Array, counted: Array | None = None) -> Array:
    """Eq. 5, F = N_1 / N over the discs marked ``counted: bool[n]`` (default all)."""
    lit = in_light(light, position)
    if counted is None:
        return jnp.mean(lit.astype(jnp.float32))
    counted = counted.astype(jnp.float32)
    return jnp.sum(lit * counted) / jnp.maximum(jnp.sum(counted), 1.0)
