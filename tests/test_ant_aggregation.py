"""The ant-aggregation task (seed 004): Table 2 inputs, eqs. 2-6, fall masking, one compiled
generation, and its studies on the one run loop (resume, the ES centre's post-evaluation, the
committed runs read back).

MJX compiles are what these tests cost (tens of seconds each on a loaded 2-core CPU). The fast
ones share one quick-profile experiment (``quick``, module-scoped): one compiled generation,
one compiled post-evaluation and one compiled episode recording serve every test that runs
the ants, and the registry test of the studies (tests/test_studies.py) meets the same
post-evaluation and recording again (same task, cached). Tests marked ``slow`` run with ``-m slow``.
"""

import dataclasses
import json
import math
import shutil
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from evojax_swarm import experiment
from evojax_swarm.experiment import ConfigError, apply_overrides, build, load_scenario
from evojax_swarm.io import checkpoint
from evojax_swarm.io.metrics import read_metrics
from evojax_swarm.physics.mjx import ants
from evojax_swarm.studies import STUDIES
from evojax_swarm.studies import ant_aggregation_common as common
from evojax_swarm.studies.ant_aggregation_variants import VARIANTS, write_compare
from evojax_swarm.studies.base import StudyContext
from evojax_swarm.studies.runner import reproduce
from evojax_swarm.tasks import TASKS, make_task
from evojax_swarm.tasks.rollout import rollout
from evojax_swarm.tasks.ant_aggregation import (
    ANT_FITNESS,
    ANT_PROGRESS,
    AntAggregation,
    AntWorld,
    mean_pair_distance,
    pair_deviation,
    toward_target,
)

# The module-scoped fixtures compile once: every test of this module runs on one xdist worker
# (--dist loadgroup in pyproject.toml).
pytestmark = pytest.mark.xdist_group("ant_aggregation")

# Short episodes, one physics step per control step: every MJX compile here is small.
FAST = dict(n_steps=4, n_substeps=1, control_dt=0.0165 / 4)
# the standard ant of ``ants.build()``'s default, which the hand-set poses are written for
V1 = dict(ant_model="v1")
RESULTS = Path(__file__).resolve().parent.parent / "benchmarks" / "results"
# the quick profile of the scenario and of the study, saved after every generation
QUICK = ["chunk=1", "checkpoint_every=1"]


@pytest.fixture(scope="module")
def quick(quick_experiment):
    """The study's quick experiment (its task exactly the study's), built once: every run of it
    shares one compiled generation, post-evaluation and recording (with tests/test_tasks.py's
    generation of the ants: the same experiment, from tests/conftest.py)."""
    return quick_experiment("ant_aggregation", *QUICK)


def test_registered_with_the_paper_structure():
    task = make_task("ant_aggregation")
    assert isinstance(task, AntAggregation) and "ant_aggregation" in TASKS
    assert (task.obs_dim, task.act_dim, task.team_size, task.n_agents) == (28, 8, 1, 5)
    assert task.dim == 50 * 29 + 8 * 51  # 28 -> 50 tanh -> 8 linear, with biases
    assert task.policy.hidden_activation == "tanh" and task.policy.output_activation == "linear"
    assert math.isclose(task.physics_dt, 0.0165 / 4) and task.n_steps == 1000
    sw = task.swarm
    m = sw.model
    assert (m.nq, m.nv, m.nu) == (5 * 15, 5 * 14, 40)
    np.testing.assert_array_equal(sw.actuator, np.arange(40).reshape(5, 8))
    np.testing.assert_allclose(np.degrees(sw.hinge_range[:2]), [[-40, 40], [30, 100]], atol=1e-9)  # AntBullet's
    assert m.npair == 10 * 25  # torso + 4 shins against torso + 4 shins of every other ant
    # the paper's readings (issue 23): AntBullet's progress and reset; no torso-floor contact
    assert (task.progress, task.start_pose, task.torso_floor) == ("target", "antbullet", False)
    assert task.ant_model == "antbullet"
    torsos = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"ant{i}_torso_geom") for i in range(5)]
    assert np.all(m.geom_conaffinity[torsos] == 0)  # only a fallen ant's torso would touch the floor
    assert np.all(m.geom_conaffinity[sw.foot_geom.reshape(-1)] == 1)  # the feet stand on the floor
    # the contact slots MJX allocates (its make_condim, no compile): 20 foot-floor + 3 x 8 ant-ant; with the
    # torso's floor contact 5 more; 4 ant-ant slots a group, 12 fewer; no pair inside one ant
    from mujoco.mjx._src import collision_driver

    def slots(t):
        dims = collision_driver.make_condim(t.swarm.model)
        return len(dims), int(np.sum(np.where(dims == 1, 1, 2 * (dims - 1))))  # pyramidal: 2 (condim - 1) rows
    assert slots(task) == (44, 104)  # + 40 joint-limit rows = 144
    assert slots(AntAggregation(torso_floor=True)) == (49, 124)
    assert slots(AntAggregation(max_ant_pairs=4)) == (32, 92)
    ant_of = {int(b): i for i, bodies in enumerate(sw.ant_bodies) for b in bodies}
    pairs = list(collision_driver.geom_pairs(m))
    assert len(pairs) == 250 + 20 and not any(
        ant_of.get(int(m.geom_bodyid[g1]), -1) == ant_of.get(int(m.geom_bodyid[g2]), -2) for g1, g2, _ in pairs)
    # the cross: centre + 4 at 2 m
    np.testing.assert_allclose(sw.start_xy, [[0, 0], [2, 0], [0, 2], [-2, 0], [0, -2]])
    # an unknown name: one line that lists the known ones (the scenario loader shows it as is)
    with pytest.raises(ValueError, match=r"^unknown fitness 'nope' \(known: eq6, wide, cohesion, cohesion_net, "
                                         r"formation, formation_net\)$"):
        AntAggregation(fitness="nope")
    with pytest.raises(ValueError, match=r"^unknown progress 'nope' \(known: displacement, target\)$"):
        AntAggregation(progress="nope")
    with pytest.raises(ConfigError, match=r"^\[task\] unknown fitness 'paper' \(known: eq6, .*\)$"):
        build(apply_overrides(load_scenario("ant_aggregation"), ["task.fitness=paper"]))
    with pytest.raises(ConfigError, match="unknown key 'task.fitness_variant'"):  # the old flag is gone
        build(apply_overrides(load_scenario("ant_aggregation"), ["task.fitness_variant=paper"]))
    with pytest.raises(ValueError, match="gate_max"):
        AntAggregation(gate_max=0.5)
    with pytest.raises(ValueError, match="interlock"):
        AntAggregation(spacing=1.0)
    with pytest.raises(ValueError, match=r"interlock at the start in the antbullet pose \(>= 1.76\)"):
        AntAggregation(spacing=1.7)  # legs horizontal at the reset: they reach 0.88 m along x
    assert AntAggregation(spacing=1.7, start_pose="rest").spacing == 1.7
    with pytest.raises(ValueError, match="unknown start_pose"):
        AntAggregation(start_pose="nope")
    with pytest.raises(ValueError, match=r"^unknown ant_model 'nope' \(known: v1, antbullet\)$"):
        AntAggregation(ant_model="nope")


