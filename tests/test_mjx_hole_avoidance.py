"""The hole-avoidance task (Trianni, Nolfi & Dorigo 2006): sensors, falls, zones, a recorded trial.

Geometry is checked on hand-set poses (``mjx.kinematics`` only, cheap to compile);
the physics is compiled once, for the recorded trials of the pictures test, with one
physics step per control step (one MJX step in the program, not two) and a few control
steps (compile time does not depend on their number). One compiled generation through
the trainer, and no recompile on the second, is tests/test_tasks.py's (every registered
task, from its quick scenario).
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_swarm.experiment import apply_overrides, build, load_scenario
from evojax_swarm.tasks import TASKS, make_task
from evojax_swarm.tasks import post_evaluate
from evojax_swarm.tasks.hole_avoidance import HoleAvoidance, floor_distance, zone_of

SPACING = 2 * 0.058 + 0.02  # turret centres of linked s-bots (formations.line)


# The tests that compile the task's MJX functions (pose_data, observe, advance: 80 s CPU on the
# 2-core machine together) are slow + extended: CI runs them after the fast suite (.ci/run).


@pytest.fixture(scope="module")
def task():
    return HoleAvoidance(ground_noise=0.0, traction_noise=0.0)


@pytest.fixture(scope="module")
def pose_data(task):
    return jax.jit(task.pose_data)


@pytest.fixture(scope="module")
def start(task):
    """The world after ``reset``, once for the module; the geometry tests set its pose."""
    return task.reset(jax.random.key(3))


@pytest.fixture(scope="module")
def observe(task):
    return jax.jit(task.observe)


@pytest.fixture(scope="module")
def advance(task):
    """One control step's bookkeeping on a pose set by hand (no physics)."""
    return jax.jit(lambda w, d: task.advance(w, d, w.front, w.inversions, w.armed))


def line_qpos(task, x, y, chain_yaw=0.0, headings=None):
    """qpos of the rigid line with its centre at (x, y), chain along ``chain_yaw``, chassis headings (world)."""
    sw = task.swarm
    qpos = np.asarray(sw.qpos_rest, np.float32).copy()
    adr = int(sw.root_qpos[0])
    qpos[adr : adr + 2] = (x, y)
    qpos[adr + 3 : adr + 7] = (math.cos(chain_yaw / 2), 0.0, 0.0, math.sin(chain_yaw / 2))
    headings = np.full(task.n_agents, chain_yaw) if headings is None else np.asarray(headings)
    qpos[sw.turret_qpos] = chain_yaw - headings  # chassis heading = turret heading - hinge angle
    return jnp.asarray(qpos)


def e2_world(task, start, data, t=None):
    """``start`` with the pose ``data`` at control step ``t`` (default: the first of e2)."""
    return dataclasses.replace(start, data=data, t=jnp.int32(task.e1_steps if t is None else t))


def test_registered_with_the_paper_structure(task):
    assert isinstance(make_task("hole_avoidance"), HoleAvoidance) and "hole_avoidance" in TASKS
    assert (task.obs_dim, task.act_dim, task.dim, task.team_size) == (8, 2, 18, 1)  # 18 connections
    assert (task.e1_steps, task.e2_steps, task.n_steps, task.n_substeps) == (150, 200, 350, 10)
    assert task.n_zones == 25 and task.policy.activation == "sigmoid"
    assert math.isclose(task.max_wheel_speed * task.geometry.wheel_radius, 0.15, rel_tol=2e-3)  # 0.15 m/s
    assert math.isclose(task.max_distance, task.max_wheel_speed * task.geometry.wheel_radius * 15.0, rel_tol=1e-9)
    assert HoleAvoidance(e1_steps=2, e2_steps=3).n_steps == 5
    for bad, match in [
        ({"e2_steps": 0}, "e1_steps and e2_steps"),
        ({"hole_offset": 0.2}, "without overlapping"),
        ({"hole_offset": 1.3}, "inside the arena"),
        ({"zone_size": 0.7}, "whole multiple"),
        ({"fall_rule": "wheel"}, "fall_rule"),
        ({"ground_sensor_angles": ()}, "at least one sensor"),
        ({"hole_offset": 0.4}, "does not fit"),
        ({"formation": "line", "n_agents": 8}, "does not fit"),
        ({"formation": "line", "n_agents": 8, "e2_chain_angles": 8}, "turned by 45 deg"),
        ({"e2_chain_angles": -1}, "e2_chain_angles"),
        ({"heterogeneous": True}, "clones one genome"),
        ({"fall_rule": "centroid"}, "needs room_floor"),
        ({"room_floor": True, "drop": 0.1}, "drop"),
    ]:
        with pytest.raises(ValueError, match=match):
            HoleAvoidance(**bad)
    # Without the room's floor the arena model has one geom fewer, and any drop will do.
    HoleAvoidance(drop=0.1)
    with_room = HoleAvoidance(room_floor=True, fall_rule="centroid")
    assert HoleAvoidance().swarm.model.ngeom == with_room.swarm.model.ngeom - 1


