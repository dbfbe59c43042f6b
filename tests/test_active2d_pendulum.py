"""Eqs. 3-4 of Ben Zion et al. (2023): a self-aligning disc on an incline.

Under a constant body force ``f x`` the heading obeys the overdamped pendulum
``dtheta/dt = -kappa mu f sin(theta)`` (eq. 3 with the sign that follows from
eq. 2; see dynamics.py), so ``tan(theta/2) = tan(theta0/2) exp(-kappa mu f t)``;
in the limit ``v0 << mu f``, ``theta(s) = 2 atan(tan(theta0/2) exp(-kappa s))``
along the arclength ``s`` (eq. 4).
"""

import jax
import numpy as np
import pytest

from evojax_swarm.physics import active2d as a
from evojax_swarm.physics.active2d import constants as C

ROLLOUT = jax.jit(a.rollout, static_argnames=("n_steps", "record_every", "record"))

MU_F = 0.2  # m/s: mobility x body force


def _incline(kappa, dt, t_end, theta0, v0, record_dt=0.1):
    spec = a.make_spec(1, ((-50.0, -50.0), (50.0, 50.0)), neighbours="none", run_and_tumble=False)
    bodies = a.make_bodies(1, v0=v0, kappa=kappa, rot_diffusion=0.0, mobility=1.0)
    params = a.make_params(bodies, dt=dt, body_force=(MU_F, 0.0))
    world = a.init_world(jax.random.key(0), spec, params, np.zeros((1, 2)), theta=theta0)
    every = max(1, round(record_dt / dt))
    n_steps = round(t_end / dt) // every * every
    _, frames = ROLLOUT(jax.random.key(1), world, params, n_steps=n_steps, record_every=every)
    t = np.asarray(frames.steps) * dt
    return t, np.asarray(frames.theta[:, 0]), np.asarray(frames.position[:, 0])


def _wrap(x):
    return (x + np.pi) % (2 * np.pi) - np.pi


def _closed_form(kappa, theta0, t):
    return 2 * np.arctan(np.tan(theta0 / 2) * np.exp(-kappa * MU_F * t))


@pytest.mark.parametrize("kappa", [C.KAPPA_ALIGNER, C.KAPPA_FRONTER], ids=["aligner", "fronter"])
@pytest.mark.parametrize("theta0", [np.pi / 2, 2.5])
def test_theta_follows_overdamped_pendulum_and_error_shrinks_with_dt(kappa, theta0):
    errors = []
    for dt in (0.02, 0.01, 0.005):
        t, theta, _ = _incline(kappa, dt, 6.0, theta0, v0=C.V0_MORPHOBOT)
        errors.append(np.max(np.abs(_wrap(theta - _closed_form(kappa, theta0, t)))))
    # the disc really turned: to the force (aligner) or against it (fronter)
    final = abs(_wrap(theta[-1]))
    assert (final < 0.05) if kappa > 0 else (final > np.pi - 0.05), final
    # Euler-Maruyama is first order: halving dt halves the error
    assert errors[-1] < 5e-3, errors
    for coarse, fine in zip(errors, errors[1:]):
        assert 1.7 < coarse / fine < 2.3, errors


def test_theta_does_not_depend_on_v0():
    # 6 s at dt = 0.01: the rollout compiled for the pendulum test above
    _, slow, _ = _incline(C.KAPPA_FRONTER, 0.01, 6.0, np.pi / 2, v0=0.0)
    _, fast, _ = _incline(C.KAPPA_FRONTER, 0.01, 6.0, np.pi / 2, v0=0.05)
    np.testing.assert_allclose(slow, fast, atol=1e-5)


@pytest.mark.parametrize("kappa", [C.KAPPA_ALIGNER, C.KAPPA_FRONTER], ids=["aligner", "fronter"])
def test_theta_of_arclength_is_eq4_when_force_dominates(kappa):
    theta0 = np.pi / 2
    t, theta, pos = _incline(kappa, 0.001, 3.0, theta0, v0=0.002 * MU_F / 0.2, record_dt=0.001)
    # arclength along the recorded path, one segment per step
    start = np.zeros((1, 2))
    s = np.cumsum(np.linalg.norm(np.diff(np.concatenate([start, pos]), axis=0), axis=1))
    expected = 2 * np.arctan(np.tan(theta0 / 2) * np.exp(-kappa * s))
    assert np.max(np.abs(_wrap(theta - expected))) < 0.02