def _named(m, kind, names):
    return np.asarray([mujoco.mj_name2id(m, kind, n) for n in names])


def test_the_paper_scenario_has_antbullets_ant():
    """The paper scenario's model, read from the compiled mjModel, has the numbers of pybullet's
    AntBullet ant (mjcf/ant.xml's joint ranges and friction, its floor's friction combined by
    Bullet's product, robot_locomotors.py's power x power_coef = 2.5 x 100 N m per unit command);
    the variant scenarios keep the standard ant of the committed runs."""
    task = build(load_scenario("ant_aggregation")).task
    assert task.ant_model == "antbullet"
    sw = task.swarm
    m = sw.model
    J, G = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_GEOM
    for i in range(5):
        hips = _named(m, J, [f"ant{i}_hip_{k}" for k in range(1, 5)])
        ankles = _named(m, J, [f"ant{i}_ankle_{k}" for k in range(1, 5)])
        np.testing.assert_allclose(np.degrees(m.jnt_range[hips]), [[-40, 40]] * 4, atol=1e-9)
        np.testing.assert_allclose(np.degrees(m.jnt_range[ankles]), [[30, 100], [-100, -30], [-100, -30], [30, 100]],
                                   atol=1e-9)
    assert np.all(m.jnt_limited[m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE])
    # every actuator: 250 N m at a command of 1, commands clipped to [-1, 1]
    np.testing.assert_array_equal(m.actuator_gear[:, 0], 250.0)
    np.testing.assert_array_equal(m.actuator_ctrlrange, [[-1.0, 1.0]] * m.nu)
    assert np.all(m.actuator_ctrllimited)
    # the ant's geoms: ant.xml's friction 1.5; the floor (priority 1: its friction is every floor
    # contact's) 1.5 x 0.8 = 1.2, the product Bullet gives an ant on the stadium's plane
    floor = mujoco.mj_name2id(m, G, "floor")
    ant = np.setdiff1d(np.arange(m.ngeom), [floor])
    np.testing.assert_allclose(m.geom_friction[ant, 0], 1.5)
    assert m.geom_friction[floor, 0] == pytest.approx(1.5 * 0.8)
    assert m.geom_priority[floor] > m.geom_priority[ant].max()
    # the foot spheres are massless contact geoms at the shins' tips, the shin capsule's end cap
    feet = sw.foot_geom.reshape(-1)
    shins = _named(m, G, [f"ant{i}_shin{k}_geom" for i in range(5) for k in range(1, 5)])
    np.testing.assert_allclose(m.geom_size[feet, 0], m.geom_size[shins, 0])
    assert np.all(m.geom_bodyid[feet] == m.geom_bodyid[shins])
    np.testing.assert_allclose(np.linalg.norm(m.geom_pos[feet], axis=1), 2 * np.linalg.norm(m.geom_pos[shins], axis=1))
    # the variants' ant: the standard one of the committed runs
    v1 = build(load_scenario("ant_aggregation_mates")).task
    mv = v1.swarm.model
    assert v1.ant_model == "v1"
    np.testing.assert_allclose(np.degrees(v1.swarm.hinge_range[:2]), [[-30, 30], [30, 70]], atol=1e-9)
    np.testing.assert_array_equal(mv.actuator_gear[:, 0], 150.0)
    np.testing.assert_array_equal(mv.geom_friction[:, 0], 1.0)
    assert not np.any(mv.geom_priority)


def _hand_pose():
    """C MuJoCo data for a hand-set pose of the five ants (kinematics only)."""
    sw = ants.build()
    m = sw.model
    d = mujoco.MjData(m)
    d.qpos[:] = sw.qpos_init
    r0 = sw.root_qpos[0]
    # ant 0: torso at (0.3, -0.2, 0.55), yaw 90 deg; hips 15 deg, ankles 60 deg (down)
    d.qpos[r0 : r0 + 3] = [0.3, -0.2, 0.55]
    d.qpos[r0 + 3 : r0 + 7] = [math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)]
    d.qpos[sw.hinge_qpos[0]] = np.radians([15, 60, 15, -60, 15, -60, 15, 60])
    d.qvel[sw.root_dof[0] : sw.root_dof[0] + 3] = [1.0, 0.0, 0.5]
    d.qvel[sw.hinge_dof[0]] = np.arange(1, 9)
    # ant 1: raised to 0.8 m, rolled by 0.2 rad (feet in the air), at the hip limits
    r1 = sw.root_qpos[1]
    d.qpos[r1 + 2] = 0.8
    d.qpos[r1 + 3 : r1 + 7] = [math.cos(0.1), math.sin(0.1), 0, 0]
    d.qpos[sw.hinge_qpos[1][0::2]] = math.radians(30)
    mujoco.mj_kinematics(m, d)
    return sw, d


def test_observation_on_a_hand_set_pose():
    task = AntAggregation(**V1, **FAST)
    sw, d = _hand_pose()
    data = mjx.put_data(sw.model, d)
    world = AntWorld(data=data, z_init=jnp.full(5, 0.5), xy=task.ant_xy(data), alive=jnp.array(True),
                     deviation0=jnp.zeros(5), xy0=task.ant_xy(data))
    obs = np.asarray(jax.jit(task.sensors)(world))
    assert obs.shape == (5, 28)
    o = obs[0]
    # the pose is symmetric under quarter turns: the mean of the centres of mass is the torso
    np.testing.assert_allclose(np.asarray(world.xy[0]), [0.3, -0.2], atol=1e-5)
    assert o[0] == pytest.approx(0.05, abs=1e-5)  # z - z_init
    angle = math.atan2(0.2, 1000 - 0.3) - math.pi / 2  # bearing of (1000, 0) minus yaw
    assert o[1] == pytest.approx(math.sin(angle), abs=1e-5)  # ~ -1
    assert o[2] == pytest.approx(math.cos(angle), abs=1e-5)  # ~ 0
    # world velocity (1, 0, 0.5) seen from a heading of +90 deg: (0, -1, 0.5), times 0.3
    np.testing.assert_allclose(o[3:6], [0.0, -0.3, 0.15], atol=1e-5)
    np.testing.assert_allclose(o[6:8], [0.0, 0.0], atol=1e-5)  # roll, pitch
    # hips 15 of [-30, 30] -> 0.5; ankles 60 of [30, 70] -> 0.5, -60 of [-70, -30] -> -0.5
    np.testing.assert_allclose(o[8:24:2], [0.5, 0.5, 0.5, -0.5, 0.5, -0.5, 0.5, 0.5], atol=1e-5)
    np.testing.assert_allclose(o[9:24:2], 0.1 * np.arange(1, 9), atol=1e-5)
    # torso at 0.55: foot centres 0.55 - 0.566 sin 60 = 0.060 < r = 0.08: all four touch
    np.testing.assert_array_equal(o[24:28], [1, 1, 1, 1])
    o1 = obs[1]
    assert o1[0] == pytest.approx(0.3, abs=1e-5)
    assert o1[6] == pytest.approx(0.2, abs=1e-5) and o1[7] == pytest.approx(0.0, abs=1e-5)
    np.testing.assert_allclose(o1[8:24:4], [1.0] * 4, atol=1e-5)  # hips at their upper limit
    np.testing.assert_array_equal(o1[24:28], [0, 0, 0, 0])
    # ants 2-4 in the start pose: joints at mid range, feet 5 cm above the floor
    np.testing.assert_allclose(obs[2:, 8:24:2], 0.0, atol=1e-5)
    np.testing.assert_array_equal(obs[2:, 24:], 0.0)
    # inputs 1-2 are the bearing of P's target from P's position: the progress rate of a short step
    # along the torso's velocity is |v| cos(angle) = cos(a) v_x + sin(a) v_y in the heading frame
    h = 1e-3  # s, along ant 0's world velocity (1, 0)
    moved = world.xy.at[0].add(h * jnp.asarray(d.qvel[sw.root_dof[0]: sw.root_dof[0] + 2], jnp.float32))
    rate = float(toward_target(world.xy[0], moved[0], jnp.asarray(task.target), task.control_dt)) * task.control_dt / h
    assert rate == pytest.approx(o[2] * o[3] / 0.3 + o[1] * o[4] / 0.3, abs=2e-3)
    # the noise stays within U(-0.1, 0.1)
    noisy = np.asarray(task.observe(jax.random.key(0), world))
    assert np.all(np.abs(noisy - obs) <= 0.1 + 1e-6) and np.any(noisy != obs)