def test_every_generalization_condition_builds_and_starts_on_the_floor():
    """Each §4 condition of scenarios/hole_avoidance_generalization.toml is a valid task (the chain of 8
    starts along a corridor: one of 4 orientations, every s-bot's turret on the floor)."""
    from evojax_swarm.config import load
    from evojax_swarm.studies.hole_avoidance import _condition_task

    params = load("hole_avoidance_generalization")["experiment"]
    base = HoleAvoidance()
    assert set(params["run"]) <= set(params["conditions"])
    for name in params["run"]:
        task = _condition_task(base, params["conditions"][name], params["e2_steps"])
        assert task.e2_steps == params["e2_steps"], name
    chain8 = _condition_task(base, params["conditions"]["line 8 flexible"], 10)
    assert (chain8.n_agents, chain8.e2_chain_angles) == (8, 4)
    for seed in range(6):
        qpos = np.asarray(chain8.e2_pose(jax.random.key(seed)), np.float64)
        adr = int(chain8.swarm.root_qpos[0])  # one free joint: the chain turns about the centre as a whole
        rest = np.asarray(chain8.swarm.qpos_rest)[adr + 3 : adr + 7]
        np.testing.assert_allclose(rest, [1, 0, 0, 0], atol=1e-4)  # level at rest
        w, z = qpos[adr + 3], qpos[adr + 6]
        yaw = 2 * math.atan2(z, w)
        angle = math.degrees(yaw) % 90.0
        assert min(angle, 90.0 - angle) < 1e-3, seed  # along x or y
        c, s_ = math.cos(yaw), math.sin(yaw)
        xy = np.asarray(chain8.swarm.formation.positions) @ np.array([[c, s_], [-s_, c]])
        assert np.all(chain8._start_clearance(xy) > chain8.geometry.turret_radius)


def test_scenario_is_the_papers_ga():
    exp = build(load_scenario("hole_avoidance"))
    s = exp.strategy
    assert (s.pop_size, s.n_parents, s.encoding, s.bits, s.lo, s.hi) == (100, 20, "binary", 8, -10.0, 10.0)
    assert (s.crossover, s.bit_mutation, s.elitism, s.genome_dim) == ("none", "flip", 0, 144)  # L = 144
    assert math.isclose(float(exp.trainer.params.mutation_rate), 2 / 144, rel_tol=1e-6)
    assert exp.trainer.n_trials == 5 and exp.trainer.aggregate == "mean" and exp.config["generations"] == 100
    t = exp.task
    assert (t.n_agents, t.formation, t.links, t.e1_steps, t.e2_steps) == (4, "line", "rigid", 150, 200)
    assert (t.arena_size, t.hole_size, t.hole_offset, t.zone_size) == (3.0, 0.6, 0.6, 0.6)


