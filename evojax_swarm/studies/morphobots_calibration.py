"""Calibration of the Morphobot robot model against what Ben Zion et al. (2023) measure.

Ben Zion, Fersula, Bredeche & Dauchot (2023), Sci. Robot. 8, eabo6140: single robots
only, never a collective claim (Figs. 5-7). The quantities and where they stand:

- Fig. 2D / Table 1: straight runs are ballistic across the 150-cm arena,
  ``MSD = v0^2 t^2`` with v0 = 5.2 +- 0.9 cm/s (aligners), 4.8 +- 0.1 cm/s (fronters);
- "Individual dynamics": run-and-tumble with tau_run = 2 s, tau_tumble = 4 s, pivots at
  45 deg/s, and a persistence time tau_P ~ 18 s (the MSD's ballistic-to-diffusive
  crossover; derived in the paper's Supplementary Materials, not available here);
- "Collective phototaxis": an effective diffusion constant D_eff ~ 4.22 (printed
  "cm/s"; read as cm^2/s), the single-robot input of the Smoluchowski curve of Fig. 6F;
- Table 1 / Fig. 3E-F: kappa = +-0.3 / d from fits of the incline orientation (eqs. 3-4).

The tumble model (:mod:`evojax_swarm.physics.active2d.dynamics`): a tumble is a pivot
at the printed 45 deg/s whose direction reverses at rate gamma (``pivot_reversal_rate``),
the one parameter not printed. With ``a = 1/tau_run``, ``b = 1/tau_tumble``, ``w`` the
pivot rate and ``D_r`` the rotational diffusion, the heading moments weighted by
``exp(i theta)`` over the states (run, pivot left, pivot right) obey ``u' = M u``,

    M = [[-a - D_r,   b,                      b                    ],
         [a / 2,     -b + i w - D_r - gamma,  gamma                ],
         [a / 2,      gamma,                 -b - i w - D_r - gamma]],

the velocity autocorrelation is ``v0^2 p_run Re u_run(t)`` from ``u(0) = (1, 0, 0)``, so
``D = v0^2 p_run Re[(-M^-1)_run,run] / 2``. Eliminating the sum and difference of the two
pivot states gives the closed form (:func:`persistence_time`)::

    tau_P = 4 D / (p_run v0^2) = 2 / (D_r + a (1 - b / B)),
    B = b + D_r + w^2 / (b + D_r + 2 gamma),

where ``b / B`` is the mean cosine of one tumble's turn. gamma = 0 (one direction per
tumble) is the earlier model. :func:`reversal_rate_for` inverts it for the paper's
tau_P. The same persistence is reached with gamma = 0 and a slower pivot
(:func:`pivot_rate_for`); both are reported. Because the ballistic asymptote is
``p_run v0^2 t^2``, ``D = p_run v0^2 tau_P / 4`` holds for every tumble model in which a
robot stops to tumble: tau_run, tau_tumble, v0 and tau_P fix D, and the tumble cannot
move it.

Assumed: tau_P is the crossover of the short-time ballistic and the diffusive
asymptotes of the ensemble MSD (the paper: "separated by a crossover ... called the
persistence time"); D_r = 0.01 rad^2/s (Fig. 2D only bounds it: ballistic across the
arena, ``v0 / D_r > 1.5 m``); the incline's ``mu f`` (the paper gives neither mass nor
mobility). The integrator check runs the same measurements with Euler-Maruyama at dt
and dt/2 and with the stochastic Heun step, and a small swarm with contacts.
"""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from evojax_swarm.physics import active2d as a
from evojax_swarm.physics.active2d import constants as C
from evojax_swarm.physics.active2d.dynamics import heun_step, step
from evojax_swarm.studies import morphobots_common as mc
from evojax_swarm.studies.base import Claim, Profile, Sample, Study, StudyContext, register_study
from evojax_swarm.tasks.morphobots import tau_run_for_persistence

__all__ = [
    "CalibrationParams",
    "persistence_time",
    "diffusion_constant",
    "reversal_rate_for",
    "pivot_rate_for",
    "model_msd",
    "msd",
    "fit_persistence",
    "run",
    "measure",
    "STUDY",
]

STEM = "morphobots_calibration"
R = C.MORPHOBOT_RADIUS
#: Fig. 2D: measured nominal speeds (m/s) and their spread, per design
V0_MEASURED = {"aligner": (0.052, 0.009), "fronter": (0.048, 0.001)}
#: "Collective phototaxis": D_eff ~ 4.22, read as cm^2/s, in m^2/s
D_EFF_PAPER = 4.22e-4
INTEGRATORS = {"euler": (step, 1.0), "euler_half_dt": (step, 0.5), "heun": (heun_step, 1.0)}


