"""The Morphobot calibration study (Ben Zion et al. 2023, 'Individual dynamics', Figs. 2D, 3).

The tumble model's closed-form persistence time (pivots at 45 deg/s whose direction
reverses at rate gamma) against the model's eigenvector form and against a jitted
simulation; the study's quick profile through the one study runner.
"""

import json
import math

import jax
import numpy as np
import pytest

from evojax_swarm.physics import active2d as a
from evojax_swarm.physics.active2d import constants as C
from evojax_swarm.physics.active2d.dynamics import heun_step, step
from evojax_swarm.studies import STUDIES, StudyContext
from evojax_swarm.studies import morphobots_calibration as cal
from evojax_swarm.studies.runner import reproduce

D_R = 0.01


def _pivots(world):
    return world.turn, world.tumbling, world.theta, world.position


def test_closed_form_matches_the_eigen_solution_and_inverts():
    for gamma in (0.0, 1.0, 5.0, 20.0):
        t = np.array([400.0, 500.0])  # long lags: MSD slope -> 4 D
        m = cal.model_msd(t, 1.0, reversal_rate=gamma, rot_diffusion=D_R)
        d_eigen = (m[1] - m[0]) / (4 * (t[1] - t[0]))
        d_closed = cal.diffusion_constant(1.0, reversal_rate=gamma, rot_diffusion=D_R)
        assert d_eigen == pytest.approx(d_closed, rel=1e-3)
    gamma = cal.reversal_rate_for(18.0, rot_diffusion=D_R)
    assert cal.persistence_time(reversal_rate=gamma, rot_diffusion=D_R) == pytest.approx(18.0, rel=1e-9)
    assert cal.persistence_time(rot_diffusion=D_R) == pytest.approx(4.32, abs=0.01)  # gamma = 0: the earlier model
    w = cal.pivot_rate_for(18.0, rot_diffusion=D_R)
    assert cal.persistence_time(pivot_rate=w, rot_diffusion=D_R) == pytest.approx(18.0, rel=1e-9)
    with pytest.raises(ValueError):
        cal.reversal_rate_for(100.0, rot_diffusion=D_R)  # beyond the no-turn limit (68 s)


def test_simulated_persistence_matches_the_closed_form():
    # 512 free robots for 200 s (jitted rollout): the fitted crossover within 15 % of the
    # closed form (the ensemble's statistical error is ~5 %), far from gamma = 0's 4.3 s
    n, dt, every, t_end = 512, 0.02, 5, 200.0
    gamma = cal.reversal_rate_for(18.0, rot_diffusion=D_R)
    params = a.make_params(a.make_bodies(n, rot_diffusion=D_R), dt=dt, pivot_reversal_rate=gamma)
    frames = cal._free_run_jit(jax.random.key(0), n, params, round(t_end / dt), every, step)
    fit = cal.fit_persistence(np.asarray(frames.position, np.float64), every * dt, (0.1, 0.2, 0.3, 0.4), (40.0, 80.0))
    assert fit["tau_p_s"] == pytest.approx(18.0, rel=0.15), fit
    d = 1e4 * cal.diffusion_constant(C.V0_MORPHOBOT, reversal_rate=gamma, rot_diffusion=D_R)
    assert fit["d_cm2_s"] == pytest.approx(d, rel=0.2), fit


def test_zero_reversal_rate_keeps_the_earlier_streams_and_heun_steps():
    # gamma = 0 is bit-identical to the model before the reversal rate existed (committed
    # results depend on it): pivot signs only change at the start of a tumble
    n = 64
    spec = a.make_spec(n, ((-1.0, -1.0), (1.0, 1.0)), neighbours="none")
    params = a.make_params(a.make_bodies(n, rot_diffusion=0.0), dt=0.02)
    world = a.init_world(jax.random.key(1), spec, params, np.zeros((n, 2)))
    run = jax.jit(a.rollout, static_argnames=("n_steps", "record_every", "record", "integrator"))
    _, (turn, tumbling, _, _) = run(jax.random.key(2), world, params, n_steps=1000, record_every=1, record=_pivots)
    turn, tumbling = np.asarray(turn), np.asarray(tumbling)
    changed = turn[1:] != turn[:-1]
    assert np.all(~changed | (tumbling[1:] & ~tumbling[:-1]))
    # with a reversal rate, signs also flip mid-tumble, at the rate asked for
    reversing = a.make_params(a.make_bodies(n, rot_diffusion=0.0), dt=0.02, pivot_reversal_rate=5.0)
    _, (turn, tumbling, _, _) = run(jax.random.key(2), world, reversing, n_steps=1000, record_every=1, record=_pivots)
    turn, tumbling = np.asarray(turn), np.asarray(tumbling)
    mid = tumbling[1:] & tumbling[:-1]
    p_flip = np.mean(turn[1:][mid] != turn[:-1][mid])
    assert p_flip == pytest.approx(-0.5 * math.expm1(-2 * 5.0 * 0.02), rel=0.1)
    # Heun through the same jitted rollout: finite, and the same as Euler where the drift is constant
    _, h = run(jax.random.key(2), world, params, n_steps=10, record_every=1, integrator=heun_step)
    _, e = run(jax.random.key(2), world, params, n_steps=10, record_every=1)
    np.testing.assert_allclose(np.asarray(h.theta), np.asarray(e.theta), atol=1e-6)
    assert np.all(np.isfinite(np.asarray(h.position)))


def test_quick_profile_writes_fidelity_and_calibration(tmp_path):
    study = STUDIES["morphobots_calibration"]
    rows = reproduce(study, StudyContext(out_dir=tmp_path, profile="quick", progress=lambda s: None, draw=False))
    assert {r["claim"] for r in rows} == {c.id for c in study.claims}
    assert (tmp_path / "fidelity.jsonl").is_file()
    records = [json.loads(line) for line in (tmp_path / "morphobots_calibration.jsonl").read_text().splitlines()]
    kinds = {r["experiment"] for r in records}
    assert {"parameters", "analytic", "persistence", "straight", "incline", "integrator"} <= kinds
    table = next(r for r in records if r["experiment"] == "parameters")["table"]
    assert all(r["source"] for r in table)
    assert next(r for r in records if r["experiment"] == "analytic")["tau_p_calibrated_s"] == pytest.approx(18.0)