def test_mate_sensor_on_a_hand_set_pose():
    """Inputs 28-30 (ours): the bearing of the mates' centroid in the heading frame, and its range."""
    task = AntAggregation(mate_sensor=True, **V1, **FAST)
    assert (task.obs_dim, task.dim) == (31, 50 * 32 + 8 * 51)
    sw, d = _hand_pose()
    data = mjx.put_data(sw.model, d)
    xy = jnp.array([[0.3, -0.2], [2.0, 0.0], [0.0, 2.0], [-2.0, 0.0], [0.0, -2.0]])  # set by hand
    world = AntWorld(data=data, z_init=jnp.full(5, 0.5), xy=xy, alive=jnp.array(True), deviation0=jnp.zeros(5),
                     xy0=xy)
    obs = np.asarray(jax.jit(task.sensors)(world))
    assert obs.shape == (5, 31)
    blind = np.asarray(AntAggregation(**V1, **FAST).sensors(world))
    np.testing.assert_array_equal(obs[:, :28], blind)  # Table 2's inputs unchanged
    # ant 0 (yaw +90 deg): its mates' centroid is the origin, (-0.3, 0.2) away
    bearing = math.atan2(0.2, -0.3) - math.pi / 2
    np.testing.assert_allclose(obs[0, 28:], [math.sin(bearing), math.cos(bearing), math.hypot(0.3, 0.2)], atol=1e-5)
    # ant 2 (yaw 0, at (0, 2)): mates' centroid (0.3 / 4, -2.2 / 4)
    to = (0.075, -0.55 - 2.0)
    np.testing.assert_allclose(obs[2, 28:], [to[1] / math.hypot(*to), to[0] / math.hypot(*to), math.hypot(*to)],
                               atol=1e-5)


def test_fitness_components_on_a_scripted_step():
    task = AntAggregation(n_agents=3, spacing=2.0, progress="displacement", **FAST)  # eq. 2 as printed
    dt = task.control_dt
    xy = jnp.array([[0.0, 0.0], [1.5, 0.0], [0.0, 2.0]])
    new_xy = xy + jnp.array([[0.03, 0.04], [0.0, 0.0], [0.0, 0.0]])  # ant 0 moves 5 cm
    motors = jnp.zeros((3, 8)).at[0].set(1.0).at[1, 0].set(0.5)
    joints = jnp.zeros((3, 8)).at[0, :3].set(1.0).at[1, 0].set(-0.995).at[2, 0].set(0.98)
    r = {k: np.asarray(v) for k, v in task.step_rewards(xy, new_xy, motors, joints).items()}
    np.testing.assert_allclose(r["P"], [0.05 / dt, 0, 0], rtol=1e-5)
    np.testing.assert_allclose(r["S"], [-0.01, -0.01 * 0.25 / 8, 0.0], rtol=1e-5)
    np.testing.assert_allclose(r["J"], [-0.3, -0.1, 0.0], rtol=1e-6)
    # distances after the step: d01 = |(1.47, -0.04)|, d02 = |(0.03, 1.96)|, d12 = 2.5
    d01, d02, d12 = math.hypot(1.47, -0.04), math.hypot(0.03, 1.96), 2.5
    dev = [(abs(1.5 - d01) + abs(1.5 - d02)) / 2, (abs(1.5 - d01) + abs(1.5 - d12)) / 2,
           (abs(1.5 - d02) + abs(1.5 - d12)) / 2]
    np.testing.assert_allclose(r["D"], np.exp(-100 * np.array(dev)), rtol=1e-4, atol=1e-30)
    np.testing.assert_allclose(r["D_wide"], np.exp(-np.array(dev) / 0.5), rtol=1e-5)
    f_paper = task.step_fitness({k: jnp.asarray(v) for k, v in r.items()})
    np.testing.assert_allclose(f_paper, r["P"] + r["D"] + r["S"] + r["J"], rtol=1e-6)
    cohesion = AntAggregation(n_agents=3, fitness="cohesion", **FAST)
    f_var = cohesion.step_fitness({k: jnp.asarray(v) for k, v in r.items()})
    np.testing.assert_allclose(f_var, r["P"] * r["D_wide"] + r["S"] + r["J"], rtol=1e-6)
    # the formation gate: G = exp(-(dev(t) - dev(0)) / w), 1 without a reference, > 1 when the error shrank
    np.testing.assert_allclose(r["G"], 1.0)
    dev0 = jnp.asarray(dev) + jnp.array([0.1, 0.0, -0.2])
    g = np.asarray(task.step_rewards(xy, new_xy, motors, joints, dev0)["G"])
    np.testing.assert_allclose(g, np.exp(np.array([0.1, 0.0, -0.2]) / 0.5), rtol=1e-4)
    capped = AntAggregation(n_agents=3, fitness="formation", gate_max=1.0, **FAST)
    g_capped = np.asarray(capped.step_rewards(xy, new_xy, motors, joints, dev0)["G"])
    np.testing.assert_allclose(g_capped, np.minimum(g, 1.0), rtol=1e-6)
    formation = AntAggregation(n_agents=3, fitness="formation", **FAST)
    r_g = {**{k: jnp.asarray(v) for k, v in r.items()}, "G": jnp.asarray(g)}
    np.testing.assert_allclose(formation.step_fitness(r_g), r["P"] * g + r["S"] + r["J"], rtol=1e-5)
    net = AntAggregation(n_agents=3, fitness="formation_net", gate_max=1.0, **FAST)
    g_net = np.array([0.5, 0.8, 1.0])  # ants 0 and 1 (the ones with joints at a limit) scattered
    r_c = {**r_g, "G": jnp.asarray(g_net)}
    np.testing.assert_allclose(net.step_fitness(r_c), (r["P"] + r["J"]) * g_net + r["S"], rtol=1e-5)
    assert not np.allclose(net.step_fitness(r_c), capped.step_fitness(r_c))  # J gated: a different F
    # progress towards a shared waypoint (AntBullet's reading): ant 0 gains 10 - |(9.97, -0.04)| on it
    toward = AntAggregation(n_agents=3, target=(10.0, 0.0), progress="target", **FAST)
    p_t = np.asarray(toward.step_rewards(xy, new_xy, motors, joints)["P"])
    np.testing.assert_allclose(p_t, [(10.0 - math.hypot(9.97, -0.04)) / dt, 0, 0], rtol=1e-4)
    assert p_t[0] < 0.65 * r["P"][0]  # the 4 cm sideways earn nothing
    wide = AntAggregation(n_agents=3, fitness="wide", **FAST)  # eq. 6 with eq. 5's kernel widened
    np.testing.assert_allclose(wide.step_fitness(r_c), r["P"] + r["D_wide"] + r["S"] + r["J"], rtol=1e-6)
    assert not np.allclose(wide.step_fitness(r_c), f_paper)
    # J gated with P needs a gate: only the gated fitnesses have a "_net" form, and it differs from theirs
    cohesion_net = AntAggregation(n_agents=3, fitness="cohesion_net", **FAST)
    np.testing.assert_allclose(cohesion_net.step_fitness(r_c), (r["P"] + r["J"]) * r["D_wide"] + r["S"], rtol=1e-5)
    assert not np.allclose(cohesion_net.step_fitness(r_c), cohesion.step_fitness(r_c))
    assert {n[:-4] for n in ANT_FITNESS if n.endswith("_net")} == {"cohesion", "formation"}
    # eq. 5 on the 2 m start cross is numerically zero; the centre of a 1.5 m cross gets 1
    cross = jnp.asarray(ants.cross_formation(2.0))
    big = AntAggregation(**FAST)
    assert float(jnp.max(big.step_rewards(cross, cross, jnp.zeros((5, 8)), jnp.zeros((5, 8)))["D"])) < 1e-20
    small = jnp.asarray(ants.cross_formation(1.5))
    assert float(big.step_rewards(small, small, jnp.zeros((5, 8)), jnp.zeros((5, 8)))["D"][0]) == pytest.approx(1.0)