@dataclasses.dataclass(frozen=True)
class CalibrationParams:
    """``[experiment]`` of ``scenarios/morphobots/calibration.toml`` (units: m, s)."""

    v0: float
    rot_diffusion: float
    dt: float
    k_rep: float
    tau_run: float
    tau_tumble: float
    pivot_reversal_rate: float  # what robots.toml gives the other studies: checked against the fit
    stopped_mobility: float
    tau_p_target: float
    robots: int
    seeds: int
    duration: float
    record_dt: float
    ballistic_lags: tuple[float, ...]
    diffusive_lags: tuple[float, ...]
    straight_duration: float
    incline_mu_f: float
    incline_duration: float
    integrator_seeds: int
    integrators: tuple[str, ...]
    swarm_robots: int
    swarm_arena_diameter: float
    swarm_duration: float

    def __post_init__(self):
        if self.robots < 1 or self.seeds < 1 or self.integrator_seeds < 1:
            raise ValueError("robots, seeds and integrator_seeds must be >= 1")
        unknown = set(self.integrators) - set(INTEGRATORS)
        if unknown:
            raise ValueError(f"integrators: unknown {sorted(unknown)} (known: {', '.join(INTEGRATORS)})")


# -- the analytic model -------------------------------------------------------------------------


def persistence_time(tau_run=C.TAU_RUN, tau_tumble=C.TAU_TUMBLE, pivot_rate=C.PIVOT_RATE, reversal_rate=0.0,
                     rot_diffusion=0.01) -> float:  # fmt: skip
    """tau_P = 4 D / (p_run v0^2) of the run-and-tumble model (module docstring), s."""
    a_, b, w, d = 1 / tau_run, 1 / tau_tumble, pivot_rate, rot_diffusion
    big_b = b + d + w**2 / (b + d + 2 * reversal_rate)
    return 2.0 / (d + a_ * (1 - b / big_b))


def diffusion_constant(v0=C.V0_MORPHOBOT, tau_run=C.TAU_RUN, tau_tumble=C.TAU_TUMBLE, **kw) -> float:
    """Long-time D (m^2/s): ``p_run v0^2 tau_P / 4``."""
    return tau_run / (tau_run + tau_tumble) * v0**2 * persistence_time(tau_run, tau_tumble, **kw) / 4


def _mean_cosine_for(target, tau_run, rot_diffusion):
    c = 2.0 / target - rot_diffusion
    if c <= 0:
        raise ValueError(f"tau_P = {target} s needs D_r < {2 / target}")
    return 1 - c * tau_run  # the mean cosine b / B of one tumble's turn


def reversal_rate_for(target: float, tau_run=C.TAU_RUN, tau_tumble=C.TAU_TUMBLE, pivot_rate=C.PIVOT_RATE,
                      rot_diffusion=0.01) -> float:  # fmt: skip
    """gamma (1/s) that gives ``persistence_time == target`` (closed form); raises if none does."""
    b, d = 1 / tau_tumble, rot_diffusion
    cos_turn = _mean_cosine_for(target, tau_run, d)
    gap = b / cos_turn - b - d  # w^2 / (b + d + 2 gamma)
    gamma = (pivot_rate**2 / gap - b - d) / 2 if 0 < cos_turn < 1 and gap > 0 else -1.0
    if gamma < 0:
        raise ValueError(f"no reversal rate gives tau_P = {target} s (max {persistence_time(tau_run, tau_tumble, 0.0, 1e12, d):.1f} s)")
    return float(gamma)


def pivot_rate_for(target: float, tau_run=C.TAU_RUN, tau_tumble=C.TAU_TUMBLE, rot_diffusion=0.01) -> float:
    """The alternative: the pivot rate (rad/s) with one direction per tumble (gamma = 0)."""
    b, d = 1 / tau_tumble, rot_diffusion
    cos_turn = _mean_cosine_for(target, tau_run, d)
    return float(math.sqrt((b / cos_turn - b - d) * (b + d)))


def model_msd(t, v0, tau_run=C.TAU_RUN, tau_tumble=C.TAU_TUMBLE, pivot_rate=C.PIVOT_RATE, reversal_rate=0.0,
              rot_diffusion=0.01) -> np.ndarray:  # fmt: skip
    """The model's exact ensemble MSD (m^2) at lags ``t`` (s), from the eigenvectors of M."""
    a_, b, w, d, g = 1 / tau_run, 1 / tau_tumble, pivot_rate, rot_diffusion, reversal_rate
    m = np.array([[-a_ - d, b, b], [a_ / 2, -b + 1j * w - d - g, g], [a_ / 2, g, -b - 1j * w - d - g]])
    lam, vec = np.linalg.eig(m)
    coef = vec[0] * np.linalg.solve(vec, np.array([1, 0, 0]))
    t = np.asarray(t, float)[..., None]
    integral = (np.exp(lam * t) - 1 - lam * t) / lam**2
    return 2 * v0**2 * tau_run / (tau_run + tau_tumble) * np.real(np.sum(coef * integral, axis=-1))


# -- measurements ------------------------------------------------------------------------------


def msd(positions: np.ndarray, lags) -> np.ndarray:
    """Time- and ensemble-averaged MSD of ``positions: [T, n, 2]`` at frame ``lags``."""
    return np.array([np.mean(np.sum((positions[k:] - positions[:-k]) ** 2, -1)) for k in lags])