@pytest.mark.slow
@pytest.mark.extended
def test_ground_sensors_see_holes_in_the_right_sensor(task, pose_data, start, observe):
    # S-bot 3 (the +x end of the chain) at (0.28, 0.28), 2 cm from the corner of the
    # hole [0.3, 0.9]^2: only its front-left sensor (45°, 6 cm out) is over the hole.
    x3 = 0.28
    data = pose_data(line_qpos(task, x3 - 1.5 * SPACING, 0.28))
    world = e2_world(task, start, data)
    ground = np.asarray(observe(jax.random.key(1), world))[:, :4]
    expected = np.ones((4, 4))
    expected[3, 0] = 0.0
    np.testing.assert_array_equal(ground, expected)
    # The sensors turn with the chassis: heading +90° brings the front-right one (315°) over it.
    data = pose_data(line_qpos(task, x3 - 1.5 * SPACING, 0.28, headings=[0, 0, 0, math.pi / 2]))
    ground = np.asarray(observe(jax.random.key(1), e2_world(task, start, data)))[:, :4]
    expected = np.ones((4, 4))
    expected[3, 3] = 0.0
    np.testing.assert_array_equal(ground, expected)
    # In e1 (flat ground) every sensor reads 1, wherever the chain is (here below the arena).
    e1 = line_qpos(task, x3 - 1.5 * SPACING, 0.28)
    e1 = e1.at[int(task.swarm.root_qpos[0]) + 2].add(-task.drop)
    ground = np.asarray(observe(jax.random.key(1), e2_world(task, start, pose_data(e1), t=3)))[:, :4]
    np.testing.assert_array_equal(ground, 1.0)
    # The geometric model ("rule") sees the same, on a plane that is flat in e1.
    rule = HoleAvoidance(hole_model="rule", fall_rule="body", ground_noise=0.0, traction_noise=0.0)
    rule_data = rule.pose_data(line_qpos(task, x3 - 1.5 * SPACING, 0.28, headings=[0, 0, 0, math.pi / 2]))
    np.testing.assert_array_equal(np.asarray(rule.ground_readings(jax.random.key(1), e2_world(rule, start, rule_data))), expected)
    np.testing.assert_array_equal(np.asarray(rule.ground_readings(jax.random.key(1), e2_world(rule, start, rule_data, t=3))), 1.0)
    # The open border: s-bot 3 at x = 1.47, its two front sensors look beyond x = 1.5.
    data = pose_data(line_qpos(task, 1.47 - 1.5 * SPACING, 0.0))
    ground = np.asarray(observe(jax.random.key(1), e2_world(task, start, data)))[:, :4]
    expected = np.ones((4, 4))
    expected[3, [0, 3]] = 0.0
    np.testing.assert_array_equal(ground, expected)
    # Noise stays within its band and within [0, 1].
    noisy = HoleAvoidance(ground_noise=0.05)
    g = np.asarray(jax.jit(noisy.observe)(jax.random.key(2), e2_world(noisy, start, data)))[:, :4]
    assert np.all((g >= 0) & (g <= 1)) and np.all(np.abs(g - expected) <= 0.05 + 1e-6) and np.any(g != expected)


@pytest.mark.slow
@pytest.mark.extended
def test_fall_detection_and_freezing(task, pose_data, start, advance):
    # The geometric rules (hole_model = "rule"), on hand-set poses.
    body = HoleAvoidance(hole_model="rule", fall_rule="body")
    safe = pose_data(line_qpos(task, 0.28 - 1.5 * SPACING, 0.28))  # a sensor over the hole, no s-bot
    end_over = pose_data(line_qpos(task, 0.31 - 1.5 * SPACING, 0.31))  # s-bot 3's centre over the hole
    centre_over = pose_data(line_qpos(task, 0.6, 0.6, chain_yaw=0.7))
    off_arena = pose_data(line_qpos(task, 1.4, 0.0, chain_yaw=0.1))  # s-bot 3 beyond x = 1.5
    deep = pose_data(line_qpos(task, 0.37 - 1.5 * SPACING, 0.37))  # s-bot 3's centre 7 cm into the hole
    assert [bool(body.fallen(d)) for d in (safe, end_over, deep, centre_over, off_arena)] == [False, False, True, True, True]
    sbot = HoleAvoidance(hole_model="rule", fall_rule="sbot")
    assert [bool(sbot.fallen(d)) for d in (safe, end_over, deep, centre_over, off_arena)] == [False, True, True, True, True]
    centroid = HoleAvoidance(hole_model="rule", fall_rule="centroid")
    assert [bool(centroid.fallen(d)) for d in (safe, end_over, deep, centre_over)] == [False, False, False, True]
    with pytest.raises(ValueError, match="height"):
        HoleAvoidance(hole_model="rule", fall_rule="height")

    # The physics (the default): a fall is a chassis fall_depth below its rest height,
    # wherever the pose is (only the physics puts an s-bot below the floor).
    assert (task.hole_model, task.fall_rule) == ("physics", "height")
    z = int(task.swarm.root_qpos[0]) + 2

    def lowered(qpos, dz):
        return pose_data(qpos.at[z].add(-dz))

    level = line_qpos(task, 0.31 - 1.5 * SPACING, 0.31)  # s-bot 3 over the hole, held level by its links
    sagging = lowered(level, task.fall_depth - 0.005)
    dropped = lowered(level, task.fall_depth + 0.005)
    tipped = line_qpos(task, 0.0, 0.0)
    tipped = tipped.at[z + 1 : z + 5].set(jnp.asarray([math.cos(0.1), 0.0, math.sin(0.1), 0.0]))  # 11.5° about y
    fallen = jax.jit(task.fallen)
    assert [bool(fallen(d)) for d in (pose_data(level), sagging, dropped, pose_data(tipped))] == [False, False, True, True]

    world = e2_world(task, start, safe)
    world = advance(world, safe)
    assert bool(world.alive)
    world = advance(world, sagging)
    assert bool(world.alive)
    world = advance(world, dropped)
    assert not bool(world.alive) and int(world.t) == task.e1_steps + 3
    frozen = advance(world, safe)  # after the fall the world keeps the pose it fell in
    assert not bool(frozen.alive) and int(frozen.t) == task.e1_steps + 4
    np.testing.assert_array_equal(np.asarray(frozen.data.qpos), np.asarray(dropped.qpos))
    # In e1 nothing falls (the s-bots run on the room's floor, below the arena).
    assert bool(advance(e2_world(task, start, safe, t=0), dropped).alive)