def test_progress_is_antbullets_potential_difference():
    """P = potential(t) - potential(t-1), potential = -|t - pos| / dt (pybullet's calc_potential):
    known displacements give known progress, in float32 without cancelling two ~1000 m distances,
    and an episode's sum is the distance gained on the target over dt."""
    task = AntAggregation(n_agents=3, **FAST)  # the paper's reading: target (1000, 0), progress "target"
    dt, t = task.control_dt, np.array([1000.0, 0.0])
    xy = np.array([[0.0, 0.0], [0.0, 2.0], [-3.0, 0.0]])
    move = np.array([[0.05, 0.0], [0.0, 0.05], [-0.01, 0.02]])  # ahead, sideways, back and sideways
    p = np.asarray(task.step_rewards(jnp.asarray(xy), jnp.asarray(xy + move), jnp.zeros((3, 8)),
                                     jnp.zeros((3, 8)))["P"])
    exact = (np.linalg.norm(t - xy, axis=1) - np.linalg.norm(t - xy - move, axis=1)) / dt  # float64
    np.testing.assert_allclose(p, exact, rtol=1e-5, atol=1e-6)
    # sideways earns almost nothing (the target is 0.1 deg off the y axis from there: -1e-4 m a step)
    np.testing.assert_allclose(p, [0.05 / dt, 0.0, -0.01 / dt], atol=0.03)
    naive = (jnp.linalg.norm(jnp.asarray(t - xy, jnp.float32), axis=1)
             - jnp.linalg.norm(jnp.asarray(t - xy - move, jnp.float32), axis=1)) / dt
    assert np.max(np.abs(np.asarray(naive) - exact)) > 100 * np.max(np.abs(p - exact))  # why the rewrite
    # a random walk of 200 steps: the sum telescopes to (|t - pos(0)| - |t - pos(T)|) / dt
    path = np.cumsum(np.random.default_rng(0).normal(0.01, 0.02, (201, 3, 2)), axis=0) + xy
    step = jax.jit(jax.vmap(lambda a, b: task.step_rewards(a, b, jnp.zeros((3, 8)), jnp.zeros((3, 8)))["P"]))
    total = np.asarray(step(jnp.asarray(path[:-1], jnp.float32), jnp.asarray(path[1:], jnp.float32))).sum(0)
    np.testing.assert_allclose(total * dt, np.linalg.norm(t - path[0], axis=1) - np.linalg.norm(t - path[-1], axis=1),
                               rtol=1e-4, atol=1e-5)


def test_the_start_poses():
    """AntBullet's reset: every hinge at U(-0.1, 0.1) rad about 0 and the torso at ant.xml's 0.75 m (the
    input z - z_init starts at 0); the standing pose: the noise about the ankles' mid range."""
    sw = ants.build()
    bullet, rest = ants.start_qpos(sw, "antbullet"), ants.start_qpos(sw, "rest")
    np.testing.assert_array_equal(bullet[sw.hinge_qpos], 0.0)
    np.testing.assert_array_equal(bullet[sw.root_qpos + 2], ants.ANTBULLET_START_HEIGHT)
    np.testing.assert_array_equal(rest, sw.qpos_init)
    np.testing.assert_allclose(np.degrees(np.abs(rest[sw.hinge_qpos[0][1::2]])), 50.0)  # mid range of 30..70
    assert ants.min_spacing("antbullet") == pytest.approx(2 * (0.2 + 0.2 + 0.4 + 0.08))
    # the reset's qpos (the rest of reset is MJX kinematics, run by every rollout)
    for pose, base in (("antbullet", bullet), ("rest", rest)):
        task = AntAggregation(start_pose=pose, **V1, **FAST)
        q = np.asarray(task.initial_qpos(jax.random.key(0)))
        noise = q[sw.hinge_qpos] - base[sw.hinge_qpos]
        assert np.all(np.abs(noise) <= 0.1) and np.std(noise) > 0.03  # U(-0.1, 0.1)
        np.testing.assert_allclose(np.delete(q, sw.hinge_qpos.reshape(-1)), np.delete(base, sw.hinge_qpos.reshape(-1)),
                                   rtol=1e-6)  # nothing else moved: the torsos at their start heights


# The per-step values of the flag-based code this registry replaced (fitness_variant, gate_penalty;
# commit ba4486b), taken from it on a scripted step of three ants, eagerly on the CPU (float32):
# the named fitness functions and the ``progress`` readings reproduce them bit for bit.
_XY = [[0.0, 0.0], [1.5, 0.0], [0.0, 2.0]]
_MOVE = [[0.03, 0.04], [0.0, 0.0], [-0.02, 0.01]]
_DEV0 = [0.45, 0.2, 0.9]
BEFORE_COMPONENTS = {  # fitness_variant = "paper" (the components do not depend on it)
    "P": [12.121212, 0.0, 5.4207697], "D": [1.3825412e-11, 1.6252788e-23, 4.274184e-33],
    "S": [-0.01, -0.0003125, -0.000112500005], "J": [-0.3, -0.1, -0.0],
    "D_wide": [0.60647595, 0.35012132, 0.22522525], "G": [1.49169, 0.5223196, 1.3625333]}