def fit_persistence(positions: np.ndarray, frame_dt: float, ballistic_lags, diffusive_lags) -> dict:
    """tau_P, D and the ballistic coefficient of one ensemble ``[T, n, 2]``: ``MSD / t^2``
    extrapolated linearly to t = 0 over ``ballistic_lags`` (s), ``MSD = 4 D t + c`` over
    ``diffusive_lags`` (s, lo and hi), tau_P = 4 D / ballistic."""
    tb = np.asarray(ballistic_lags, float)
    kb = np.maximum(1, np.round(tb / frame_dt).astype(int))
    tb = kb * frame_dt
    ballistic = np.polyfit(tb, msd(positions, kb) / tb**2, 1)[1]
    lo, hi = diffusive_lags
    kd = np.unique(np.round(np.linspace(lo, hi, 12) / frame_dt).astype(int))
    slope = np.polyfit(kd * frame_dt, msd(positions, kd), 1)[0]
    d = slope / 4
    return {"tau_p_s": float(4 * d / ballistic), "d_cm2_s": float(1e4 * d), "ballistic_cm2_s2": float(1e4 * ballistic)}


def _free_run(key, n, params, n_steps, record_every, integrator, run_and_tumble=True, theta=None):
    spec = a.make_spec(n, ((-1.0, -1.0), (1.0, 1.0)), neighbours="none", run_and_tumble=run_and_tumble)
    k_init, k_run = jax.random.split(key)
    world = a.init_world(k_init, spec, params, jnp.zeros((n, 2)), theta=theta)
    _, frames = a.rollout(k_run, world, params, n_steps, record_every=record_every, integrator=integrator)
    return frames


_free_run_jit = jax.jit(_free_run, static_argnames=("n", "n_steps", "record_every", "integrator", "run_and_tumble"))


def _tumbling_params(p: CalibrationParams, n, gamma, dt, v0=None, kappa=0.0, body_force=(0.0, 0.0)):
    bodies = a.make_bodies(n, v0=p.v0 if v0 is None else v0, kappa=kappa, rot_diffusion=p.rot_diffusion)
    return a.make_params(bodies, dt=dt, k_rep=p.k_rep, k_wall=p.k_rep, pivot_reversal_rate=gamma,
                         body_force=body_force)  # fmt: skip


def _persistence_runs(key, p, gamma, n_ens, integrator="euler"):
    """``n_ens`` ensembles of ``p.robots`` free run-and-tumble robots (one compiled run)."""
    fn, dt_factor = INTEGRATORS[integrator]
    dt = p.dt * dt_factor
    every = max(1, int(round(p.record_dt / dt)))
    n = n_ens * p.robots
    n_steps = int(round(p.duration / (every * dt))) * every
    frames = _free_run_jit(key, n, _tumbling_params(p, n, gamma, dt), n_steps, every, fn)
    pos = np.asarray(frames.position, np.float64)
    return [fit_persistence(pos[:, e * p.robots:(e + 1) * p.robots], every * dt, p.ballistic_lags, p.diffusive_lags)
            for e in range(n_ens)]  # fmt: skip


