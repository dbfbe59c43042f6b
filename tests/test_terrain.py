"""The hole-avoidance arena as geometry (evojax_swarm.physics.mjx.terrain).

Floor tiles against the geometric floor test; MJX's broad phase bound against every
contact C MuJoCo finds; and a swarm-bot driven over the open border in MJX (pruned
pairs) and in C MuJoCo (every pair): hanging s-bots held level by the rigid links,
then the fall, by physics, at the same step.
"""

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx
from mujoco.mjx._src import collision_driver

from evojax_swarm.physics.mjx import formations, stepping, terrain
from evojax_swarm.tasks.hole_avoidance import HoleAvoidance, on_ground


def test_the_papers_arena_is_nine_boxes_that_cover_the_floor_exactly():
    rects = terrain.floor_rectangles(3.0, terrain._holes(3.0, 0.6, 0.6))
    assert len(rects) == 9
    area = sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in rects)
    assert math.isclose(area, 9.0 - 4 * 0.36, rel_tol=1e-9)
    rng = np.random.default_rng(0)
    for p in rng.uniform(-1.7, 1.7, (4000, 2)):
        covered = sum(x0 <= p[0] <= x1 and y0 <= p[1] <= y1 for x0, y0, x1, y1 in rects)
        assert covered == int(bool(on_ground(jnp.asarray(p), 1.5, 0.6, 0.3)))  # no overlap, no gap
    assert terrain.floor_rectangles(3.0, ()) == ((-1.5, -1.5, 1.5, 1.5),)  # Fig. 3a: open borders, no holes
    assert len(terrain.hole_arena(hole_offset=0.75).floor) == 9
    with pytest.raises(ValueError, match="drop"):
        terrain.Terrain(floor=((-1, -1, 1, 1),), drop=0.1)


def _touching_pairs_are_kept(model, data, k, arena):
    """Every sphere-box contact C MuJoCo finds is among the k pairs MJX's broad phase keeps."""
    for key, pairs in collision_driver._geom_groups(model).items():
        g = np.asarray([(g1, g2) for g1, g2, _ in pairs])
        if not np.isin(g, arena).any() or len(g) <= k:
            continue
        dist = np.linalg.norm(data.geom_xpos[g[:, 1]] - data.geom_xpos[g[:, 0]], axis=1)
        dist = dist - model.geom_rbound[g[:, 0]] - model.geom_rbound[g[:, 1]]
        kept = {tuple(sorted(p)) for p in g[np.argsort(dist, kind="stable")[:k]]}
        for c in data.contact[: data.ncon]:
            pair = tuple(sorted((int(c.geom1), int(c.geom2))))
            if pair in {tuple(sorted(p)) for p in g}:
                assert pair in kept, f"contact {pair} (dist {c.dist:.4f}) dropped by max_geom_pairs = {k}"


def test_broad_phase_bound_never_drops_a_touching_pair():
    arena = terrain.hole_arena()
    sw = formations.build(formations.make_formation("line", 4), terrain=arena)
    k = int(sw.model.numeric_data[mujoco.mj_name2id(sw.model, mujoco.mjtObj.mjOBJ_NUMERIC, "max_geom_pairs")])
    n_pairs = max(len(p) for p in collision_driver._geom_groups(sw.model).values())
    assert k == 32 and n_pairs == 72  # 8 spheres x at most 4 overlapping boxes, of 8 x 9
    boxes = [mujoco.mj_name2id(sw.model, mujoco.mjtObj.mjOBJ_GEOM, f"arena{i}") for i in range(len(arena.floor))]
    data = mujoco.MjData(sw.model)
    rng = np.random.default_rng(1)
    adr = int(sw.root_qpos[0])
    checked = 0
    for _ in range(300):  # the chain anywhere on (or just beyond) the arena, any yaw, a little sunk
        data.qpos[:] = sw.qpos_rest
        data.qpos[adr : adr + 2] = rng.uniform(-1.6, 1.6, 2)
        data.qpos[adr + 2] -= rng.uniform(0.0, 0.01)
        yaw = rng.uniform(-math.pi, math.pi)
        data.qpos[adr + 3 : adr + 7] = (math.cos(yaw / 2), 0, 0, math.sin(yaw / 2))
        data.qpos[sw.turret_qpos] = rng.uniform(-math.pi, math.pi, sw.n_robots)
        mujoco.mj_forward(sw.model, data)
        checked += data.ncon
        _touching_pairs_are_kept(sw.model, data, k, boxes)
    assert checked > 1000