BEFORE = [  # (old keys, new keys, the components that differ from BEFORE_COMPONENTS, F)
    ({}, {"fitness": "eq6"}, {}, [11.811212, -0.1003125, 5.420657]),
    ({"target": (10.0, 0.0), "progress": "target"}, {"fitness": "eq6", "target": (10.0, 0.0), "progress": "target"},
     {"P": [7.253242, 0.0, -5.2302966]}, [6.9432416, -0.1003125, -5.230409]),
    ({"fitness_variant": "wide"}, {"fitness": "wide"}, {}, [12.417687, 0.24980882, 5.6458826]),
    ({"fitness_variant": "wide", "target": (10.0, 0.0), "progress": "target"},
     {"fitness": "wide", "target": (10.0, 0.0), "progress": "target"},
     {"P": [7.253242, 0.0, -5.2302966]}, [7.5497174, 0.24980882, -5.0051837]),
    ({"fitness_variant": "cohesion"}, {"fitness": "cohesion"}, {}, [7.041223, -0.1003125, 1.2207817]),
    ({"fitness_variant": "cohesion", "gate_penalty": True}, {"fitness": "cohesion_net"}, {},
     [7.1592803, -0.035324633, 1.2207817]),
    ({"fitness_variant": "formation"}, {"fitness": "formation"}, {}, [17.771091, -0.1003125, 7.3858666]),
    ({"fitness_variant": "formation", "gate_max": 1.0}, {"fitness": "formation", "gate_max": 1.0},
     {"G": [1.0, 0.5223196, 1.0]}, [11.811212, -0.1003125, 5.420657]),
    ({"fitness_variant": "formation", "gate_max": 1.0, "gate_penalty": True}, {"fitness": "formation_net", "gate_max": 1.0},
     {"G": [1.0, 0.5223196, 1.0]}, [11.811212, -0.052544463, 5.420657]),
    ({"fitness_variant": "formation", "gate_penalty": True}, {"fitness": "formation_net"}, {},
     [17.623583, -0.052544463, 7.3858666]),
    ({"fitness_variant": "formation", "kernel_width": 0.3, "gate_max": 1.2},
     {"fitness": "formation", "kernel_width": 0.3, "gate_max": 1.2},
     {"D_wide": [0.43453288, 0.17392592, 0.08337359], "G": [1.2, 0.33876142, 1.2]}, [14.235455, -0.1003125, 6.5048113]),
]  # fmt: skip


@pytest.mark.parametrize("old, new, differ, f_before", BEFORE, ids=[",".join(f"{k}={v}" for k, v in b[1].items()) for b in BEFORE])
def test_named_fitness_reproduces_the_flags_bit_for_bit(old, new, differ, f_before):
    del old  # documents the flags each case replaces
    task = AntAggregation(n_agents=3, **FAST, **{"progress": "displacement", **new})  # the flags' default P
    xy = jnp.array(_XY)
    motors = jnp.zeros((3, 8)).at[0].set(1.0).at[1, 0].set(0.5).at[2, 3].set(-0.3)
    joints = jnp.zeros((3, 8)).at[0, :3].set(1.0).at[1, 0].set(-0.995).at[2, 0].set(0.98)
    r = task.step_rewards(xy, xy + jnp.array(_MOVE), motors, joints, jnp.array(_DEV0))
    r["F"] = task.step_fitness(r)
    expected = {**BEFORE_COMPONENTS, **differ, "F": f_before}
    assert set(r) == set(expected)
    for k, v in r.items():
        assert v.dtype == jnp.float32 and v.shape == (3,), k
        if new.get("progress") == "target" and k in ("P", "F"):
            # issue 23 rewrote the difference of two distances without float32's cancellation: the old
            # values were 2e-5 off float64, the new ones agree with it to 1e-6
            np.testing.assert_allclose(np.asarray(v), np.asarray(expected[k], np.float32), rtol=5e-5, err_msg=k)
            continue
        np.testing.assert_array_equal(np.asarray(v), np.asarray(expected[k], np.float32), err_msg=k)
    if new.get("progress") == "target":
        t, a = np.array(new["target"]), np.array(_XY)
        exact = (np.linalg.norm(t - a, axis=1) - np.linalg.norm(t - a - np.array(_MOVE), axis=1)) / task.control_dt
        np.testing.assert_allclose(np.asarray(r["P"]), exact, rtol=1e-6, atol=1e-6)


def test_the_before_after_table_covers_both_registries():
    assert {new["fitness"] for _, new, _, _ in BEFORE} == set(ANT_FITNESS)
    assert {new.get("progress", "displacement") for _, new, _, _ in BEFORE} == set(ANT_PROGRESS)


# scenario -> (fitness, gate_max, mate sensor, waypoint 10 m ahead with progress towards it); the paper's
# scenario reads P as AntBullet's progress from AntBullet's reset, the variants keep the readings of their
# committed runs (eq. 2's displacement unless a waypoint, the standing start pose)
ANT_SCENARIOS = {
    "ant_aggregation": ("eq6", math.inf, False, False),
    "ant_aggregation_variant": ("cohesion", math.inf, False, False),
    "ant_aggregation_formation": ("formation", math.inf, False, False),
    "ant_aggregation_formation_cap": ("formation", 1.0, False, False),
    "ant_aggregation_formation_net": ("formation_net", 1.0, False, False),
    "ant_aggregation_staged": ("formation", 1.0, False, False),
    "ant_aggregation_rendezvous": ("wide", math.inf, False, True),
    "ant_aggregation_rendezvous_eq6": ("eq6", math.inf, False, True),
    "ant_aggregation_staged_rendezvous": ("wide", math.inf, False, True),
    "ant_aggregation_mates": ("wide", math.inf, True, False),
    "ant_aggregation_wide": ("wide", math.inf, False, False),
}


@pytest.mark.parametrize("scenario", list(ANT_SCENARIOS))
def test_fitness_variant_scenarios(scenario):
    fitness, gate_max, mates, rendezvous = ANT_SCENARIOS[scenario]
    exp = build(load_scenario(scenario))
    task = exp.task
    assert task.mate_sensor == mates and task.obs_dim == (31 if task.mate_sensor else 28)
    assert (task.fitness, task.gate_max, task.kernel_width) == (fitness, gate_max, 0.5)
    # a shared waypoint 10 m ahead, progress towards it
    paper = scenario == "ant_aggregation"
    assert (task.target, task.progress) == (((10.0, 0.0), "target") if rendezvous else
                                            ((1000.0, 0.0), "target" if paper else "displacement"))
    assert task.start_pose == ("antbullet" if paper else "rest") and not task.torso_floor
    assert task.ant_model == ("antbullet" if paper else "v1")  # the variants keep the committed runs' ant
    assert exp.config["generations"] == 1250 and exp.config["description"]
    staged = {"ant_aggregation_staged": ("ant_aggregation", "ant_aggregation_formation_cap"),
              "ant_aggregation_staged_rendezvous": ("ant_aggregation_formation_net", "ant_aggregation_rendezvous")}
    # the staged runs' first stage is eq. 6 as it was run before issue 23
    before = {"ant_aggregation": {"progress": "displacement", "start_pose": "rest", "ant_model": "v1"}}
    if scenario in staged:  # the first 80 generations are exactly the first scenario's, the rest the second's
        first, last = staged[scenario]
        [(until, stage)] = exp.stages
        assert until == 80
        assert stage.task == dataclasses.replace(build(load_scenario(first)).task, **before.get(first, {}))
        assert task == build(load_scenario(last)).task
    else:
        assert exp.stages == []
    if scenario == "ant_aggregation_wide":  # the blind control of "mates"
        assert task == build(load_scenario("ant_aggregation_mates", overrides=["task.mate_sensor=false"])).task
    if scenario not in ("ant_aggregation", *staged):
        return  # the others inherit the profiles unchanged
    # post-evaluation over 3 episodes (Table 3), of each replication's best sample
    assert exp.config["post"] == {"episodes": 3, "genome": "best"}
    # the CI-sized profile (the paper's physics step, one per control step) and the paper's budget
    # (Table 3); a staged file moves its stage into the quick run
    quick = build(load_scenario(scenario, profile="quick"))
    assert (quick.config["generations"], quick.task.n_steps, quick.strategy.n_pairs) == (2, 5, 1)
    assert quick.task.physics_dt == task.physics_dt and quick.task.n_substeps == 1
    assert quick.config["post"]["episodes"] == 1
    assert quick.task.fitness == fitness and all(u < 2 for u, _ in quick.stages)
    protocol = build(load_scenario(scenario, profile="paper"))
    assert (protocol.config["budget_eval_steps"], protocol.config["replications"]) == (5e7, 30)
    assert protocol.task == task