def _straight_runs(key, p, design):
    """Fig. 2D: straight runs (no tumbles) at the design's measured v0; per-ensemble v0 fits."""
    v0 = V0_MEASURED[design][0]
    n = p.seeds * p.robots
    every = max(1, int(round(0.5 / p.dt)))
    n_steps = int(round(p.straight_duration / (every * p.dt))) * every
    params = _tumbling_params(p, n, 0.0, p.dt, v0=v0, kappa=mc_kappa(design))
    frames = _free_run_jit(key, n, params, n_steps, every, step, run_and_tumble=False)
    pos = np.asarray(frames.position, np.float64)
    lags = np.arange(1, pos.shape[0] // 2)
    t = lags * every * p.dt
    curves = [msd(pos[:, e * p.robots:(e + 1) * p.robots], lags) for e in range(p.seeds)]
    v0_fit = [float(math.sqrt(np.sum(c * t**2) / np.sum(t**4))) for c in curves]
    return t, np.mean(curves, axis=0), v0_fit


def mc_kappa(design: str) -> float:
    return C.KAPPA_ALIGNER if design == "aligner" else C.KAPPA_FRONTER


def _incline_runs(key, p, design, n_ens, integrator="euler"):
    """Fig. 3E: robots start across a body force along +x (theta = 90 deg) without tumbles;
    kappa from the slope of ``log tan(theta/2) = -kappa mu f t`` (eq. 3), in 1/d, per ensemble."""
    fn, dt_factor = INTEGRATORS[integrator]
    dt = p.dt * dt_factor
    every = max(1, int(round(0.1 / dt)))
    n = n_ens * p.robots
    n_steps = int(round(p.incline_duration / (every * dt))) * every
    params = _tumbling_params(p, n, 0.0, dt, kappa=mc_kappa(design), body_force=(p.incline_mu_f, 0.0))
    frames = _free_run_jit(key, n, params, n_steps, every, fn, run_and_tumble=False, theta=jnp.full(n, jnp.pi / 2))
    theta = np.abs(np.asarray(frames.theta, np.float64))  # [T, n]; |theta|: the angle to the force
    t = (np.arange(theta.shape[0]) + 1) * every * dt
    log_tan = np.log(np.tan(np.clip(theta, 1e-6, np.pi - 1e-6) / 2))
    kappas = []
    for e in range(n_ens):
        y = log_tan[:, e * p.robots:(e + 1) * p.robots].mean(axis=1)
        # the turn itself, up to the first time the mean is within 15 deg of the force (or
        # its opposite): later, D_r holds the heading in a noisy equilibrium that eq. 3 lacks
        end = int(np.argmax(np.abs(y) >= 2.0)) if np.any(np.abs(y) >= 2.0) else len(y)
        slope = np.polyfit(t[: max(end, 3)], y[: max(end, 3)], 1)[0]
        kappas.append(float(-slope / p.incline_mu_f * C.MORPHOBOT_DIAMETER))
    return t, np.degrees(theta.mean(axis=1)), kappas


def _swarm_runs(key, p, gamma, n_ens, integrator="euler"):
    """A small swarm with contacts: ``swarm_robots`` fronters in a circular arena; per
    ensemble the MSD at 5 s (cm^2) and the mean number of contacts per robot."""
    fn, dt_factor = INTEGRATORS[integrator]
    dt = p.dt * dt_factor
    n, radius = p.swarm_robots, p.swarm_arena_diameter / 2
    walls = a.circle_arena(radius)
    spec = a.make_spec(n, walls, neighbours="dense")
    sites = a.hex_positions(4 * n + 20, 2.4 * R)
    sites = sites[np.linalg.norm(sites, axis=1) < radius - 1.2 * R][:n]
    if len(sites) < n:
        raise ValueError(f"{n} robots do not fit a {p.swarm_arena_diameter} m arena")
    bodies = a.make_bodies(n, v0=p.v0, kappa=C.KAPPA_FRONTER, rot_diffusion=p.rot_diffusion)
    params = a.make_params(bodies, walls=walls, dt=dt, k_rep=p.k_rep, k_wall=p.k_rep, pivot_reversal_rate=gamma)
    every = max(1, int(round(0.5 / dt)))
    n_steps = int(round(p.swarm_duration / (every * dt))) * every

    def record(w):
        gap = jnp.linalg.norm(w.position[:, None] - w.position[None], axis=-1) - 2 * R
        touching = (gap < 0) & ~jnp.eye(n, dtype=bool)
        return w.position, jnp.sum(touching) / n

    def one(k):
        k_init, k_run = jax.random.split(k)
        world = a.init_world(k_init, spec, params, sites)
        final, frames = a.rollout(k_run, world, params, n_steps, record_every=every, record=record, integrator=fn)
        return final.overflow, frames

    overflow, (pos, contacts) = jax.jit(jax.vmap(one))(jax.random.split(key, n_ens))
    if np.any(overflow):
        raise RuntimeError("swarm: contact overflow on the dense path")
    pos = np.asarray(pos, np.float64)
    lag = max(1, int(round(min(5.0, p.swarm_duration / 2) / (every * dt))))
    return ([float(1e4 * msd(pos[e], [lag])[0]) for e in range(n_ens)],
            [float(np.mean(contacts[e])) for e in range(n_ens)])  # fmt: skip


# -- the study ---------------------------------------------------------------------------------


def _parameter_table(p: CalibrationParams, gamma: float) -> list[dict]:
    w_alt = pivot_rate_for(p.tau_p_target, rot_diffusion=p.rot_diffusion)
    return [
        {"parameter": "tau_run", "value": C.TAU_RUN, "unit": "s", "source": "paper ('Individual dynamics')"},
        {"parameter": "tau_tumble", "value": C.TAU_TUMBLE, "unit": "s", "source": "paper ('Individual dynamics')"},
        {"parameter": "pivot_rate", "value": math.degrees(C.PIVOT_RATE), "unit": "deg/s", "source": "paper ('pivot at 45 deg/s')"},
        {"parameter": "pivot_reversal_rate", "value": gamma, "unit": "1/s",
         "source": f"fitted (closed form) to tau_P = {p.tau_p_target:g} s ('Individual dynamics', SM)"},
        {"parameter": "pivot_rate (alternative, gamma = 0)", "value": math.degrees(w_alt), "unit": "deg/s",
         "source": f"fitted to tau_P = {p.tau_p_target:g} s instead of gamma; contradicts the printed 45 deg/s"},
        {"parameter": "v0 aligner / fronter", "value": [V0_MEASURED["aligner"][0], V0_MEASURED["fronter"][0]], "unit": "m/s",
         "source": "Fig. 2D ballistic MSD fits (Table 1: 1.1 and 1.0 d/s)"},
        {"parameter": "v0 (the other Morphobot studies)", "value": p.v0, "unit": "m/s",
         "source": "scenarios/morphobots/robots.toml: the text's 'v0 ~ 5 cm/s' for both designs"},
        {"parameter": "kappa aligner / fronter", "value": [C.KAPPA_ALIGNER, C.KAPPA_FRONTER], "unit": "1/m",
         "source": "Table 1 / Fig. 3F incline fits (+-0.3 / d)"},
        {"parameter": "rot_diffusion D_r", "value": p.rot_diffusion, "unit": "rad^2/s",
         "source": "assumed; bounded by Fig. 2D (ballistic across 1.5 m: D_r < v0 / 1.5 m = 0.033)"},
        {"parameter": "robot diameter d", "value": C.MORPHOBOT_DIAMETER, "unit": "m", "source": "paper (4.8 cm)"},
        {"parameter": "dt", "value": p.dt, "unit": "s", "source": "assumed (integrator check: dt/2 and Heun)"},
        {"parameter": "k_rep, mobility", "value": [p.k_rep, 1.0], "unit": "N/m, m/(N s)",
         "source": "assumed (not measured by the paper; the swarm part of the integrator check only)"},
        {"parameter": "incline mu f", "value": p.incline_mu_f, "unit": "m/s", "source": "assumed (mass, mobility not given)"},
        {"parameter": "pivot_reversal_rate in robots.toml (every other study)", "value": p.pivot_reversal_rate,
         "unit": "1/s", "source": f"this fit, rounded (tau_P {persistence_time(p.tau_run, p.tau_tumble, reversal_rate=p.pivot_reversal_rate, rot_diffusion=p.rot_diffusion):.2f} s)"},
        {"parameter": "stopped_mobility", "value": p.stopped_mobility, "unit": "x mobility",
         "source": "assumed: a robot with its motors off (stopped in the light, wall robots) is the same disc; swept in the sensitivity profiles"},
        {"parameter": "k_rep, dt (phototaxis arena, wall, social)", "value": [12.5, 0.02], "unit": "N/m, s",
         "source": "assumed (arena.toml, wall.toml): mu k dt = 0.25 as here; k_rep swept in the sensitivity profiles"},
        {"parameter": "arena D, spot b (N = 64)", "value": [1.5, 0.36], "unit": "m", "source": "paper ('Collective phototaxis')"},
        {"parameter": "light threshold P_th", "value": 0.5, "unit": "reading 0..1", "source": "assumed (flat spot: any threshold between 0 and 1)"},
        {"parameter": "wall: rows of turned-off robots", "value": 3, "unit": "", "source": "paper ('three tight rows')"},
        {"parameter": "wall: near / leave gaps", "value": [0.012, 0.048], "unit": "m", "source": "assumed (wall.toml)"},
        {"parameter": "transport disc radius, mobility", "value": [0.072, 0.1], "unit": "m, x", "source": "assumed (transport.toml)"},
        {"parameter": "communication range", "value": 0.07, "unit": "m", "source": "paper (Kilobot IR, 7 cm)"},
        {"parameter": "reward window M, sample period", "value": [60, 1.0], "unit": ", s", "source": "assumed (learning.toml; Algorithm S1 not available)"},
        {"parameter": "policy weights", "value": "0..255 -> [-1, 1]", "unit": "", "source": "paper (0..255); the map assumed"},
    ]  # fmt: skip


def run(ctx: StudyContext) -> dict:
    p, seed, _ = mc.read_experiment(ctx, "calibration", CalibrationParams)
    if ctx.resume and mc.results_path(ctx.out_dir, STEM) is not None:
        ctx.progress(f"{STEM}: results present, kept")
        return {}
    t0 = time.perf_counter()
    if (p.tau_run, p.tau_tumble) != (C.TAU_RUN, C.TAU_TUMBLE):
        ctx.progress(f"calibration: tau_run {p.tau_run} s, tau_tumble {p.tau_tumble} s differ from the paper's")
    gamma = reversal_rate_for(p.tau_p_target, p.tau_run, p.tau_tumble, rot_diffusion=p.rot_diffusion)
    if abs(p.pivot_reversal_rate - gamma) > 0.01 * gamma:
        ctx.progress(f"calibration: robots.toml's pivot_reversal_rate {p.pivot_reversal_rate} is not the fit "
                     f"{gamma:.3f}/s: the other studies run another tau_P; update robots.toml")  # fmt: skip
    keys = iter(jax.random.split(jax.random.key(seed), 64))
    records = [{"experiment": "parameters", "table": _parameter_table(p, gamma),
                "gamma_fitted": gamma, "gamma_studies": p.pivot_reversal_rate,
                "tau_p_studies_s": persistence_time(p.tau_run, p.tau_tumble, reversal_rate=p.pivot_reversal_rate,
                                                    rot_diffusion=p.rot_diffusion)}]  # fmt: skip
    analytic = {
        "experiment": "analytic",
        "tau_p_gamma0_s": persistence_time(rot_diffusion=p.rot_diffusion),
        "tau_p_calibrated_s": persistence_time(reversal_rate=gamma, rot_diffusion=p.rot_diffusion),
        "d_calibrated_cm2_s": 1e4 * diffusion_constant(p.v0, reversal_rate=gamma, rot_diffusion=p.rot_diffusion),
        "d_tau_run_8_95_cm2_s": 1e4 * diffusion_constant(
            p.v0, tau_run=tau_run_for_persistence(18.0, rot_diffusion=p.rot_diffusion), rot_diffusion=p.rot_diffusion),
        "d_eff_paper_cm2_s": 1e4 * D_EFF_PAPER,
        "tau_p_for_d_eff_s": 4 * D_EFF_PAPER / (C.TAU_RUN / (C.TAU_RUN + C.TAU_TUMBLE) * p.v0**2),
        "v0_for_d_eff_cm_s": 100 * math.sqrt(4 * D_EFF_PAPER / (C.TAU_RUN / (C.TAU_RUN + C.TAU_TUMBLE) * p.tau_p_target)),
        "gamma_if_tau_p_is_correlation_time": reversal_rate_for(2 * p.tau_p_target, rot_diffusion=p.rot_diffusion),
        "gamma_vs_d_r": {f"{d:g}": reversal_rate_for(p.tau_p_target, rot_diffusion=d) for d in (0.0, 0.005, 0.01, 0.02, 0.03)},
    }  # fmt: skip
    records.append(analytic)

    ctx.progress(f"calibration: {p.seeds} x {p.robots} free run-and-tumble robots, {p.duration:g} s, gamma = {gamma:.3f}/s")
    fits = _persistence_runs(next(keys), p, gamma, p.seeds)
    records.append({"experiment": "persistence", "integrator": "euler", "dt": p.dt, "robots": p.robots,
                    "tau_p_s": [f["tau_p_s"] for f in fits], "d_cm2_s": [f["d_cm2_s"] for f in fits],
                    "ballistic_cm2_s2": [f["ballistic_cm2_s2"] for f in fits]})  # fmt: skip
    straight, incline = {}, {}
    for d in mc.DESIGNS:
        straight[d] = _straight_runs(next(keys), p, d)
        incline[d] = _incline_runs(next(keys), p, d, p.seeds)
        records.append({"experiment": "straight", "design": d, "v0_cm_s": [100 * v for v in straight[d][2]]})
        records.append({"experiment": "incline", "design": d, "integrator": "euler", "kappa_per_d": incline[d][2]})

    ctx.progress(f"integrator check: {p.integrator_seeds} ensembles per scheme")
    for name in p.integrators:
        fits_i = _persistence_runs(next(keys), p, gamma, p.integrator_seeds, name)
        kap = {d: _incline_runs(next(keys), p, d, p.integrator_seeds, name)[2] for d in mc.DESIGNS}
        swarm_msd, contacts = _swarm_runs(next(keys), p, gamma, p.integrator_seeds, name)
        records.append({"experiment": "integrator", "integrator": name, "dt": p.dt * INTEGRATORS[name][1],
                        "tau_p_s": [f["tau_p_s"] for f in fits_i], "d_cm2_s": [f["d_cm2_s"] for f in fits_i],
                        "kappa_aligner_per_d": kap["aligner"], "kappa_fronter_per_d": kap["fronter"],
                        "swarm_msd_5s_cm2": swarm_msd, "swarm_contacts_per_robot": contacts})  # fmt: skip
    wall = time.perf_counter() - t0
    for r in records:
        r["device"] = mc.device_label()
        r["command"] = f"evojax-swarm reproduce morphobots_calibration --profile {ctx.profile}"
    records[-1]["wall_s"] = wall
    table, notes = _table(p, gamma, records)
    fig = _figure(p, gamma, straight, incline, fits) if ctx.draw else None
    return mc.write_results(ctx.out_dir, STEM, records, table, fig, notes)


def _ms(values) -> str:
    v = np.asarray(values, float)
    return f"{v.mean():.3g} ± {v.std(ddof=1) if len(v) > 1 else 0:.2g} (n = {len(v)})"


def _table(p, gamma, records) -> tuple[str, str]:
    by = {(r["experiment"], r.get("design"), r.get("integrator")): r for r in records}
    params = by[("parameters", None, None)]["table"]
    rows = [[r["parameter"], r["value"], r["unit"], r["source"]] for r in params]
    table = mc.markdown_table(["parameter", "value", "unit", "source"], rows)
    per = by[("persistence", None, "euler")]
    an = by[("analytic", None, None)]
    meas = mc.markdown_table(["quantity", "paper", "ours (mean ± sd, n ensembles)"], [
        ["tau_P (s)", f"~{p.tau_p_target:g}", _ms(per["tau_p_s"])],
        ["D (cm²/s)", f"D_eff ~ {an['d_eff_paper_cm2_s']:.2f}", _ms(per["d_cm2_s"])],
        ["v0 aligners (cm/s)", "5.2 ± 0.9", _ms(by[("straight", "aligner", None)]["v0_cm_s"])],
        ["v0 fronters (cm/s)", "4.8 ± 0.1", _ms(by[("straight", "fronter", None)]["v0_cm_s"])],
        ["kappa aligners (1/d)", "0.3 ± 10 %", _ms(by[("incline", "aligner", "euler")]["kappa_per_d"])],
        ["kappa fronters (1/d)", "-0.3 ± 20 %", _ms(by[("incline", "fronter", "euler")]["kappa_per_d"])],
    ])  # fmt: skip
    integ = [[r["integrator"], r["dt"], _ms(r["tau_p_s"]), _ms(r["d_cm2_s"]), _ms(r["kappa_aligner_per_d"]),
              _ms(r["swarm_msd_5s_cm2"]), _ms(r["swarm_contacts_per_robot"])]
             for r in records if r["experiment"] == "integrator"]  # fmt: skip
    integ = mc.markdown_table(["scheme", "dt (s)", "tau_P (s)", "D (cm²/s)", "kappa aligners (1/d)",
                               "swarm MSD(5 s, or half the run) (cm²)", "contacts per robot"], integ)  # fmt: skip
    notes = (
        f"## Measured against the paper\n\n{meas}\n\n## Integrator check\n\n{integ}\n\n"
        f"Tumble model: pivots at 45°/s whose direction reverses at gamma = {gamma:.2f}/s (closed form for "
        f"tau_P = {p.tau_p_target:g} s with tau_run 2 s, tau_tumble 4 s, D_r = {p.rot_diffusion}); gamma = 0 gives "
        f"tau_P = {an['tau_p_gamma0_s']:.2f} s. D = p_run v0² tau_P / 4 = {an['d_calibrated_cm2_s']:.1f} cm²/s at "
        f"v0 = {100 * p.v0:g} cm/s whatever the tumble model: the paper's D_eff ~ {an['d_eff_paper_cm2_s']:.2f} cm²/s "
        f"would need tau_P = {an['tau_p_for_d_eff_s']:.2f} s, or a run speed of {an['v0_for_d_eff_cm_s']:.2f} cm/s "
        f"with tau_P = {p.tau_p_target:g} s. The stretched tau_run = 8.95 s (the earlier model of the other studies) gives "
        f"D = {an['d_tau_run_8_95_cm2_s']:.1f} cm²/s. If tau_P were the correlation time (half the crossover), "
        f"gamma = {an['gamma_if_tau_p_is_correlation_time']:.1f}/s. gamma against D_r: {an['gamma_vs_d_r']}. "
        f"{p.seeds} ensembles of {p.robots} free robots, {p.duration:g} s; D from MSD lags {p.diffusive_lags} s. "
        "The claims and their verdicts: fidelity.md."
    )
    return table, notes


def _figure(p, gamma, straight, incline, fits):
    fig, axes = mc.figure(3, width=5.0)
    ax = axes[0]
    for d in mc.DESIGNS:
        t, curve, _ = straight[d]
        v0, sd = V0_MEASURED[d]
        ax.plot(t, 1e4 * curve, "o", ms=3, color=mc.COLOURS[d], label=f"{d}s, simulated")
        ax.fill_between(t, 1e4 * (v0 - sd) ** 2 * t**2, 1e4 * (v0 + sd) ** 2 * t**2, color=mc.COLOURS[d], alpha=0.2)
        ax.plot(t, 1e4 * v0**2 * t**2, "-", color=mc.COLOURS[d], lw=1, label=f"paper: ({100 * v0:.1f} cm/s)² t²")
    ax.set(xscale="log", yscale="log", xlabel="Δt (s)", ylabel="MSD (cm²)", title="Fig. 2D: straight runs")
    ax.legend(fontsize=7)
    ax = axes[1]
    t = np.geomspace(0.1, p.duration / 4, 80)
    tp = np.mean([f["tau_p_s"] for f in fits])
    p_run = C.TAU_RUN / (C.TAU_RUN + C.TAU_TUMBLE)
    d_model = diffusion_constant(p.v0, reversal_rate=gamma, rot_diffusion=p.rot_diffusion)
    ax.plot(t, 1e4 * model_msd(t, p.v0, reversal_rate=gamma, rot_diffusion=p.rot_diffusion), "k-",
            label=f"model, gamma = {gamma:.2f}/s (exact)")  # fmt: skip
    ax.plot(t, 1e4 * model_msd(t, p.v0, rot_diffusion=p.rot_diffusion), color="grey", ls=":", label="gamma = 0 (earlier)")
    ax.plot(t, 1e4 * p_run * p.v0**2 * t**2, "k--", lw=0.7, label="p_run v0² t²")
    ax.plot(t, 1e4 * 4 * d_model * t, "k-.", lw=0.7, label="4 D t")
    ax.plot(t, 1e4 * 4 * D_EFF_PAPER * t, "r-.", lw=0.9, label="4 D_eff t (paper, 4.22 cm²/s)")
    sim = [(f["ballistic_cm2_s2"], f["d_cm2_s"]) for f in fits]
    ax.axvline(p.tau_p_target, color="r", lw=0.8, label=f"paper tau_P ~ {p.tau_p_target:g} s")
    ax.axvline(tp, color="b", lw=0.8, ls="--", label=f"fitted tau_P = {tp:.1f} s ({len(sim)} ensembles)")
    ax.set(xscale="log", yscale="log", xlabel="Δt (s)", ylabel="MSD (cm²)", title="run-and-tumble, tau_run 2 s, tau_tumble 4 s")
    ax.legend(fontsize=7)
    ax = axes[2]
    for d in mc.DESIGNS:
        t_i, theta, _ = incline[d]
        k = mc_kappa(d) * p.incline_mu_f
        exact = np.degrees(2 * np.arctan(np.exp(-k * t_i)))
        ax.plot(t_i, theta, color=mc.COLOURS[d], label=f"{d}s, simulated (mean)")
        ax.plot(t_i, exact, "k:", lw=1)
    ax.set(xlabel="t (s)", ylabel="angle to the force (deg)", title=f"Fig. 3E: incline, mu f = {100 * p.incline_mu_f:g} cm/s; eq. 3 dotted")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


# -- claims ---------------------------------------------------------------------------------------

CLAIMS = (
    Claim("003.calib_tau_p", "run-and-tumble with tau_run = 2 s, tau_tumble = 4 s: persistence time tau_P ~ 18 s",
          "'Individual dynamics' (SM)", "MSD crossover 4 D / ballistic coefficient, s (per ensemble)", paper=18.0),
    Claim("003.calib_d_eff", "effective diffusion constant of a robot D_eff ~ 4.22 (cm²/s)",
          "'Collective phototaxis' (Fig. 6F input)", "long-time MSD / 4t, cm²/s (per ensemble)", paper=4.22),
    Claim("003.calib_v0_aligner", "aligners' nominal speed 5.2 ± 0.9 cm/s", "Fig. 2D, Table 1",
          "ballistic MSD fit of straight runs, cm/s", paper=5.2, paper_range=(4.3, 6.1)),
    Claim("003.calib_v0_fronter", "fronters' nominal speed 4.8 ± 0.1 cm/s", "Fig. 2D, Table 1",
          "ballistic MSD fit of straight runs, cm/s", paper=4.8, paper_range=(4.7, 4.9)),
    Claim("003.calib_kappa_aligner", "aligners kappa = 0.3 / d ± 10 %", "Table 1, Fig. 3F",
          "eq. 3 fit of the incline orientation, 1/d", paper=0.3, paper_range=(0.27, 0.33)),
    Claim("003.calib_kappa_fronter", "fronters kappa = -0.3 / d ± 20 %", "Table 1, Fig. 3F",
          "eq. 3 fit of the incline orientation, 1/d", paper=-0.3, paper_range=(-0.36, -0.24)),
)  # fmt: skip


@mc.measured
def measure(out_dir) -> dict[str, Sample]:
    """The claims from ``morphobots_calibration.jsonl`` (ensembles of free robots)."""
    recs = mc.read_records(out_dir, STEM)
    by = {(r["experiment"], r.get("design"), r.get("integrator")): r for r in recs}
    if ("persistence", None, "euler") not in by:
        return {}
    per, unit = by[("persistence", None, "euler")], "ensembles"
    out = {"003.calib_tau_p": Sample(per["tau_p_s"], unit), "003.calib_d_eff": Sample(per["d_cm2_s"], unit)}
    for d in mc.DESIGNS:
        out[f"003.calib_v0_{d}"] = Sample(by[("straight", d, None)]["v0_cm_s"], unit)
        out[f"003.calib_kappa_{d}"] = Sample(by[("incline", d, "euler")]["kappa_per_d"], unit)
    return out


STUDY = register_study(Study(
    name="morphobots_calibration",
    seed="003",
    title="Single-robot calibration: MSD and tau_P, D_eff, v0, incline kappa (Figs. 2D, 3; 'Individual dynamics')",
    paper=mc.PAPER,
    claims=CLAIMS,
    scenarios=("morphobots/calibration",),
    replications="ensembles of free robots: 2 x 8 (quick), 8 x 64 (default); integrator check 2 (Euler only) / 8 per scheme",
    post_evaluation="none (no evolution: single robots and a small swarm simulated)",
    outputs=("morphobots_calibration.jsonl", "morphobots_calibration.md", "morphobots_calibration.png"),
    profiles={
        "quick": Profile("2 ensembles of 8 robots, 120 s; integrator check: Euler only, swarm of 8 for 4 s"),
        "default": Profile("8 ensembles of 64 robots, 900 s; integrator check 8 ensembles per scheme, swarm 60 s (a CPU in minutes)"),
    },
    run=run,
    measure=measure,
))  # fmt: skip
