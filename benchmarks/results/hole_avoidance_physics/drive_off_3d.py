"""3D frames of a rigid chain of 4 s-bots driven at full speed over the open border of the
hole-avoidance arena (C MuJoCo on the task's model, every contact pair): level while its
first s-bots hang beyond the edge, held by the rigid links, then tipping once its centroid
is past it (CPU, Mesa EGL).

    MUJOCO_GL=egl python benchmarks/results/hole_avoidance_physics/drive_off_3d.py OUT.png
"""
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from evojax_swarm.tasks.hole_avoidance import HoleAvoidance  # noqa: E402


def drive_off(task, n=108):
    sw = task.swarm
    model = mujoco.MjModel.from_xml_string(sw.xml)
    data = mujoco.MjData(model)
    data.qpos[:] = sw.qpos_rest
    data.ctrl[:] = np.tile([task.max_wheel_speed, task.max_wheel_speed, 0.0], sw.n_robots)
    frames = []
    for _ in range(n):
        for _ in range(task.n_substeps):
            mujoco.mj_step(model, data)
        frames.append(data.qpos.copy())
    return model, np.asarray(frames)


def render(model, qposes, titles, path, lookat_x=1.45):
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, 360, 480)
    cam = mujoco.MjvCamera()
    cam.lookat[:] = (lookat_x, 0.0, 0.0)
    cam.distance, cam.azimuth, cam.elevation = 0.9, 120.0, -18.0
    fig = Figure(figsize=(3.2 * len(qposes), 2.8))
    FigureCanvasAgg(fig)
    for k, (q, title) in enumerate(zip(qposes, titles)):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        renderer.update_scene(data, camera=cam)
        ax = fig.add_subplot(1, len(qposes), k + 1)
        ax.imshow(renderer.render())
        ax.set_title(title, fontsize=8)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=130)


def main():
    out = sys.argv[1]
    task = HoleAvoidance()
    model, frames = drive_off(task)
    sw = task.swarm
    adr = int(sw.root_qpos[0])
    x = frames[:, adr]
    z = []
    data = mujoco.MjData(model)
    for q in frames:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        z.append(data.xpos[sw.chassis_body, 2].min())
    fell = int(np.argmax(np.asarray(z) < task.rest_chassis_z - task.fall_depth))
    spacing = 2 * task.geometry.turret_radius + task.link_gap
    beyond = lambda k: int(np.sum(x[k] + (np.arange(4) - 1.5) * spacing > 1.5 + task.geometry.turret_radius))  # noqa: E731
    first = int(np.argmax([beyond(k) >= 1 for k in range(len(x))]))
    pick = [first - 10, first, fell - 1, min(fell + 2, len(x) - 1)]
    titles = [f"t = {(k + 1) * task.control_dt:.1f} s: {beyond(k)} s-bot(s) wholly beyond the border" for k in pick[:3]]
    titles += [f"t = {(pick[3] + 1) * task.control_dt:.1f} s: tipped (fall at {(fell + 1) * task.control_dt:.1f} s)"]
    render(model, frames[pick], titles, out)
    print(f"wrote {out}: frames {pick}, fall at control step {fell}, centroid x {x[fell]:.3f} m")


if __name__ == "__main__":
    main()
