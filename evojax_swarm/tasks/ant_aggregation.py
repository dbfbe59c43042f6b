"""Aggregation while locomoting: five AntBullet robots, one shared controller (MJX).

Pagliuca, Vitanza et al., "Enhancing Aggregation in Locomotor Multi-Agent Systems:
a Theoretical Framework" (seed 004), §3-4, Tables 2-3, eqs. 1-6:

- five ants (:mod:`evojax_swarm.physics.mjx.ants`) start in a cross, one
  genome cloned on every ant (homogeneous, ``team_size == 1``): an MLP
  28 -> 50 tanh -> 8 linear (Table 3). The ant is named by ``ant_model``
  (``ANT_MODELS`` there): ``"antbullet"``, PyBullet's AntBullet ant (hips +-40 deg,
  ankles 30..100 deg, floor friction 1.5 x 0.8, 250 N m per unit command; each number's
  source in that module's docstring), the paper scenario's; ``"v1"``, the standard
  MuJoCo ant's numbers (hips +-30 deg, ankles 30..70 deg, friction 1, 150 N m), the
  model of the runs committed before it and of the variant scenarios that keep them;
- control step 0.0165 s = 4 physics steps of 0.0165 / 4 s (AntBullet's frame skip);
  episodes of up to ``n_steps = 1000`` control steps, ended when any ant falls:
  torso height below 0.26 m (AntBullet's "alive" test: the torso sphere has a
  radius of 0.25 m and scrapes the floor). A fixed-length masked scan: from the
  step in which an ant falls (that step still scores, as in AntBullet's loop) the
  world is frozen and nothing more is scored; a non-finite physics step counts as
  a fall and is discarded;
- noise: every hinge starts at U(-0.1, 0.1) rad (§4, "a small amount of noise is
  added to the joints' initial positions"): ``start_pose = "antbullet"`` is
  AntBullet's reset, the hinges at 0 + U(-0.1, 0.1) (the ankles below their
  ranges, so the joint limits fold the legs down in the first steps) and the torso
  at ant.xml's 0.75 m (pybullet's ``pybullet_envs/robot_locomotors.py``,
  ``WalkerBase.robot_specific_reset``: ``reset_current_position(uniform(-0.1,
  0.1), 0)`` on every joint); ``"rest"`` (ours, the runs before issue 23) adds the
  noise to a standing pose, the ankles at mid range (:func:`~evojax_swarm.physics.
  mjx.ants.start_qpos`). Observations get U(-0.1, 0.1) and motor outputs
  U(-0.01, 0.01) (Table 3's "input noise" / "output noise"; the paper's §4 ties
  "input noise" to the joints' initial positions, so ``obs_noise = 0`` reads Table 3
  that way).

Observation of one ant, f32[28] (Table 2 = AntBullet's state; clipped to [-5, 5]):

==========  ==============================================  ====================
index       input                                           units
==========  ==============================================  ====================
0           z - z_init: torso height minus its start value   m
1, 2        sin, cos of angle_to_target                      -
3, 4, 5     0.3 v_x, 0.3 v_y, 0.3 v_z: torso velocity in     0.3 m/s
            the heading frame (world frame turned by -yaw)
6, 7        roll, pitch of the torso (Z-Y-X Euler angles)    rad
8 + 2j      position of joint j scaled onto [-1, 1] over     -
            its range: 2 (q - mid) / (hi - lo)
9 + 2j      0.1 x angular velocity of joint j                0.1 rad/s
24..27      foot contact with the floor (1/0): legs 1..4     -
            (front_left, front_right, left_back, right_back)
==========  ==============================================  ====================

Joints j = 0..7 are hip_1, ankle_1, ..., hip_4, ankle_4; output j drives joint j
(motor value m_j clipped to [-1, 1], torque ``gear`` m_j: 250 m_j N m for
``"antbullet"``, 150 m_j for ``"v1"``). angle_to_target =
atan2(t_y - y, t_x - x) - yaw, with (x, y) the ant's position: the mean of the
centres of mass of its 13 bodies (AntBullet's ``body_xyz``), and the walk target
t = ``target`` = (1000, 0) m (AntBullet's, shared by the five ants: they walk towards
+x). A foot touches the floor when its sphere penetrates it (the contact MuJoCo makes).
Positions and foot contacts are read from the last physics substep's kinematics
(4 ms old); heights, attitudes and velocities from the current state.

``mate_sensor = true`` (ours: the "communication mechanisms among the agents" the
paper's §6 proposes; Table 2 gives an ant no sensor of its mates) appends three inputs,
a range-and-bearing sensor like the e-puck's board, with the same input noise (the
policy becomes 31 -> 50 tanh -> 8)::

    28, 29   sin, cos of the bearing of the centroid of the ant's four mates, in its
             heading frame (atan2 of c_i - pos_i, minus yaw), c_i = mean_{j != i} pos_j
    30       the range |c_i - pos_i| (m)

Fitness components (per control step, per ant i, summed over the episode; eqs. 2-5):

- P_i, the locomotion reward, read as ``progress`` says (``ANT_PROGRESS``):
  ``"target"`` (the paper's: "progressing toward a target (P)", §5), AntBullet's
  progress: pybullet's ``WalkerBase.calc_potential`` (``robot_locomotors.py``) is
  the potential -|t - pos| / dt, with ``pos`` the planar ``body_xyz`` (the mean of
  the parts' positions, as here), t the walk target (1000, 0) m and dt the control
  step (``scene.dt`` = 0.0165 s), and ``WalkerBaseBulletEnv.step``
  (``gym_locomotion_envs.py``) rewards ``progress = potential - potential_old``
  each step, the old potential first taken at the reset. So P = (|t - pos(t-1)| -
  |t - pos(t)|) / dt, in m/s towards the target; summed over an episode it is the
  distance gained on the target over dt. Computed as (pos(t) - pos(t-1)) . (2t -
  pos(t-1) - pos(t)) / (|t - pos(t-1)| + |t - pos(t)|) / dt, the same number
  without float32's cancellation of two ~1000 m distances. Table 2's inputs 1-2 are
  sin, cos of the bearing of the same t from the same pos (minus yaw), so
  P = |v| cos(angle_to_target) to first order in dt. ``"displacement"``,
  ||pos_i(t) - pos_i(t-1)|| / dt: eq. 2 as printed (any direction; the runs before
  issue 23). Both are in AntBullet's units (the paper's reported fitness, ~1770 over
  at most 1000 steps with J ~ -0.25 per step, needs P ~ 2 per step: metres per
  second, not metres per 16.5 ms step). It is a key of its own because it is
  orthogonal to how the terms combine: eq. 6 and the ``wide`` fitness are each used
  with both readings;
- D_i = exp(-100 dev_i) (eq. 5), dev_i = mean_{j != i} |1.5 m - d_ij| (``kernel_rate``,
  ``target_distance``), d_ij the planar distance;
- D_wide_i = exp(-dev_i / w), eq. 5's kernel widened from 1 cm to w = ``kernel_width``
  = 0.5 m (ours);
- G_i = min(exp(-(dev_i(t) - dev_i(0)) / w), ``gate_max``), dev_i(0) at the reset: the
  change of the distance error since the start (ours; G = 1 at the start);
- S_i = -0.01 mean_j m_j^2 (eq. 3);  J_i = -0.1 N_j, N_j the joints of ant i
  with |scaled position| > 0.99 (eq. 4, AntBullet's joints-at-limit count).

The fitness F = (1/N) sum_i F_i is the mean over the ants of one named function of
these components (``fitness``, ``ANT_FITNESS``; written for one step of one ant and
vmapped). Eq. 6 cannot produce aggregation: exp(-100 x) is 1/e at a mean deviation of
1 cm (exp(-50) ~ 2e-22 on the 2 m start cross: no gradient an ES can sample), and its
terms add, so walking pays the same with the mates or away from them. The variants
widen the kernel, gate the locomotion pay with it, or both:

- ``eq6`` (the paper, eq. 6 without eq. 1's 0.01 bonus): F_i = P_i + D_i + S_i + J_i;
- ``wide`` (ours): P + D_wide + S + J: eq. 6 with the widened kernel, so staying
  together has a gradient while nothing gates locomotion;
- ``cohesion`` (ours): P D_wide + S + J: an ant is paid for walking in proportion to
  how well it keeps the target distance, so aggregating earns locomotion pay instead
  of competing with it;
- ``cohesion_net`` (ours): (P + J) D_wide + S: as ``cohesion``, the joint-limit penalty
  gated with the locomotion pay;
- ``formation`` (ours): P G + S + J: the gate measured against the start, so the first
  generations see eq. 6 without D, scattering costs and tightening earns (``gate_max``
  = 1: scattering costs, tightening earns nothing extra);
- ``formation_net`` (ours): G (P + J) + S: a gait that earns more than its joint-limit
  penalty pays however far the ants scatter, and keeping the formation scales its net pay.

A nearer shared ``target`` (a waypoint 10 m ahead of the cross, with ``progress =
"target"``) makes the bearing input differ between the ants (up to atan(2 / 10) =
0.2 rad for the outer ones; 1000 m away they see it 0.004 rad apart, under the input
noise), so one cloned controller can steer their courses together.

Every component is returned on its own (``components``: F, P, D, S, J, D_wide, G, PD,
PG, steps, fallen; means over the ants of episode sums), so the trainer logs them per
generation (``mean/P`` ...). Besides them, ``finalize`` logs three numbers that are not
scored: ``travel``, how far the swarm's centre got from where it started (a walk, not a
shuffle on the spot); ``spread``, the mean distance between two ants where the episode
ended (2.73 m on the start cross; aggregated ants are nearer); and ``on_course``, the
cosine between each ant's displacement over the episode and the bearing of the target
from its start, mean over the ants (1: every ant went straight at the target; Fig. 5's
"the agents generally move towards the target").

Runs, results and the history of these variants: ``benchmarks/results/ANTS_HISTORY.md``.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from evojax_swarm import struct
from evojax_swarm.physics.mjx import ants as ants_lib
from evojax_swarm.physics.mjx import stepping
from evojax_swarm.tasks.rollout import EpisodeTask, rollout
from evojax_swarm.tasks.base import register_task
from evojax_swarm.ranges import Range

Array = jax.Array

__all__ = ["AntAggregation", "AntWorld", "torso_tracks", "quat_to_rpy", "ANT_FITNESS", "ANT_PROGRESS"]

OBS_DIM = 28
MATE_INPUTS = 3  # the mate sensor's sin, cos of the bearing and the range to the mates' centroid


@struct.dataclass
class AntWorld:
    data: mjx.Data
    z_init: Array  # f32[n]: torso heights at the start (input 0)
    xy: Array  # f32[n, 2]: ant positions, mean of the bodies' centres of mass
    alive: Array  # bool[]: no ant has fallen yet
    deviation0: Array  # f32[n]: eq. 5's exponent at the reset (the "formation" gate's reference)
    xy0: Array  # f32[n, 2]: the positions at the reset (the swarm's travel, logged)


def quat_to_rpy(quat: Array) -> Array:
    """(w, x, y, z) -> (roll, pitch, yaw): R = Rz(yaw) Ry(pitch) Rx(roll) (PyBullet's convention)."""
    w, x, y, z = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    roll = jnp.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = jnp.arcsin(jnp.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = jnp.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return jnp.stack([roll, pitch, yaw], axis=-1)


def pair_deviation(xy: Array, target_distance: float) -> Array:
    """f32[n, 2] -> f32[n]: mean over the mates j != i of |target_distance - d_ij| (eq. 5's exponent)."""
    n = xy.shape[0]
    diff = xy[:, None, :] - xy[None, :, :]
    # sqrt of a padded square: the diagonal (d_ii = 0) would give a NaN gradient, and it is masked anyway
    off = ~jnp.eye(n, dtype=bool)
    dist = jnp.sqrt(jnp.where(off, jnp.sum(diff * diff, axis=-1), 1.0))
    return jnp.sum(jnp.where(off, jnp.abs(target_distance - dist), 0.0), axis=1) / max(n - 1, 1)


def mean_pair_distance(xy: Array) -> Array:
    """f32[n, 2] -> f32[]: the mean planar distance over the n (n - 1) / 2 pairs."""
    n = xy.shape[0]
    i, j = np.triu_indices(n, 1)
    return jnp.mean(jnp.linalg.norm(xy[i] - xy[j], axis=1))


# -- locomotion reward P: one ant's step, xy and new_xy f32[2] ---------------------------
def displacement(xy: Array, new_xy: Array, target: Array, dt: float) -> Array:
    """Eq. 2 in AntBullet's units: ||pos(t) - pos(t-1)|| / dt, whatever the direction."""
    del target
    return jnp.linalg.norm(new_xy - xy) / dt


def toward_target(xy: Array, new_xy: Array, target: Array, dt: float) -> Array:
    """AntBullet's progress, potential(t) - potential(t-1) with potential = -|t - pos| / dt
    (pybullet's ``WalkerBase.calc_potential``): (|t - pos(t-1)| - |t - pos(t)|) / dt.

    Written as the difference of squares over the sum, a_old - a_new = (pos(t) - pos(t-1))
    . (2 t - pos(t-1) - pos(t)) / (a_old + a_new): the same number, without float32
    cancelling two ~1000 m distances that differ by millimetres."""
    before, after = jnp.linalg.norm(target - xy), jnp.linalg.norm(target - new_xy)
    gained = jnp.dot(new_xy - xy, 2.0 * target - xy - new_xy)
    total = before + after
    return jnp.where(total > 0, gained / jnp.where(total > 0, total, 1.0), 0.0) / dt


ANT_PROGRESS = {"displacement": displacement, "target": toward_target}


# -- fitness functions: one step of one ant, r = its components (f32[] each) -------------
def eq6(r: dict) -> Array:
    """Eq. 6's summand (the paper): locomotion, eq. 5's 1 cm kernel, the two penalties."""
    return r["P"] + r["D"] + r["S"] + r["J"]


def wide(r: dict) -> Array:
    """Eq. 6 with eq. 5's kernel widened to ``kernel_width``: staying together has a gradient."""
    return r["P"] + r["D_wide"] + r["S"] + r["J"]


def cohesion(r: dict) -> Array:
    """Locomotion gated by the widened kernel: walking pays as much as the ant keeps its distance."""
    return r["P"] * r["D_wide"] + r["S"] + r["J"]


def cohesion_net(r: dict) -> Array:
    """``cohesion`` with the joint-limit penalty gated too: D_wide (P + J) + S."""
    return (r["P"] + r["J"]) * r["D_wide"] + r["S"]


def formation(r: dict) -> Array:
    """Locomotion gated by G, the change of the distance error since the start (1 at the reset)."""
    return r["P"] * r["G"] + r["S"] + r["J"]


def formation_net(r: dict) -> Array:
    """``formation`` with the joint-limit penalty gated too: G (P + J) + S."""
    return (r["P"] + r["J"]) * r["G"] + r["S"]


ANT_FITNESS = {"eq6": eq6, "wide": wide, "cohesion": cohesion, "cohesion_net": cohesion_net,
               "formation": formation, "formation_net": formation_net}


@register_task("ant_aggregation")
@dataclasses.dataclass(frozen=True)
class AntAggregation(EpisodeTask):
    """Five ants aggregating while they walk; one genome cloned on every ant."""

    n_agents: int = 5
    n_steps: int = 1000
    spacing: float = 2.0  # m, centre of the cross to each outer ant
    control_dt: float = ants_lib.ANTBULLET_DT
    n_substeps: int = 4
    fall_height: float = 0.26  # m: torso below it = fallen
    joint_noise: float = 0.1  # rad, U(-a, a) on every hinge at reset
    start_pose: str = "antbullet"  # the pose the joint noise is added to (physics.mjx.ants.start_qpos)
    obs_noise: float = 0.1  # U(-a, a) on every input
    action_noise: float = 0.01  # U(-a, a) on every output
    obs_clip: float = 5.0
    target: tuple[float, float] = (1000.0, 0.0)  # m: walk target of every ant
    target_distance: float = 1.5  # m (eq. 5)
    kernel_rate: float = 100.0  # 1/m (eq. 5)
    fitness: str = "eq6"  # a name in ANT_FITNESS
    kernel_width: float = 0.5  # m: D_wide's and G's kernel (the "wide", "cohesion*" and "formation*" fitnesses)
    gate_max: float = math.inf  # G capped here (1: scattering costs, tightening earns nothing)
    progress: str = "target"  # how P is read: a name in ANT_PROGRESS
    mate_sensor: bool = False  # ours: + range and bearing of the mates' centroid (inputs 28-30)
    ant_model: str = "antbullet"  # a name in physics.mjx.ants.ANT_MODELS ("v1": the runs before it)
    ant_contacts: bool = True
    max_ant_pairs: int = 8  # ant-ant geom pairs kept per geom-type group (MJX broad phase)
    torso_floor: bool = False  # the torso's floor contact (only ever touches after a fall: physics.mjx.ants)
    solver: str = ants_lib.SOLVER.solver  # CG, 4 iterations, 4 line-search steps (physics.mjx.ants)
    solver_iterations: int = ants_lib.SOLVER.iterations
    ls_iterations: int = ants_lib.SOLVER.ls_iterations
    jacobian: str = "auto"
    cholesky: str = "auto"

    default_policy = ("mlp", {"n_hidden": 50, "hidden_activation": "tanh", "output_activation": "linear"})

    ranges = {
        "n_agents": Range(lo=2, hi=5),
        "spacing": Range(lo=0, lo_open=True),
        "control_dt": Range(lo=0, lo_open=True),
        "n_substeps": Range(lo=1),
        "fall_height": Range(lo=0),
        "joint_noise": Range(lo=0),
        "obs_noise": Range(lo=0),
        "action_noise": Range(lo=0),
        "obs_clip": Range(lo=0, lo_open=True),
        "target_distance": Range(lo=0),
        "kernel_rate": Range(lo=0, lo_open=True),
        "kernel_width": Range(lo=0, lo_open=True),
        "gate_max": Range(lo=1, finite=False),
        "max_ant_pairs": Range(lo=0),
        "solver_iterations": Range(lo=1),
        "ls_iterations": Range(lo=1),
    }

    def __post_init__(self):
        if not 2 <= self.n_agents <= 5:
            raise ValueError(f"the cross holds 2 to 5 ants, got n_agents={self.n_agents}")
        if self.fitness not in ANT_FITNESS:
            raise ValueError(f"unknown fitness {self.fitness!r} (known: {', '.join(ANT_FITNESS)})")
        if self.progress not in ANT_PROGRESS:
            raise ValueError(f"unknown progress {self.progress!r} (known: {', '.join(ANT_PROGRESS)})")
        if self.n_substeps < 1:
            raise ValueError(f"n_substeps must be >= 1, got {self.n_substeps}")
        if self.control_dt <= 0 or self.kernel_width <= 0 or self.kernel_rate <= 0:
            raise ValueError("control_dt, kernel_width and kernel_rate must be > 0")
        if not self.gate_max >= 1.0:
            raise ValueError(f"gate_max must be >= 1 (G = 1 at the start), got {self.gate_max}")
        if len(self.target) != 2:
            raise ValueError(f"target is (x, y), got {self.target!r}")
        if self.start_pose not in ("rest", "antbullet"):
            raise ValueError(f"unknown start_pose {self.start_pose!r} (known: rest, antbullet)")
        if self.ant_model not in ants_lib.ANT_MODELS:
            raise ValueError(f"unknown ant_model {self.ant_model!r} (known: {', '.join(ants_lib.ANT_MODELS)})")
        least = ants_lib.min_spacing(self.start_pose, self.geometry)
        if self.spacing < least:
            raise ValueError(f"spacing {self.spacing} m: neighbours' feet would interlock at the start in the "
                             f"{self.start_pose} pose (>= {least:.2f})")
        object.__setattr__(self, "target", tuple(float(t) for t in self.target))
        self.solver_options  # noqa: B018  (validates the solver fields now, not at trace time)
        super().__post_init__()

    # -- structure ------------------------------------------------------------------
    @property
    def obs_dim(self) -> int:
        return OBS_DIM + (MATE_INPUTS if self.mate_sensor else 0)

    @property
    def act_dim(self) -> int:
        return ants_lib.N_JOINTS

    @property
    def physics_dt(self) -> float:
        return self.control_dt / self.n_substeps

    @property
    def geometry(self) -> ants_lib.AntGeometry:
        """The ant model's numbers (``ant_model``)."""
        return ants_lib.ANT_MODELS[self.ant_model]

    @property
    def swarm(self) -> ants_lib.AntSwarmModel:
        return ants_lib.build(self.spacing, self.physics_dt, self.geometry, self.max_ant_pairs,
                              self.ant_contacts, self.n_agents, self.torso_floor)

    @property
    def solver_options(self) -> stepping.SolverOptions:
        return stepping.SolverOptions(self.solver, self.solver_iterations, self.ls_iterations, self.jacobian, self.cholesky)

    @property
    def mjx_model(self) -> mjx.Model:
        return _mjx_model(self.swarm, self.solver_options, jax.default_backend())

    # -- the world ----------------------------------------------------------------
    def ant_xy(self, data: mjx.Data) -> Array:
        """f32[n, 2]: mean of the centres of mass of each ant's bodies (AntBullet's body_xyz)."""
        return jnp.mean(data.xipos[jnp.asarray(self.swarm.ant_bodies)][..., :2], axis=1)

    def initial_qpos(self, key: Array) -> Array:
        """f32[nq]: the ``start_pose`` with U(-joint_noise, joint_noise) added to every hinge."""
        sw = self.swarm
        hinges = jnp.asarray(sw.hinge_qpos).reshape(-1)
        noise = jax.random.uniform(key, hinges.shape, minval=-self.joint_noise, maxval=self.joint_noise)
        return jnp.asarray(ants_lib.start_qpos(sw, self.start_pose), jnp.float32).at[hinges].add(noise)

    def reset(self, key: Array) -> AntWorld:
        sw, mx = self.swarm, self.mjx_model
        qpos = self.initial_qpos(key)
        data = mjx.kinematics(mx, mjx.make_data(mx).replace(qpos=qpos))
        xy = self.ant_xy(data)
        return AntWorld(data=data, z_init=qpos[jnp.asarray(sw.root_qpos) + 2], xy=xy, alive=jnp.array(True),
                        deviation0=pair_deviation(xy, self.target_distance), xy0=xy)

    def joint_positions(self, data: mjx.Data) -> Array:
        """f32[n, 8]: joint angles scaled onto [-1, 1] over their ranges."""
        rng = jnp.asarray(self.swarm.hinge_range, jnp.float32)
        mid, half = 0.5 * (rng[:, 0] + rng[:, 1]), 0.5 * (rng[:, 1] - rng[:, 0])
        return (data.qpos[jnp.asarray(self.swarm.hinge_qpos)] - mid) / half

    def sensors(self, world: AntWorld) -> Array:
        """The noise-free, clipped Table 2 inputs: f32[n, 28] (indices in the module docstring);
        f32[n, 31] with ``mate_sensor`` (inputs 28-30)."""
        sw, data = self.swarm, world.data
        root = data.qpos[jnp.asarray(sw.root_qpos)[:, None] + jnp.arange(7)]
        velocity = data.qvel[jnp.asarray(sw.root_dof)[:, None] + jnp.arange(3)]  # world frame
        rpy = quat_to_rpy(root[:, 3:7])
        yaw = rpy[:, 2]
        to_target = jnp.asarray(self.target, jnp.float32) - world.xy
        angle = jnp.arctan2(to_target[:, 1], to_target[:, 0]) - yaw
        c, s = jnp.cos(yaw), jnp.sin(yaw)
        v_heading = jnp.stack([c * velocity[:, 0] + s * velocity[:, 1], -s * velocity[:, 0] + c * velocity[:, 1],
                               velocity[:, 2]], axis=1)
        joints = jnp.stack([self.joint_positions(data), 0.1 * data.qvel[jnp.asarray(sw.hinge_dof)]], axis=-1)
        foot_gap = data.geom_xpos[jnp.asarray(sw.foot_geom)][..., 2] - sw.geometry.foot_radius
        contact = (foot_gap < 0.0).astype(jnp.float32)
        obs = jnp.concatenate([
            (root[:, 2] - world.z_init)[:, None],
            jnp.sin(angle)[:, None],
            jnp.cos(angle)[:, None],
            0.3 * v_heading,
            rpy[:, :2],
            joints.reshape(self.n_agents, 2 * ants_lib.N_JOINTS),
            contact,
        ], axis=1)
        if self.mate_sensor:
            n = self.n_agents
            to_mates = (jnp.sum(world.xy, axis=0) - world.xy) / (n - 1) - world.xy  # to the mean of the others
            bearing = jnp.arctan2(to_mates[:, 1], to_mates[:, 0]) - yaw
            obs = jnp.concatenate([obs, jnp.sin(bearing)[:, None], jnp.cos(bearing)[:, None],
                                   jnp.linalg.norm(to_mates, axis=1)[:, None]], axis=1)
        return jnp.clip(obs, -self.obs_clip, self.obs_clip)

    def observe(self, key: Array, world: AntWorld) -> Array:
        obs = self.sensors(world)
        return obs + jax.random.uniform(key, obs.shape, minval=-self.obs_noise, maxval=self.obs_noise)

    def act(self, key: Array, world: AntWorld, thetas: Array, obs: Array) -> Array:
        actions = jax.vmap(self.policy.apply)(thetas, obs)
        return actions + jax.random.uniform(key, actions.shape, minval=-self.action_noise, maxval=self.action_noise)

    def step(self, key: Array, world: AntWorld, actions: Array) -> AntWorld:
        del key  # the physics is deterministic; the noise is drawn in observe and act
        sw = self.swarm
        motors = jnp.clip(actions, -1.0, 1.0)
        ctrl = jnp.zeros(sw.model.nu, jnp.float32).at[jnp.asarray(sw.actuator).reshape(-1)].set(motors.reshape(-1))
        new = stepping.substeps(self.mjx_model, world.data.replace(ctrl=ctrl), self.n_substeps, self.solver_options)
        finite = jnp.all(jnp.isfinite(new.qpos)) & jnp.all(jnp.isfinite(new.qvel))
        keep = world.alive & finite  # a fallen world stays frozen; a blown-up step is discarded
        data = jax.tree.map(lambda a, b: jnp.where(keep, a, b), new, world.data)
        height = data.qpos[jnp.asarray(sw.root_qpos) + 2]
        alive = keep & jnp.all(height >= self.fall_height)
        return struct.replace(world, data=data, xy=self.ant_xy(data), alive=alive)

    # -- fitness ------------------------------------------------------------------
    def step_rewards(self, xy: Array, new_xy: Array, motors: Array, joint_positions: Array,
                     deviation0: Array | None = None) -> dict:
        """Eqs. 2-5 for one control step, per ant (f32[n] each), and the variants' kernels.

        xy, new_xy: f32[n, 2] positions before and after; motors: f32[n, 8] in [-1, 1];
        joint_positions: f32[n, 8] after the step, scaled onto [-1, 1]; deviation0: f32[n],
        eq. 5's exponent at the reset (gives the "formation" gate G; without it G = 1).
        """
        progress = functools.partial(ANT_PROGRESS[self.progress], target=jnp.asarray(self.target, jnp.float32),
                                     dt=self.control_dt)
        p = jax.vmap(progress)(xy, new_xy)
        deviation = pair_deviation(new_xy, self.target_distance)
        return {
            "P": p,
            "D": jnp.exp(-self.kernel_rate * deviation),
            "S": -0.01 * jnp.mean(motors * motors, axis=1),
            "J": -0.1 * jnp.sum(jnp.abs(joint_positions) > 0.99, axis=1).astype(jnp.float32),
            "D_wide": jnp.exp(-deviation / self.kernel_width),
            "G": (jnp.ones_like(deviation) if deviation0 is None
                  else jnp.minimum(jnp.exp(-(deviation - deviation0) / self.kernel_width), self.gate_max)),
        }

    def step_fitness(self, r: dict) -> Array:
        """F per ant for one step (f32[n]): the ``fitness`` function of each ant's components."""
        return jax.vmap(ANT_FITNESS[self.fitness])(r)

    def init_score(self, world: AntWorld):
        zero = jnp.zeros(self.n_agents, jnp.float32)
        return {"F": zero, "P": zero, "D": zero, "S": zero, "J": zero, "D_wide": zero, "PD": zero,
                "G": zero, "PG": zero, "steps": jnp.zeros((), jnp.float32)}

    def score(self, score, world: AntWorld, new_world: AntWorld, actions: Array):
        r = self.step_rewards(world.xy, new_world.xy, jnp.clip(actions, -1.0, 1.0),
                              self.joint_positions(new_world.data), world.deviation0)
        r["PD"] = r["P"] * r["D_wide"]
        r["PG"] = r["P"] * r["G"]
        r["F"] = self.step_fitness(r)
        live = world.alive.astype(jnp.float32)  # the step in which an ant falls still counts
        out = {k: score[k] + live * r[k] for k in r}
        out["steps"] = score["steps"] + live
        return out

    def finalize(self, score, world: AntWorld):
        components = {k: jnp.mean(v)[None] for k, v in score.items() if k != "steps"}
        components["steps"] = score["steps"][None]
        components["fallen"] = (~world.alive).astype(jnp.float32)[None]
        # not scored: how far the swarm's centre went (a walk, not a shuffle on the spot)
        # and the ants' mean pairwise distance where the episode ended (together or scattered)
        components["travel"] = jnp.linalg.norm(jnp.mean(world.xy - world.xy0, axis=0))[None]
        components["spread"] = mean_pair_distance(world.xy)[None]
        components["on_course"] = jnp.mean(self.course_to_target(world.xy0, world.xy))[None]
        return components["F"], components

    def course_to_target(self, xy0: Array, xy: Array) -> Array:
        """f32[n]: the cosine between each ant's course (its displacement from ``xy0`` to ``xy``,
        f32[n, 2] each) and the bearing of the target from where it started (0 for an ant that
        did not move)."""
        moved = xy - xy0
        to_target = jnp.asarray(self.target, jnp.float32) - xy0
        norm = jnp.linalg.norm(moved, axis=1) * jnp.linalg.norm(to_target, axis=1)
        return jnp.where(norm > 0, jnp.sum(moved * to_target, axis=1) / jnp.where(norm > 0, norm, 1.0), 0.0)

    # -- pictures -------------------------------------------------------------------
    def record(self, key: Array, theta: Array) -> dict[str, np.ndarray]:
        """One episode of ``theta`` (:func:`torso_tracks`): ``xy`` f32[T, n, 2], ``alive`` bool[T]."""
        xy, alive = torso_tracks(self, jnp.asarray(theta), key)
        return {"xy": xy, "alive": alive}


@functools.lru_cache(maxsize=16)
def _mjx_model(swarm: ants_lib.AntSwarmModel, options: stepping.SolverOptions, backend: str) -> mjx.Model:
    with jax.ensure_compile_time_eval():  # concrete arrays even when first asked for during a trace
        return stepping.put_model(swarm.model, options, backend)


# -- trajectories ---------------------------------------------------------------
def _record_every(n_steps: int, frames: int = 200) -> int:
    every = max(1, n_steps // frames)
    while n_steps % every:
        every -= 1
    return every


_TRACKS: dict = {}


def torso_tracks(task: AntAggregation, theta: Array, key: Array):
    """One episode of ``theta``: (positions f32[T, n, 2], alive bool[T]) every few steps (T <= 200)."""
    every = _record_every(task.n_steps)
    fn = _TRACKS.get(task)
    if fn is None:

        def run(key, theta):
            _, _, traj = rollout(task, key, theta[None], record_every=every)
            return traj.xy, traj.alive

        fn = _TRACKS[task] = jax.jit(run)
    xy, alive = fn(key, jnp.asarray(theta, jnp.float32))
    return np.asarray(xy), np.asarray(alive)