def test_a_fall_masks_the_rest_of_the_episode():
    """Scripted worlds through score: the step in which an ant falls counts, later ones do not."""
    task = AntAggregation(n_agents=2, **FAST)
    sw = task.swarm
    d = mjx.make_data(task.mjx_model)
    alive = [True, True, False, False, False]  # the ant falls during the second step
    xs = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
    worlds = []
    for x, a in zip(xs, [True] + alive):
        xy = jnp.array([[x, 0.0], [x, 2.0]])
        worlds.append(AntWorld(data=d, z_init=jnp.zeros(2), xy=xy, alive=jnp.array(a),
                               deviation0=pair_deviation(jnp.array([[0.0, 0.0], [0.0, 2.0]]), 1.5),
                               xy0=jnp.array([[0.0, 0.0], [0.0, 2.0]])))
    score = task.init_score(worlds[0])
    motors = jnp.zeros((2, 8))
    for w, nw in zip(worlds[:-1], worlds[1:]):
        score = task.score(score, w, nw, motors)
    fit, comp = task.finalize(score, worlds[-1])
    assert float(comp["steps"][0]) == 3  # steps 0, 1 and the falling step 2
    assert float(comp["fallen"][0]) == 1
    np.testing.assert_allclose(float(comp["P"][0]), 3 * 0.1 / task.control_dt, rtol=1e-5)
    np.testing.assert_allclose(float(comp["G"][0]), 3.0, rtol=1e-5)  # walking abreast keeps the formation: G = 1
    # logged, not scored: the swarm's centre went 0.5 m from the start; the two ants end 2 m apart
    np.testing.assert_allclose([float(comp["travel"][0]), float(comp["spread"][0])], [0.5, 2.0], rtol=1e-5)
    j_per_step = -0.1 * np.sum(np.abs(np.asarray(task.joint_positions(d))[0]) > 0.99)
    np.testing.assert_allclose(float(fit[0]), float(comp["P"][0] + comp["D"][0] + comp["S"][0] + 3 * j_per_step),
                               rtol=1e-5)
    del sw


# the ants' MJX generation compile (31 s CPU), shared with tests/test_tasks.py's in CI's extended step
@pytest.mark.slow
@pytest.mark.extended
def test_one_generation_compiles_once(quick):
    """The quick experiment's generation: one compile for any number of runs, every component
    finite, 5-step episodes that nobody falls out of."""
    trainer = quick.trainer
    state = trainer.init(jax.random.key(0))
    state, h1 = trainer.run(state, 1)
    state, h2 = trainer.run(state, 1)
    assert trainer.compiled_chunks == 1
    assert int(state.generation) == 2 and int(state.episodes) == 2 * 2  # one pair: 2 episodes a generation
    for h in (h1, h2):
        assert np.all(np.isfinite(h["fitness_best"])) and np.all(h["n_nonfinite"] == 0)
        for name in ("F", "P", "D", "S", "J", "D_wide", "G", "steps", "fallen", "travel", "spread", "on_course"):
            assert np.all(np.isfinite(h[f"mean/{name}"])), name
        assert np.all(h["mean/steps"] == 5) and np.all(h["mean/fallen"] == 0)  # nobody falls in 5 steps
        assert np.all(np.abs(h["mean/on_course"]) <= 1.0)  # a cosine


# Slow: an MJX compile of its own (a task that falls at once), about two minutes on a loaded 2-core
# CPU; the score's masking of a fall is tested without physics by test_a_fall_masks_the_rest_of_the_episode.
@pytest.mark.slow
def test_a_fall_freezes_the_world(quick):
    """A fall height above the start pose: every episode ends in its first step, and the world
    stays frozen from then on."""
    fallen = dataclasses.replace(quick.task, fall_height=10.0)
    theta = jax.random.normal(jax.random.key(1), (1, fallen.dim)) * 0.1
    run = jax.jit(lambda key: rollout(fallen, key, theta, record_every=1))
    fit, comp, traj = run(jax.random.key(3))
    assert float(comp["steps"][0]) == 1 and float(comp["fallen"][0]) == 1
    assert np.all(np.isfinite(np.asarray(fit)))
    assert not np.any(np.asarray(traj.alive))
    xy = np.asarray(traj.xy)  # [n_steps, n, 2]: unchanged after the first step
    np.testing.assert_array_equal(xy[1:], np.broadcast_to(xy[0], xy[1:].shape))
    np.testing.assert_array_equal(np.asarray(traj.data.qpos[1:]), np.broadcast_to(traj.data.qpos[0], traj.data.qpos[1:].shape))