@pytest.mark.slow
@pytest.mark.extended
def test_switch_from_e1_to_e2(task, pose_data, start, advance):
    world = dataclasses.replace(start, t=jnp.int32(task.e1_steps - 1), front=-jnp.ones(task.n_agents))
    moved = pose_data(line_qpos(task, world.start[0] + 0.3, world.start[1] + 0.4))
    new = advance(world, moved)
    assert int(new.t) == task.e1_steps and bool(new.alive)
    assert math.isclose(float(new.e1_distance), 0.5, abs_tol=1e-5)
    np.testing.assert_allclose(np.asarray(new.data.qpos), np.asarray(world.qpos_e2))
    np.testing.assert_array_equal(np.asarray(new.front), 1.0)
    # The e2 pose: at the arena centre, every chassis with the same world heading.
    xy, heading = task.sbot_frames(new.data)
    np.testing.assert_allclose(np.mean(np.asarray(xy), axis=0), 0.0, atol=1e-3)
    h = np.asarray(heading)
    assert np.all(np.abs(np.angle(np.exp(1j * (h - h[0])))) < 1e-4)
    span = np.asarray(xy[-1] - xy[0])
    assert math.isclose(np.linalg.norm(span), 3 * SPACING, rel_tol=1e-3)


def test_zone_exploration_on_a_scripted_path(task, start):
    corners = [(-1.5, -1.5), (1.4999, 1.4999), (0.0, 0.0)]
    assert [int(zone_of(jnp.array(p), 1.5, 0.6, 5)[0]) for p in corners] == [0, 24, 12]
    world = start
    adr = int(task.swarm.root_qpos[0])

    def at(x, y, t, alive=True):
        qpos = world.data.qpos.at[adr : adr + 2].set(jnp.array([x, y]))
        return dataclasses.replace(world, data=world.data.replace(qpos=qpos), t=jnp.int32(t), alive=jnp.asarray(alive))

    e1 = task.e1_steps
    path = [
        at(-1.0, -1.0, e1 - 1),  # still e1: not counted
        at(0.0, 0.0, e1),  # zone 12 (start)
        at(0.35, 0.0, e1 + 1),  # 13
        at(0.7, 0.0, e1 + 2),  # 13 again
        at(0.95, 0.0, e1 + 3),  # 14
        at(1.6, 0.0, e1 + 4),  # outside the arena: no zone
        at(0.0, -0.5, e1 + 5),  # 7
        at(-1.0, 1.0, e1 + 6, alive=False),  # after a fall: not counted
    ]
    score = task.init_score(world)
    for w in path:
        score = task.score(score, world, w, None)
    assert sorted(np.flatnonzero(np.asarray(score["visited"])).tolist()) == [7, 12, 13, 14]
    last = dataclasses.replace(path[-2], e1_distance=jnp.float32(1.0))
    fitness, comps = task.finalize(score, last)
    f_e1 = 1.0 / task.max_distance
    assert math.isclose(float(comps["exploration"][0]), 4 / 25, rel_tol=1e-6)
    assert float(comps["survival"][0]) == 1.0 and math.isclose(float(comps["f_e1"][0]), f_e1, rel_tol=1e-5)
    assert math.isclose(float(fitness[0]), (f_e1 + 4 / 25) / 2, rel_tol=1e-5)
    fitness, comps = task.finalize(score, dataclasses.replace(path[-1], e1_distance=jnp.float32(1.0)))
    assert float(comps["f_e2"][0]) == 0.0 and math.isclose(float(fitness[0]), f_e1 / 2, rel_tol=1e-5)
    assert float(comps["zones"][0]) == 4.0
    # zones_full: n zones are full marks, capped at 1
    for n, expected in ((8, 4 / 8), (3, 1.0)):
        capped = dataclasses.replace(task, zones_full=n)
        _, comps = capped.finalize(score, last)
        assert math.isclose(float(comps["exploration"][0]), expected, rel_tol=1e-6), n
        assert float(comps["zones"][0]) == 4.0
    with pytest.raises(ValueError, match="zones_full"):
        HoleAvoidance(zones_full=-1)