@pytest.fixture(scope="module")
def drive_off():
    """The rigid chain along x from the arena centre, full speed ahead along the y = 0
    corridor to the open border at x = 1.5, in MJX (the task's model: pruned pairs) and
    in C MuJoCo (every pair): chassis heights and centroid per control step."""
    task = HoleAvoidance(ground_noise=0.0, traction_noise=0.0)
    sw, n = task.swarm, 110
    ctrl = np.tile([task.max_wheel_speed, task.max_wheel_speed, 0.0], sw.n_robots)
    chassis = np.asarray(sw.chassis_body)

    def run(d, n_substeps):
        def control(d, _):
            d = stepping.substeps(task.mjx_model, d.replace(ctrl=jnp.asarray(ctrl, jnp.float32)), n_substeps,
                                  task.solver_options)  # fmt: skip
            return d, (d.xpos[chassis, 2], d.qpos[:2])

        return jax.lax.scan(control, d, None, length=n)[1]

    d0 = mjx.make_data(task.mjx_model).replace(qpos=jnp.asarray(sw.qpos_rest, jnp.float32))
    z_mjx, xy_mjx = jax.jit(run, static_argnums=1)(d0, task.n_substeps)

    plain = mujoco.MjModel.from_xml_string(sw.xml.split("  <custom>")[0] + "</mujoco>\n")  # no max_geom_pairs
    plain = stepping.configure(plain)
    data = mujoco.MjData(plain)
    data.qpos[:] = sw.qpos_rest
    data.ctrl[:] = ctrl
    z_c, xy_c = [], []
    for _ in range(n):
        for _ in range(task.n_substeps):
            # mj_step leaves xpos of the step's start, as mjx.step does
            mujoco.mj_step(plain, data)
        z_c.append(data.xpos[chassis, 2].copy())
        xy_c.append(data.qpos[:2].copy())
    return task, np.asarray(z_mjx), np.asarray(xy_mjx), np.asarray(z_c), np.asarray(xy_c)


# 110 control steps in MJX and in C MuJoCo (25 s CPU): CI's extended step
@pytest.mark.slow
@pytest.mark.extended
def test_a_chain_hangs_from_its_links_then_falls_over_the_border(drive_off):
    task, z_mjx, xy_mjx, z_c, xy_c = drive_off
    rest = task.rest_chassis_z
    for z, xy in ((z_mjx, xy_mjx), (z_c, xy_c)):
        fell = np.any(z < rest - task.fall_depth, axis=1)
        first = int(np.argmax(fell))
        assert fell.any() and not fell[:first].any()
        # Before the fall the chain drives level along the corridor, even with its first
        # two s-bots wholly beyond the border (turret centres past x = 1.5 + 5.8 cm).
        spacing = 2 * task.geometry.turret_radius + task.link_gap
        front = xy[:, 0] + 1.5 * spacing  # s-bot 3, the leading one
        hanging = (front - spacing > 1.5 + task.geometry.turret_radius) & (np.arange(len(z)) < first)
        assert hanging.any() and np.all(np.abs(z[hanging] - rest) < 0.015)
        # It tips once its centroid is past the edge, within a few centimetres.
        assert 1.45 < xy[first, 0] < 1.6, xy[first, 0]
        assert abs(xy[first, 1]) < 0.01
        # The fall is detected (and the task's world frozen) long before anything could
        # reach the room's floor, which the task leaves out of the physics (room_floor =
        # False): the lowest chassis is less than a third of the way down.
        assert rest - z[first].min() < task.drop / 3, rest - z[first].min()
    # MJX with the pruned broad phase and C MuJoCo with every pair fall at the same step
    # (within one control step) and agree on the way there.
    f_mjx = int(np.argmax(np.any(z_mjx < rest - task.fall_depth, axis=1)))
    f_c = int(np.argmax(np.any(z_c < rest - task.fall_depth, axis=1)))
    assert abs(f_mjx - f_c) <= 1
    np.testing.assert_allclose(xy_mjx[: min(f_mjx, f_c)], xy_c[: min(f_mjx, f_c)], atol=0.01)


def test_exploration_bound_of_the_papers_arena():
    from evojax_swarm.studies.hole_avoidance import exploration_bound

    free = exploration_bound()  # 3 m from the centre (0.15 m/s for 20 s), turns free
    assert (free["zones"], free["n_zones"]) == (12, 25) and free["f_x"] == 0.48
    path = np.asarray(free["path"])
    assert np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)) <= 3.0 + 1e-9
    assert exploration_bound(turn_radius=0.204)["zones"] == 10  # turning in place costs time
    assert exploration_bound(path_length=0.0)["zones"] == 1  # the start zone
    assert exploration_bound(path_length=0.43)["zones"] == 4  # to the corner of four zones (0.424 m)
    assert exploration_bound(hole_size=0.0)["zones"] >= free["zones"]