# an MJX generation compile of its own (27 s CPU): CI's extended step
@pytest.mark.slow
@pytest.mark.extended
def test_the_study_resumes_bit_identically_and_post_evaluates_the_centre(tmp_path, quick):
    """The paper study on the one run loop: its evolution saved after every generation and
    resumed bit for bit (metrics, evaluation steps counted from the episodes' steps, the
    post-evaluation), then the study goes on from it: the evolution kept, the ES centre of the
    last checkpoint post-evaluated on the same episodes (a post-only run), the claims measured."""
    full = tmp_path / "full"
    experiment.run(quick, full, draw=False)
    out = tmp_path / "study"
    evolution = out / "evolution"
    experiment.run(dataclasses.replace(quick, config={**quick.config, "generations": 1}), evolution, draw=False)
    first = read_metrics(evolution / "metrics.jsonl")
    meta = checkpoint.read_meta(checkpoint.latest(evolution / "checkpoints"))
    assert [r["generation"] for r in first] == [1] and meta["generation"] == 1
    assert meta["eval_steps"] == [first[0]["eval_steps"]] == [5 * 2]  # 5 steps x 2 episodes, no falls
    experiment.run(quick, evolution, resume_from=checkpoint.latest(evolution / "checkpoints"), draw=False)
    rows = read_metrics(evolution / "metrics.jsonl")
    assert rows[0] == first[0]  # kept, not rerun
    assert rows[1]["eval_steps"] == 2 * first[0]["eval_steps"]
    assert [g for g, _ in checkpoint.list_checkpoints(evolution / "checkpoints")] == [1, 2]  # every chunk saved
    for name in ("metrics.jsonl", "post.jsonl", "post_genome.npy"):
        assert (evolution / name).read_bytes() == (full / name).read_bytes(), name
    assert quick.trainer.compiled_chunks == 1  # every run of the quick experiment shares one compile

    ctx = StudyContext(out_dir=out, profile="quick", overrides=tuple(QUICK), resume=True, progress=lambda m: None)
    fidelity = {r["claim"]: r for r in reproduce(STUDIES["ant_aggregation"], ctx)}
    assert (evolution / "metrics.jsonl").read_bytes() == (full / "metrics.jsonl").read_bytes()  # complete: kept
    best, center = (json.loads((d / "post.jsonl").read_text()) for d in (evolution, out / "post_center"))
    assert (best["genome"], center["genome"]) == ("best", "center")
    assert (center["generation"], center["seed"], center["episodes"]) == (2, best["seed"], 1)  # the same episode
    state, _ = checkpoint.load(checkpoint.latest(evolution / "checkpoints"), quick.trainer.init(jax.random.key(0)))
    centre = np.load(out / "post_center" / "post_genome.npy")
    np.testing.assert_array_equal(centre, np.asarray(quick.strategy.center(state.strategy_state)))
    assert not np.array_equal(centre, np.load(evolution / "post_genome.npy"))  # not the best sample
    assert center["post_fitness"] != best["post_fitness"]
    for name in ("posteval.md", "posteval.png", "components.png", "fidelity.md", "study.json"):
        assert (out / name).stat().st_size > 0, name
    assert not (out / "tracks.npz").exists()  # quick: no Fig. 5 recording (one more compile)
    assert set(fidelity) == {c.id for c in STUDIES["ant_aggregation"].claims}
    ours = {k: r["ours"] for k, r in fidelity.items()}
    assert ours["004.posteval_fitness"]["values"] == [best["post_fitness_mean"]]
    assert "ES centres on the same episodes" in ours["004.posteval_fitness"]["note"]
    assert ours["004.fig3_D_zero"]["values"] == [best["post_D"]]
    assert ours["004.fig5_toward_target"]["values"] == [pytest.approx(best["post_on_course"])]
    assert ours["004.fig5_no_aggregation"]["values"] == [pytest.approx(best["post_spread"] / 2.7313708)]
    assert all(r["verdict"] != "reproduced" for r in fidelity.values())  # one replication shows no spread


def test_measure_reads_the_committed_runs():
    """The converter: the runs of the old benchmark loop (benchmarks/mjx_ants.py reproduce) are
    measured from their files, as they were committed."""
    study = STUDIES["ant_aggregation"]
    paper = RESULTS / "mjx_ants_gpu_h100" / "paper"
    post = [json.loads(x) for x in (paper / "post_paper.jsonl").read_text().splitlines()]
    samples = study.measure(paper)
    assert set(samples) == {c.id for c in study.claims}
    np.testing.assert_allclose(samples["004.posteval_fitness"].values, [p["post_fitness_mean"] for p in post])
    summary = json.loads((paper / "summary.jsonl").read_text().splitlines()[-1])
    assert np.mean(samples["004.posteval_fitness"].values) == pytest.approx(summary["post_fitness_mean"])
    assert "best genome, 3 episodes, after 50 generations" in samples["004.posteval_fitness"].note
    np.testing.assert_allclose(samples["004.fig3_D_zero"].values, [p["post_D"] for p in post])
    np.testing.assert_allclose(samples["004.fig3_J_per_step"].values, [p["post_J"] / p["post_steps"] for p in post])
    assert samples["004.fig5_toward_target"].unit_of_n == "drawn episodes"  # on_course was not logged then
    assert len(samples["004.fig5_no_aggregation"].values) == 1  # tracks_paper.npz: one episode
    row = common.convert_old_post(post[0])
    assert (row["replication"], row["generation"], row["genome"], row["episodes"]) == (0, 50, "best", 3)
    assert row["fitness_during_evolution"] == post[0]["best_during_evolution"] and row["post_P"] == post[0]["post_P"]
    # the variants' committed CPU runs: the mate sensor against its blind control
    cpu = RESULTS / "mjx_ants_cpu"
    spread = {v: [json.loads(x)["mean/spread"] for x in (cpu / v / f"generations_{v}.jsonl").read_text().splitlines()]
              for v in ("mates", "wide")}  # fmt: skip
    (ratio,) = STUDIES["ant_aggregation_variants"].measure(cpu)["004.s6_communication"].values
    assert ratio == pytest.approx(np.mean(spread["wide"][-10:]) / np.mean(spread["mates"][-10:]))


def test_compare_puts_every_variant_side_by_side(tmp_path):
    """The comparison reads only files: a row and a curve for every variant found (here the
    committed CPU run of eq. 6 under every variant's name), the post-evaluation in the table."""
    src = RESULTS / "mjx_ants_cpu" / "paper"
    for v in VARIANTS:
        (tmp_path / v).mkdir()
        for kind, ext in (("generations", "jsonl"), ("post", "jsonl"), ("tracks", "npz")):
            shutil.copy(src / f"{kind}_paper.{ext}", tmp_path / v / f"{kind}_{v}.{ext}")
    assert write_compare(tmp_path, tmp_path / "cmp") == list(VARIANTS)
    table = (tmp_path / "cmp.md").read_text()
    rows = [x for x in table.splitlines() if x.startswith("| ") and "---" not in x]
    assert [r.split(" | ")[0][2:] for r in rows[1:]] == list(VARIANTS)
    last = json.loads((src / "generations_paper.jsonl").read_text().splitlines()[-1])
    post = json.loads((src / "post_paper.jsonl").read_text())
    assert f"| paper | 1 | {last['generation']} | {last['eval_steps']} |" in table
    assert f"{post['post_P']:.3g}" in table
    assert (tmp_path / "cmp_components.png").stat().st_size > 0 and (tmp_path / "cmp_tracks.png").stat().st_size > 0
    assert write_compare(tmp_path / "nothing_here", tmp_path / "none") == []


def test_the_benchmark_keeps_only_speed():
    """``benchmarks/mjx_ants.py`` measures speed; its evolution moved to the studies."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("mjx_ants_bench", RESULTS.parent / "mjx_ants.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert not hasattr(bench, "reproduce_variant") and not hasattr(bench, "SCENARIOS")
    with pytest.raises(SystemExit):
        bench.main(["reproduce", "--variants", "paper"])


# Slow: two MJX compiles (one per stage). The run loop's stage switch and forgetting of the best
# are tested on a cheap task (tests/test_run_loop.py), the staged scenarios' stages in
# test_fitness_variant_scenarios and each fitness function on scripted steps above.
@pytest.mark.slow
def test_staged_scenario_switches_fitness_and_forgets_best(tmp_path):
    """The staged scenario scores its first generation with eq. 6 and the next with its own
    fitness (formation_cap), from the same ES state; the first stage's best-so-far is forgotten."""
    # 50 steps (0.2 s): long enough for the ants to move, so that the narrow gate bites
    exp = build(load_scenario("ant_aggregation_staged", profile="quick",
                              overrides=[*QUICK, "task.n_steps=50", "task.kernel_width=1e-6", "post.episodes=0"]))
    experiment.run(exp, tmp_path, draw=False)
    rows = read_metrics(tmp_path / "metrics.jsonl")
    assert [r["stage"] for r in rows] == [0, 1]
    b0, b1 = ({k[5:]: v for k, v in r.items() if k.startswith("best/")} for r in rows)
    assert b0["F"] == pytest.approx(b0["P"] + b0["D"] + b0["S"] + b0["J"], rel=1e-5)  # eq. 6
    assert b1["F"] == pytest.approx(b1["PG"] + b1["S"] + b1["J"], rel=1e-5)  # formation_cap
    assert b1["PG"] < 0.9 * b1["P"]  # the narrow gate bites: the stages differ
    assert rows[1]["best_so_far"] == rows[1]["fitness_best"] < rows[0]["best_so_far"]
    assert not (tmp_path / "post.jsonl").exists()  # post.episodes = 0


