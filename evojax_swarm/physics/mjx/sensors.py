"""The s-bot traction sensor (Baldassarre et al. 2006, IEEE TSMC-B, §II-A and eq. 2).

The real sensor measures "the direction and the intensity of the pulling force that
the turret exerts on the chassis", as x/y components in a frame integral with the
chassis; the simulated one reads "the horizontal components of the force acting on
the hinge joint that connects the turret to the chassis", saturated at the maximum
the real sensor perceives, with uniform noise in [-5%, +5%] added to each component.

Here the force comes from a MuJoCo ``force`` sensor on a site of the chassis body:
``cfrc_int`` of the chassis, the force its parent (the turret) exerts on it through
the hinge, expressed in the site frame, which is the chassis frame. Its horizontal
part is the traction. Conventions (chassis frame): x = front, y = left.

Eq. 2 splits the two components into four non-negative inputs; we return them in
the order ``(l, r, f, b)``, normalized by the saturation force so that they lie in
[0, 1] (the noise is a fraction of that full scale, the paper's "[-5%, +5%]").

Front inversion (§III-B): with the second front active the chassis' front and back
and left and right are swapped, i.e. the traction is rotated by 180°.

:func:`encode_traction` is written for one s-bot (``vmap`` it over the swarm).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

Array = jax.Array

__all__ = ["swarm_traction", "encode_traction"]


def swarm_traction(data, swarm) -> Array:
    """f32[n_robots, 2] traction (front, left), in N, of every s-bot of ``swarm`` in ``data``.

    ``swarm`` is a :class:`~evojax_swarm.physics.mjx.formations.SwarmModel`. Reads
    ``data.sensordata``, which ``mjx.step`` leaves exactly as C MuJoCo's ``mj_step``
    leaves it in ``MjData`` (computed by the step's ``forward``).
    """
    adr = jnp.asarray(swarm.sensor_adr)[:, None] + jnp.arange(2)
    return data.sensordata[adr]


def encode_traction(key: Array, traction: Array, max_force: float, noise: float, front: Array) -> Array:
    """Saturate, add noise, encode as eq. 2: f32[2] (front, left) -> f32[4] (l, r, f, b).

    ``front`` is +1 on the first front and -1 after a front inversion (rotates the
    reading by 180°). Saturation keeps the direction and clips the intensity at
    ``max_force``; the noise is uniform in ``[-noise, noise]`` of full scale per component.
    """
    magnitude = jnp.sqrt(jnp.sum(traction**2) + 1e-12)
    scaled = traction * (jnp.minimum(magnitude, max_force) / magnitude) / max_force
    scaled = scaled + jax.random.uniform(key, (2,), minval=-noise, maxval=noise)
    fx, fy = front * scaled[0], front * scaled[1]
    return jnp.stack([jnp.maximum(fy, 0.0), jnp.maximum(-fy, 0.0), jnp.maximum(fx, 0.0), jnp.maximum(-fx, 0.0)])