SHORT = ["task.e1_steps=2", "task.e2_steps=3", "task.control_dt=0.01", "chunk=1"]


@pytest.mark.slow
def test_post_evaluate_on_the_task():
    exp = build(apply_overrides(load_scenario("hole_avoidance"), SHORT))
    theta = jnp.zeros(exp.task.dim).at[-2:].set(5.0)  # both motors near full forward
    fit, comps = post_evaluate(exp.task, theta, jax.random.key(0), 8)
    fit = np.asarray(fit)
    assert fit.shape == (8,) and np.all((fit >= 0) & (fit <= 1))
    np.testing.assert_allclose(fit, (np.asarray(comps["f_e1"]) + np.asarray(comps["f_e2"])) / 2, rtol=1e-5)


def test_floor_distance():
    d = jax.jit(lambda p: floor_distance(jnp.asarray(p, jnp.float32), 1.5, 0.6, 0.3))
    assert float(d([0.0, 0.0])) == 0.0 and float(d([0.29, 0.5])) == 0.0  # floor, corridor
    np.testing.assert_allclose(float(d([0.4, 0.5])), 0.1, atol=1e-6)  # in the (+, +) hole, 10 cm from its edge
    np.testing.assert_allclose(float(d([-0.6, 0.65])), 0.25, atol=1e-6)  # near the (-, +) hole's centre
    np.testing.assert_allclose(float(d([1.6, 0.0])), 0.1, atol=1e-6)  # beyond the border
    np.testing.assert_allclose(float(d([1.8, -1.9])), 0.5, atol=1e-6)  # beyond a corner
    assert float(floor_distance(jnp.array([0.6, 0.6]), 1.5, 0.6, 0.0)) == 0.0  # no holes


@pytest.mark.slow
@pytest.mark.extended
def test_zones_visited_by_any_sbot(task, pose_data, start):
    # The chain along x with its centre at x = 0.25: s-bots at x = 0.046, 0.182, 0.318, 0.454.
    data = pose_data(line_qpos(task, 0.25, 0.0))
    wide = HoleAvoidance(zone_rule="sbot")
    for t, expected in ((task, [12]), (wide, [12, 13])):
        world = e2_world(t, start, data)
        score = jax.jit(t.score)(t.init_score(world), world, world, None)
        assert np.flatnonzero(np.asarray(score["visited"])).tolist() == expected
    with pytest.raises(ValueError, match="zone_rule"):
        HoleAvoidance(zone_rule="wheel")