# Slow: the Fig. 5 recording (the default and paper profiles' path) is one more MJX compile than
# the quick profile makes; torso_tracks and plot_tracks are tested fast in tests/test_pictures.py.
@pytest.mark.slow
def test_the_study_records_fig5_from_the_post_evaluation(tmp_path, quick, monkeypatch):
    """Fig. 5's drawn episode is the first post-evaluation episode of the chosen replication."""
    from evojax_swarm.studies import ant_aggregation as study

    monkeypatch.setattr(study, "NO_TRACKS", ())
    out = tmp_path / "study"
    experiment.run(quick, out / "evolution", draw=False)
    ctx = StudyContext(out_dir=out, profile="quick", overrides=tuple(QUICK), resume=True, progress=lambda m: None)
    reproduce(STUDIES["ant_aggregation"], ctx)
    tracks = common.read_tracks(out / "tracks.npz")
    assert tracks.replication.tolist() == [0] and tracks.xy.shape == (1, 5, 5, 2) and tracks.alive.all()
    best = json.loads((out / "evolution" / "post.jsonl").read_text())
    np.testing.assert_allclose(float(mean_pair_distance(tracks.xy[0, -1])), best["post_spread"], rtol=1e-4)
    assert (out / "tracks.png").stat().st_size > 1000


def _bench_module(name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"bench_{name}", RESULTS.parent / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_pack_warp_zeroes_every_cubin_but_sm90_and_reassembles(tmp_path):
    """``benchmarks/pack_warp.py``: in a fat binary only the sm_90 cubins keep their bytes, and the PTX
    of a blob without an sm_90 cubin (headers untouched, layout unchanged); the parts it cuts join back
    to the archive's sha256."""
    import hashlib
    import struct

    pack = _bench_module("pack_warp")

    def entry(kind, arch, payload):
        head = bytearray(64)
        struct.pack_into("<HHIQ", head, 0, kind, 1, 64, len(payload))
        struct.pack_into("<I", head, 28, arch)
        return bytes(head) + payload

    def blob(*entries):
        body = b"".join(entries)
        return struct.pack("<IHHQ", pack.FATBIN_MAGIC, 1, 16, len(body)) + body

    region = (blob(entry(2, 80, b"\x11" * 40), entry(2, 90, b"\x22" * 48), entry(1, 75, b"\x33" * 24))
              + bytes(8)  # padding
              + blob(entry(2, 120, b"\x44" * 8), entry(2, 90, b"\x22" * 48))
              + blob(entry(1, 75, b"\x55" * 16), entry(2, 80, b"\x11" * 40)))  # no sm_90 cubin: PTX kept
    elf = bytearray(b"\x7fELF" + bytes(60)) + bytearray(region) + bytearray(b"tail")
    before = bytes(elf)
    kept, zeroed = pack.prune_region(elf, 64, len(region))
    assert kept == {"sm_90": 96, "ptx_75": 16}
    assert zeroed == {"sm_80": 80, "ptx_75": 24, "sm_120": 8}
    assert len(elf) == len(before) and elf[:64] == before[:64] and elf.endswith(b"tail")
    assert elf.count(b"\x22" * 48) == 2 and b"\x55" * 16 in elf  # sm_90 cubins, the lone PTX kept
    assert b"\x11" not in elf and b"\x44" not in elf and b"\x33" not in elf  # the rest zeroed
    assert sum(a != b for a, b in zip(elf, before)) <= 80 + 24 + 8  # nothing else changed
    assert ".text" in pack.sections(open(sys.executable, "rb").read())  # the ELF section reader

    archive = tmp_path / "warp.txz"
    archive.write_bytes(bytes(range(256)) * 40)
    pack.split(str(archive), part_mib=4096 / 2**20)
    parts = sorted(tmp_path.glob("warp.txz.part*"), key=lambda p: int(p.name.rsplit("part", 1)[1]))
    assert len(parts) == 3 and all(p.stat().st_size <= 4096 for p in parts)
    joined = b"".join(p.read_bytes() for p in parts)
    assert (tmp_path / "warp.txz.sha256").read_text().split()[0] == hashlib.sha256(joined).hexdigest()
    assert joined == archive.read_bytes()


def test_mjx_ants_plot_agree_draws_both_implementations(tmp_path):
    """``mjx_ants.py plot-agree``: the agree lines of a file as one picture, unfinished (NaN) lines skipped."""
    bench = _bench_module("mjx_ants")
    rows = [{"check": "agree", "solver": "cg", "iterations": it, "ls_iterations": 4, "impl": impl,
             "physics_steps": h, "batch": 4, "device": "cpu", "median_abs_dqpos": float("nan") if h == 40 and it == 8
             else 1e-3 * h, "torso_z_mean_se": [0.6, 0.01], "torso_z_mean_se_c": [0.61, 0.01]}
            for it in (4, 8) for impl in ("jax", "warp") for h in (1, 10, 40)]
    src = tmp_path / "agree.jsonl"
    src.write_text("".join(json.dumps(r) + "\n" for r in rows) + '{"event": "start"}\n')
    bench.main(["plot-agree", str(src), "--png", str(tmp_path / "agree.png")])
    assert (tmp_path / "agree.png").stat().st_size > 10_000


# One MJX compile of the five-ant world (26 s CPU): CI's extended step
@pytest.mark.slow
@pytest.mark.extended
def test_mjx_ants_agree_follows_c_mujoco_before_the_contacts(tmp_path):
    """``mjx_ants.py agree``: from the same states and controls, MJX's first physics steps (in the air)
    are C MuJoCo's to float32 rounding, and every line names its engine and horizon."""
    bench = _bench_module("mjx_ants")
    out = tmp_path / "agree.jsonl"
    bench.main(["agree", "--config", "after", "--batch", "2", "--horizons", "1", "4", "--out", str(out)])
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    jax_rows = [r for r in rows if r["impl"] == "jax"]
    assert [r["physics_steps"] for r in jax_rows] == [1, 4] and all(r["batch"] == 2 for r in rows)
    assert all(r["finite"] and r["max_abs_dqpos"] < 1e-5 for r in rows)
    assert all(abs(r["torso_z_mean_se"][0] - r["torso_z_mean_se_c"][0]) < 1e-4 for r in rows)