@pytest.mark.slow
@pytest.mark.extended
def test_pictures_split_the_sub_epochs(tmp_path, monkeypatch):
    from evojax_swarm.io import pictures, replay

    # one physics step per control step: a cheaper compile, the same recording
    short = HoleAvoidance(e1_steps=3, e2_steps=4, control_dt=0.01)
    drawn = {}

    def plot(recs, path, **kw):
        drawn["recs"], drawn["titles"] = recs, kw["titles"]
        return path

    monkeypatch.setattr(replay, "plot_trajectories", plot)
    theta = jnp.zeros(short.dim).at[-2:].set(5.0)
    recording = short.record(jax.random.key(0), theta, n_trials=2)
    assert recording["qpos"].shape[:2] == (2, 8) and recording["f_e1"].shape == (2,)
    png, html = pictures.draw(short, recording, tmp_path, np.asarray(theta))
    recs = drawn["recs"]
    assert len(recs) == 4 and [r.n_frames for r in recs] == [3, 5, 3, 5]
    assert [len(r.holes) for r in recs] == [0, 4, 0, 4] and "e2" in drawn["titles"][1]
    # the e2 panel starts from the fresh e2 pose at the arena centre
    np.testing.assert_allclose(recs[1].centre[0], 0.0, atol=1e-3)
    assert html.exists() and html.stat().st_size > 1000
    # The recorded trials are the trainer's episodes (record_trial's fitness is evaluate's,
    # tests/test_replay.py); from the same compiled episode, the fitness of a few genomes
    # and its components stay in range.
    rng = np.random.default_rng(0)
    for genome in [theta] + [jnp.asarray(rng.uniform(-10, 10, short.dim), jnp.float32) for _ in range(3)]:
        rec = short.record(jax.random.key(1), genome, n_trials=2)
        assert np.all(np.isfinite(rec["fitness"])) and np.all((rec["fitness"] >= 0) & (rec["fitness"] <= 1))
        # 7 cycles of 10 ms cannot reach a hole; the start zone is visited
        np.testing.assert_allclose(rec["survival"], 1.0)
        np.testing.assert_allclose(rec["exploration"], 1 / 25, rtol=1e-6)
        assert np.all(rec["distance"] >= 0) and np.all(rec["f_e1"] <= 1)


# Two MJX models compiled for a few control steps each, and one vmapped episode traced
# (~40 s CPU): CI's extended step.
@pytest.mark.slow
@pytest.mark.extended
def test_e1_runs_in_its_own_model_as_under_the_arena_and_stays_a_conditional(task):
    """e1 steps the flat model (no arena geoms); the same control steps in the arena model
    with the room's floor (``room_floor``) and the chain on it, ``drop`` below the arena
    (where e1 ran before), give the same motion: the arena's contact pairs carry no force
    there. Under ``vmap``
    the choice of model stays a ``cond`` (the step index is the same for every world)."""
    from mujoco import mjx

    from evojax_swarm.physics.mjx import stepping

    sw, n = task.swarm, 12
    rng = np.random.default_rng(0)
    ctrl = jnp.asarray(rng.uniform(-1, 1, (n, sw.n_robots, 3)) * [task.max_wheel_speed, task.max_wheel_speed, 0.0],
                       jnp.float32).reshape(n, -1)  # fmt: skip
    qpos = line_qpos(task, 0.2, -0.1, chain_yaw=0.7, headings=[0.3, -1.0, 2.0, 0.5])
    z = int(sw.root_qpos[0]) + 2

    def drive(step, data):
        return jax.lax.scan(lambda d, c: (step(d.replace(ctrl=c)), d.qpos), data, ctrl)[1]

    def in_e1(data):
        return task._e1_physics(data)

    with_room = dataclasses.replace(task, room_floor=True)

    def under_the_arena(data):
        return stepping.substeps(with_room.mjx_model, data, task.n_substeps, task.solver_options)

    d0 = mjx.make_data(with_room.mjx_model).replace(qpos=qpos)
    ours = np.asarray(jax.jit(lambda d: drive(in_e1, d))(d0))
    below = np.array(jax.jit(lambda d: drive(under_the_arena, d))(d0.replace(qpos=qpos.at[z].add(-task.drop))))
    below[:, z] += task.drop
    assert np.abs(ours[-1] - ours[0]).max() > 0.01  # it moved
    np.testing.assert_allclose(ours, below, atol=2e-4)
    assert mjx.make_data(task.e1_mjx_model)._impl.contact.dist.shape[0] < d0._impl.contact.dist.shape[0]

    thetas = jnp.zeros((2, 1, task.dim))
    jaxpr = jax.make_jaxpr(jax.vmap(task.evaluate))(jax.random.split(jax.random.key(0), 2), thetas)
    assert str(jaxpr).count(" cond[") >= 1
