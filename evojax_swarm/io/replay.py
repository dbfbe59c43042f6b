"""Pictures of MJX swarm-bot trials: a recorded episode, its top view, an HTML 3D replay.

- :func:`from_frames` turns the frames a task recorded (``qpos`` of every kept
  control step, e.g. :meth:`~evojax_swarm.tasks.coordinated_motion.CoordinatedMotion.record_trial`)
  into a :class:`Recording`: the body poses of every frame and the turret and
  chassis centres of every s-bot.
- :func:`plot_trajectories` draws the top view of Baldassarre et al. 2006 (IEEE
  TSMC-B), Fig. 9: each s-bot's path in a linear swarm-bot, the s-bots drawn at the
  start and (grey, as in the paper) at the end; one panel per trial; holes of the
  hole-avoidance task (Trianni et al.) drawn where the task has them.
- :func:`write_html_replay` writes one self-contained HTML file (no network: the
  renderer is inline JavaScript written for this project) that replays a trial in
  3D with WebGL, or with a 2D canvas painter where WebGL is missing.

Body poses are recomputed on the host from the recorded ``qpos`` with C MuJoCo's
forward kinematics rather than read from ``mjx.Data.xpos``: after ``mjx.step`` the
stored ``xpos`` belongs to the pose *before* the last physics substep (``mj_step``
runs kinematics, then integrates), so it lags ``qpos`` by one substep.
"""

from __future__ import annotations

import dataclasses
import html
import json
import math
import os
from pathlib import Path
from typing import Any, Sequence

import mujoco
import numpy as np

from evojax_swarm.physics.active2d.walls import Shapes

__all__ = ["Recording", "from_frames", "plot_trajectories", "write_html_replay", "recording_html", "replay_payload"]

#: turret radius when the model has no geom named ``turret{i}`` (the s-bot's 11.6 cm diameter)
_TURRET_RADIUS = 0.058


@dataclasses.dataclass(frozen=True, eq=False)
class Recording:
    """One recorded trial. Frame 0 is the world after ``reset``; ``F = n_steps / every + 1``.

    time: f64[F] (s); qpos: f64[F, nq]; xpos: f64[F, nbody, 3]; xquat: f64[F, nbody, 4]
    (MuJoCo's w, x, y, z); turret_pos, chassis_pos: f64[F, n_robots, 3] (world frame);
    chassis_yaw: f64[F, n_robots] (rad, heading of each chassis' front, +x = 0).
    """

    model: mujoco.MjModel
    time: np.ndarray
    qpos: np.ndarray
    xpos: np.ndarray
    xquat: np.ndarray
    turret_pos: np.ndarray
    chassis_pos: np.ndarray
    chassis_yaw: np.ndarray
    turret_radius: float
    fitness: float
    components: dict
    holes: Any = None

    @property
    def n_frames(self) -> int:
        return self.time.shape[0]

    @property
    def dt(self) -> float:
        """Seconds between two frames."""
        return float(self.time[1] - self.time[0]) if self.n_frames > 1 else 0.0

    @property
    def centre(self) -> np.ndarray:
        """f64[F, 2]: centroid of the turrets (the swarm-bot's centre of eq. 3)."""
        return self.turret_pos[:, :, :2].mean(axis=1)

    def frames(self, start: int, stop: int | None = None, **changes) -> "Recording":
        """Frames ``start:stop`` as a recording of their own (e.g. one sub-epoch), with
        any other field replaced by ``changes`` (e.g. ``holes``)."""
        cut = {f: getattr(self, f)[start:stop] for f in _PER_FRAME}
        return dataclasses.replace(self, **cut, **changes)


#: the fields of a :class:`Recording` that hold one entry per frame
_PER_FRAME = ("time", "qpos", "xpos", "xquat", "turret_pos", "chassis_pos", "chassis_yaw")


def _turret_radius(model: mujoco.MjModel) -> float:
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "turret0")
    return float(model.geom_size[g, 0]) if g >= 0 else _TURRET_RADIUS


def _yaw(quat: np.ndarray) -> np.ndarray:
    """Heading (rad) of the body x axis in the floor plane, from quaternions f[..., 4] (w, x, y, z)."""
    w, x, y, z = np.moveaxis(quat, -1, 0)
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def from_frames(
    model: mujoco.MjModel,
    time: np.ndarray,
    qpos: np.ndarray,
    mocap_pos: np.ndarray | None,
    *,
    turret_body: Sequence[int],
    chassis_body: Sequence[int],
    fitness: float,
    components: dict,
    holes: Any = None,
) -> Recording:
    """A :class:`Recording` of recorded frames: body poses by C MuJoCo's kinematics.

    ``model``: the host ``mujoco.MjModel`` of the task's MJX model; ``time``: f[F]
    (s); ``qpos``: f[F, nq]; ``mocap_pos``: f[F, nmocap, 3] (or None without mocap
    bodies); ``turret_body``, ``chassis_body``: the body ids of every s-bot's
    turret and chassis; ``fitness`` and ``components`` (name -> float) of the trial;
    ``holes`` as :func:`plot_trajectories` takes them.
    """
    qpos = np.asarray(qpos, np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != model.nq:
        raise ValueError(f"qpos must be f[F, nq={model.nq}], got shape {qpos.shape}")
    data = mujoco.MjData(model)
    n_frames = qpos.shape[0]
    xpos = np.empty((n_frames, model.nbody, 3))
    xquat = np.empty((n_frames, model.nbody, 4))
    for f in range(n_frames):
        data.qpos[:] = qpos[f]
        if model.nmocap:
            data.mocap_pos[:] = mocap_pos[f]
        mujoco.mj_kinematics(model, data)
        xpos[f] = data.xpos
        xquat[f] = data.xquat
    turret, chassis = np.asarray(turret_body, np.int32), np.asarray(chassis_body, np.int32)
    return Recording(
        model=model,
        time=np.asarray(time, np.float64),
        qpos=qpos,
        xpos=xpos,
        xquat=xquat,
        turret_pos=xpos[:, turret],
        chassis_pos=xpos[:, chassis],
        chassis_yaw=_yaw(xquat[:, chassis]),
        turret_radius=_turret_radius(model),
        fitness=float(fitness),
        components={k: float(v) for k, v in components.items()},
        holes=holes,
    )


# -- top view -----------------------------------------------------------------------


def _hole_rectangles(holes) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Holes -> [(centre f[2], half f[2], angle)].

    Accepts an active2d ``Shapes`` (its boxes; circles are not drawn), or an
    array-like of axis-aligned rectangles, each ``(x_min, y_min, x_max, y_max)``.
    """
    if holes is None:
        return []
    if isinstance(holes, Shapes):
        return [
            (np.asarray(c), np.asarray(h), float(a))
            for c, h, a in zip(np.asarray(holes.box_centre), np.asarray(holes.box_half), np.asarray(holes.box_angle))
        ]
    rects = np.asarray(holes, dtype=float).reshape(-1, 4)
    return [
        (np.array([(x0 + x1) / 2, (y0 + y1) / 2]), np.array([abs(x1 - x0) / 2, abs(y1 - y0) / 2]), 0.0)
        for x0, y0, x1, y1 in rects
    ]


def _draw_swarmbot(ax, rec: Recording, frame: int, *, final: bool, colours) -> None:
    from matplotlib import patches

    r = rec.turret_radius
    for i, (p, yaw) in enumerate(zip(rec.turret_pos[frame, :, :2], rec.chassis_yaw[frame])):
        if final:  # the paper's grey circles at the final position
            ax.add_patch(patches.Circle(p, r, fc="0.7", ec="0.25", lw=0.8, alpha=0.85, zorder=3))
        else:
            ax.add_patch(patches.Circle(p, r, fill=False, ec=colours[i], lw=0.9, ls="--", zorder=3))
        tip = p + 0.8 * r * np.array([math.cos(yaw), math.sin(yaw)])  # chassis front
        ax.plot(*np.stack([p, tip]).T, color="0.15" if final else colours[i], lw=0.9, zorder=4)


def _jumps(xy: np.ndarray, dt: float, max_speed: float = 1.0) -> np.ndarray:
    """bool[T - 1]: frames k -> k + 1 where some s-bot moved faster than ``max_speed`` m/s."""
    step = np.linalg.norm(np.diff(xy, axis=0), axis=-1).max(axis=-1)
    return step > max_speed * max(dt, 1e-9)


def _broken(path: np.ndarray, jump: np.ndarray) -> np.ndarray:
    """``path`` [T, 2] with a NaN row after every jump, so matplotlib lifts the pen."""
    rows = []
    for k in range(len(path)):
        rows.append(path[k])
        if k < len(jump) and jump[k]:
            rows.append(np.full(2, np.nan))
    return np.asarray(rows)


def plot_trajectories(
    recordings: Recording | Sequence[Recording],
    path: str | os.PathLike,
    *,
    titles: Sequence[str] | None = None,
    holes: Any = None,
    ncols: int | None = None,
    panel_size: float = 4.2,
    margin: float = 0.15,
) -> Path:
    """Top view of each trial, one panel per recording; writes a PNG to ``path``.

    Each s-bot's turret path in its own colour from a dot at the start, the
    swarm-bot at the start (dashed turret circles, 11.6 cm across, with a tick
    toward each chassis' front) and at the end (grey), the path of the swarm-bot's
    centre in black, a cross at its start and a star at its end. ``holes``
    (rectangles ``(x_min, y_min, x_max, y_max)`` or an active2d ``Shapes``) overrides
    the recordings' own (their task's ``.holes``). Metres, equal aspect.
    """
    from matplotlib import patches, transforms
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    recs = [recordings] if isinstance(recordings, Recording) else list(recordings)
    if not recs:
        raise ValueError("no recordings to plot")
    path = Path(path)
    n = len(recs)
    ncols = ncols or min(n, 3)
    nrows = math.ceil(n / ncols)
    fig = Figure(figsize=(panel_size * ncols, panel_size * nrows), dpi=120)
    FigureCanvasAgg(fig)
    for k, rec in enumerate(recs):
        ax = fig.add_subplot(nrows, ncols, k + 1)
        colours = [f"C{i % 10}" for i in range(rec.turret_pos.shape[1])]
        xy = rec.turret_pos[:, :, :2]
        lo = xy.reshape(-1, 2).min(axis=0) - rec.turret_radius - margin
        hi = xy.reshape(-1, 2).max(axis=0) + rec.turret_radius + margin
        for centre, half, angle in _hole_rectangles(holes if holes is not None else rec.holes):
            rect = patches.Rectangle(-half, 2 * half[0], 2 * half[1], fc="0.1", ec="black", alpha=0.85, hatch="//")
            rect.set_transform(transforms.Affine2D().rotate(angle).translate(*centre) + ax.transData)
            ax.add_patch(rect)
            lo = np.minimum(lo, centre - np.linalg.norm(half) - 0.02)
            hi = np.maximum(hi, centre + np.linalg.norm(half) + 0.02)
        # A task that restarts its world mid-episode (hole avoidance's second sub-epoch)
        # jumps between two frames: break the lines there instead of drawing the jump.
        jump = _jumps(xy, rec.dt)
        for i in range(xy.shape[1]):
            ax.plot(*_broken(xy[:, i], jump).T, color=colours[i], lw=1.0, zorder=2, label=f"s-bot {i}")
            ax.plot(*xy[0, i], "o", ms=2.5, color=colours[i], zorder=2)
        _draw_swarmbot(ax, rec, 0, final=False, colours=colours)
        _draw_swarmbot(ax, rec, rec.n_frames - 1, final=True, colours=colours)
        c = rec.centre
        ax.plot(*_broken(c, jump).T, color="black", lw=0.8, ls=":", zorder=5, label="centre")
        ax.plot(*c[0], "x", color="black", ms=7, mew=1.5, zorder=6, label="start")
        ax.plot(*c[-1], "*", color="black", ms=9, zorder=6, label="end")
        # equal aspect, square panel: pad the shorter side
        span = float(np.max(hi - lo))
        mid = (lo + hi) / 2
        ax.set_xlim(mid[0] - span / 2, mid[0] + span / 2)
        ax.set_ylim(mid[1] - span / 2, mid[1] + span / 2)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(alpha=0.25)
        title = titles[k] if titles is not None else f"trial {k}"
        ax.set_title(f"{title}: fitness {rec.fitness:.3f}, {rec.time[-1]:.1f} s", fontsize=9)
        if k == 0:
            ax.legend(fontsize=6, loc="best")
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp)
    os.replace(tmp, path)
    return path


# -- HTML replay ------------------------------------------------------------------------

_GEOM_NAMES = {
    int(mujoco.mjtGeom.mjGEOM_PLANE): "plane",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
    int(mujoco.mjtGeom.mjGEOM_BOX): "box",
}


def _rounded(a: np.ndarray, decimals: int) -> list:
    a = np.round(np.asarray(a, np.float64), decimals) + 0.0  # + 0.0 turns -0.0 into 0.0
    return a.reshape(-1).tolist()


def replay_payload(
    model: mujoco.MjModel,
    xpos: np.ndarray,
    xquat: np.ndarray,
    dt: float,
    title: str = "",
    trail_bodies: Sequence[int] | None = None,
    decimals: int = 4,
    holes: Any = None,
) -> dict:
    """The JSON the page replays: visible geoms, per-frame poses of the bodies that carry them.

    Holes (as :func:`plot_trajectories` takes them) become world-fixed black
    boxes 1 mm thick on the floor, ``"body": -1``: a task whose holes exist only
    geometrically (a flat MuJoCo floor) still shows them.
    """
    xpos, xquat = np.asarray(xpos), np.asarray(xquat)
    if xpos.ndim != 3 or xpos.shape[1:] != (model.nbody, 3) or xquat.shape != xpos.shape[:2] + (4,):
        raise ValueError(f"xpos must be f[F, {model.nbody}, 3] and xquat f[F, {model.nbody}, 4]")
    geoms, skipped = [], []
    for g in range(model.ngeom):
        kind = _GEOM_NAMES.get(int(model.geom_type[g]))
        rgba = model.geom_rgba[g]
        if rgba[3] <= 0 or model.geom_group[g] > 2:  # invisible, or in a group hidden by default
            continue
        if kind is None:
            skipped.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom {g}")
            continue
        geoms.append((g, kind))
    bodies = sorted({int(model.geom_bodyid[g]) for g, _ in geoms} | set(trail_bodies or ()))
    slot = {b: k for k, b in enumerate(bodies)}
    poses = np.concatenate([xpos[:, bodies], xquat[:, bodies]], axis=-1)  # f[F, nb, 7]
    # bodies welded to the world (body_weldid 0) never move: the floor, walls, holes' edges
    moving = np.array([b for b in bodies if model.body_weldid[b] != 0], dtype=int)
    pts = xpos[:, moving, :2].reshape(-1, 2) if moving.size else np.zeros((1, 2))
    hole_rects = _hole_rectangles(holes)
    for centre, half, _ in hole_rects:  # the floor drawn must reach every hole
        reach = float(np.linalg.norm(half))
        pts = np.concatenate([pts, [centre - reach, centre + reach]])
    if trail_bodies is None:
        trail_bodies = [
            b for b in range(model.nbody)
            if (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or "").startswith("turret")
        ]
        trail_bodies = [b for b in trail_bodies if b in slot]
    return {
        "title": title,
        "dt": float(dt),
        "nframes": int(xpos.shape[0]),
        "nbodies": len(bodies),
        "frames": _rounded(poses, decimals),
        "extent": _rounded(np.concatenate([pts.min(axis=0), pts.max(axis=0)]), 3),
        "trails": [slot[b] for b in trail_bodies],
        "moving": [slot[int(b)] for b in moving],
        "skipped": skipped,
        "geoms": [
            {
                "name": mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "",
                "type": kind,
                "body": slot[int(model.geom_bodyid[g])],
                "size": _rounded(model.geom_size[g], 5),
                "pos": _rounded(model.geom_pos[g], 5),
                "quat": _rounded(model.geom_quat[g], 5),
                "rgba": _rounded(model.geom_rgba[g], 3),
            }
            for g, kind in geoms
        ]
        + [
            {
                "name": f"hole{k}",
                "type": "box",
                "body": -1,
                "size": _rounded([half[0], half[1], 0.0005], 5),
                "pos": _rounded([centre[0], centre[1], 0.0005], 5),
                "quat": _rounded([math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)], 5),
                "rgba": [0.05, 0.05, 0.05, 1.0],
            }
            for k, (centre, half, angle) in enumerate(hole_rects)
        ],
    }


def write_html_replay(
    model: mujoco.MjModel,
    xpos: np.ndarray,
    xquat: np.ndarray,
    path: str | os.PathLike,
    dt: float,
    title: str = "",
    *,
    trail_bodies: Sequence[int] | None = None,
    decimals: int = 4,
    holes: Any = None,
) -> Path:
    """Write a self-contained HTML page that replays ``xpos``/``xquat`` in 3D.

    ``xpos``: f[F, nbody, 3], ``xquat``: f[F, nbody, 4] (w, x, y, z), as in
    :class:`Recording`; ``dt`` seconds between frames. Every visible plane, sphere,
    capsule, ellipsoid, cylinder and box geom of ``model`` is drawn from its body's
    recorded pose and its ``geom_pos``/``geom_quat``; an infinite floor plane is drawn
    as a checkered square around the trial. ``trail_bodies`` (default: bodies named
    ``turret*``) leave a path on the floor; ``holes`` (rectangles, as
    :func:`plot_trajectories` takes them) are drawn black on the floor. Mouse drag
    orbits, the wheel zooms, *follow* keeps the camera on the robots. Query options: ``?renderer=2d`` forces
    the 2D-canvas painter, ``?frame=K`` opens at frame K. Once the first frame is
    drawn, ``#status`` reads ``rendered frame K of F, G geoms (webgl|2d)`` (and has
    ``data-rendered="1"``); errors go to ``#errors``.
    """
    path = Path(path)
    payload = replay_payload(model, xpos, xquat, dt, title, trail_bodies, decimals, holes)
    data = json.dumps(payload, separators=(",", ":")).replace("</", "<\\/")
    page = _PAGE.replace("@TITLE@", html.escape(title or "replay")).replace("@DATA@", data)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(page, encoding="utf-8")
    os.replace(tmp, path)
    return path


def recording_html(rec: Recording, path: str | os.PathLike, title: str = "") -> Path:
    """:func:`write_html_replay` of a :class:`Recording`."""
    title = title or f"fitness {rec.fitness:.3f}"
    return write_html_replay(rec.model, rec.xpos, rec.xquat, path, rec.dt, title, holes=rec.holes)


_PAGE = r"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>@TITLE@</title>
<style>
  body { margin: 0; font: 13px sans-serif; background: #20232a; color: #ddd; }
  #view { display: block; width: 100vw; height: calc(100vh - 44px); cursor: grab; }
  #bar { height: 44px; display: flex; align-items: center; gap: 10px; padding: 0 10px; box-sizing: border-box; }
  #slider { flex: 1; }
  #hud { position: absolute; left: 8px; top: 6px; pointer-events: none; text-shadow: 0 0 3px #000; }
  #errors { position: absolute; left: 8px; bottom: 52px; color: #f66; white-space: pre; }
  button { min-width: 64px; }
</style>
</head>
<body>
<canvas id="view"></canvas>
<div id="hud"><b id="title"></b><div id="status">loading</div></div>
<div id="errors"></div>
<div id="bar">
  <button id="play">play</button>
  <input id="slider" type="range" min="0" max="0" value="0" step="1">
  <span id="frame">frame 0 / 0</span>
  <select id="speed"><option value="0.25">0.25x</option><option value="1" selected>1x</option><option value="4">4x</option></select>
  <label><input id="follow" type="checkbox" checked> follow</label>
</div>
<script type="application/json" id="replay-data">@DATA@</script>
<script>
"use strict";
var errorsEl = document.getElementById("errors");
var errorCount = 0;
function reportError(msg) {
  errorCount += 1;
  errorsEl.textContent += "error: " + msg + "\n";
  errorsEl.setAttribute("data-errors", String(errorCount));
}
window.onerror = function (msg, src, line, col) { reportError(msg + " (line " + line + ":" + col + ")"); };
window.addEventListener("unhandledrejection", function (e) { reportError("promise: " + e.reason); });

(function main() {
  var D = JSON.parse(document.getElementById("replay-data").textContent);
  var NF = D.nframes, NB = D.nbodies;
  document.getElementById("title").textContent = D.title;

  // ---- small vector / quaternion / matrix algebra (column-major 4x4) ----
  function qmul(a, b) {  // (w, x, y, z)
    return [a[0]*b[0] - a[1]*b[1] - a[2]*b[2] - a[3]*b[3],
            a[0]*b[1] + a[1]*b[0] + a[2]*b[3] - a[3]*b[2],
            a[0]*b[2] - a[1]*b[3] + a[2]*b[0] + a[3]*b[1],
            a[0]*b[3] + a[1]*b[2] - a[2]*b[1] + a[3]*b[0]];
  }
  function qrot(q) {  // rotation matrix rows of a (not necessarily unit) quaternion
    var n = Math.hypot(q[0], q[1], q[2], q[3]) || 1;
    var w = q[0]/n, x = q[1]/n, y = q[2]/n, z = q[3]/n;
    return [[1 - 2*(y*y + z*z), 2*(x*y - w*z), 2*(x*z + w*y)],
            [2*(x*y + w*z), 1 - 2*(x*x + z*z), 2*(y*z - w*x)],
            [2*(x*z - w*y), 2*(y*z + w*x), 1 - 2*(x*x + y*y)]];
  }
  function apply3(R, v) {
    return [R[0][0]*v[0] + R[0][1]*v[1] + R[0][2]*v[2],
            R[1][0]*v[0] + R[1][1]*v[1] + R[1][2]*v[2],
            R[2][0]*v[0] + R[2][1]*v[1] + R[2][2]*v[2]];
  }
  function poseMatrix(p, R) {
    return new Float32Array([R[0][0], R[1][0], R[2][0], 0, R[0][1], R[1][1], R[2][1], 0,
                             R[0][2], R[1][2], R[2][2], 0, p[0], p[1], p[2], 1]);
  }
  function mat4mul(a, b) {
    var o = new Float32Array(16);
    for (var c = 0; c < 4; c++) for (var r = 0; r < 4; r++) {
      var s = 0;
      for (var k = 0; k < 4; k++) s += a[k*4 + r] * b[c*4 + k];
      o[c*4 + r] = s;
    }
    return o;
  }
  function perspective(fovy, aspect, near, far) {
    var f = 1 / Math.tan(fovy / 2), nf = 1 / (near - far);
    return new Float32Array([f/aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near)*nf, -1, 0, 0, 2*far*near*nf, 0]);
  }
  function sub(a, b) { return [a[0]-b[0], a[1]-b[1], a[2]-b[2]]; }
  function cross(a, b) { return [a[1]*b[2]-a[2]*b[1], a[2]*b[0]-a[0]*b[2], a[0]*b[1]-a[1]*b[0]]; }
  function dot(a, b) { return a[0]*b[0] + a[1]*b[1] + a[2]*b[2]; }
  function unit(a) { var n = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0]/n, a[1]/n, a[2]/n]; }
  function lookAt(eye, target, up) {
    var f = unit(sub(target, eye)), s = unit(cross(f, up)), u = cross(s, f);
    return new Float32Array([s[0], u[0], -f[0], 0, s[1], u[1], -f[1], 0, s[2], u[2], -f[2], 0,
                             -dot(s, eye), -dot(u, eye), dot(f, eye), 1]);
  }

  // ---- meshes: flat arrays of triangle vertices and normals, in the geom frame ----
  function Mesh() { this.p = []; this.n = []; }
  Mesh.prototype.tri = function (a, b, c, na, nb, nc) {
    this.p.push(a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2]);
    this.n.push(na[0], na[1], na[2], nb[0], nb[1], nb[2], nc[0], nc[1], nc[2]);
  };
  Mesh.prototype.quad = function (a, b, c, d, na, nb, nc, nd) {  // counter-clockwise a b c d
    this.tri(a, b, c, na, nb, nc); this.tri(a, c, d, na, nc, nd);
  };
  function boxMesh(hx, hy, hz) {
    var m = new Mesh();
    var faces = [  // normal, two in-face axes (u x v = normal)
      [[1,0,0],[0,1,0],[0,0,1]], [[-1,0,0],[0,0,1],[0,1,0]], [[0,1,0],[0,0,1],[1,0,0]],
      [[0,-1,0],[1,0,0],[0,0,1]], [[0,0,1],[1,0,0],[0,1,0]], [[0,0,-1],[0,1,0],[1,0,0]]];
    var h = [hx, hy, hz];
    faces.forEach(function (f) {
      var n = f[0], u = f[1], v = f[2];
      function corner(su, sv) {
        return [0, 1, 2].map(function (k) { return (n[k] + su*u[k] + sv*v[k]) * h[k]; });
      }
      m.quad(corner(-1, -1), corner(1, -1), corner(1, 1), corner(-1, 1), n, n, n, n);
    });
    return m;
  }
  // A surface of revolution around z: profile [(radius, z, normal_r, normal_z)] from bottom to top.
  function revolve(m, profile, segments) {
    for (var i = 0; i < profile.length - 1; i++) {
      var a = profile[i], b = profile[i + 1];
      for (var s = 0; s < segments; s++) {
        // (s + 1) % segments: the last quad closes on exactly the first vertex, no crack at 2 pi
        var t0 = 2*Math.PI*s/segments, t1 = 2*Math.PI*((s + 1) % segments)/segments;
        var c0 = Math.cos(t0), s0 = Math.sin(t0), c1 = Math.cos(t1), s1 = Math.sin(t1);
        var pa0 = [a[0]*c0, a[0]*s0, a[1]], pa1 = [a[0]*c1, a[0]*s1, a[1]];
        var pb0 = [b[0]*c0, b[0]*s0, b[1]], pb1 = [b[0]*c1, b[0]*s1, b[1]];
        var na0 = [a[2]*c0, a[2]*s0, a[3]], na1 = [a[2]*c1, a[2]*s1, a[3]];
        var nb0 = [b[2]*c0, b[2]*s0, b[3]], nb1 = [b[2]*c1, b[2]*s1, b[3]];
        // at a pole (radius 0) the quad is a triangle: no degenerate triangles, which
        // leave speckled seams under multisampling on some rasterizers
        if (a[0] > 0) m.tri(pa0, pa1, pb1, na0, na1, nb1);
        if (b[0] > 0) m.tri(pa0, pb1, pb0, na0, nb1, nb0);
      }
    }
    return m;
  }
  function sphereProfile(r, zc, from, to, rings) {  // latitudes from..to (rad), centre zc
    var out = [];
    for (var k = 0; k <= rings; k++) {
      var lat = from + (to - from) * k / rings;
      out.push([r*Math.cos(lat), zc + r*Math.sin(lat), Math.cos(lat), Math.sin(lat)]);
    }
    return out;
  }
  function sphereMesh(r) { return revolve(new Mesh(), sphereProfile(r, 0, -Math.PI/2, Math.PI/2, 12), 20); }
  function ellipsoidMesh(a, b, c) {
    var m = sphereMesh(1);
    for (var i = 0; i < m.p.length; i += 3) {
      m.p[i] *= a; m.p[i+1] *= b; m.p[i+2] *= c;
      var nn = unit([m.n[i]/a, m.n[i+1]/b, m.n[i+2]/c]);
      m.n[i] = nn[0]; m.n[i+1] = nn[1]; m.n[i+2] = nn[2];
    }
    return m;
  }
  function cylinderMesh(r, h) {
    var m = revolve(new Mesh(), [[r, -h, 1, 0], [r, h, 1, 0]], 32);
    revolve(m, [[r, h, 0, 1], [0, h, 0, 1]], 32);     // top cap
    revolve(m, [[0, -h, 0, -1], [r, -h, 0, -1]], 32);  // bottom cap
    return m;
  }
  function capsuleMesh(r, h) {
    var prof = sphereProfile(r, -h, -Math.PI/2, 0, 6).concat(sphereProfile(r, h, 0, Math.PI/2, 6));
    return revolve(new Mesh(), prof, 24);
  }
  var ext = D.extent;  // [xmin, ymin, xmax, ymax] of the moving bodies
  var floorHalf = Math.max(1.0, 0.5 * Math.max(ext[2] - ext[0], ext[3] - ext[1]) + 1.0);
  var floorCentre = [0.5 * (ext[0] + ext[2]), 0.5 * (ext[1] + ext[3])];
  function planeMesh(g) {
    var hx = g.size[0] > 0 ? g.size[0] : floorHalf, hy = g.size[1] > 0 ? g.size[1] : floorHalf;
    var cx = 0, cy = 0;
    if (!(g.size[0] > 0)) { cx = floorCentre[0] - g.pos[0]; cy = floorCentre[1] - g.pos[1]; }
    var m = new Mesh(), n = [0, 0, 1];
    m.quad([cx - hx, cy - hy, 0], [cx + hx, cy - hy, 0], [cx + hx, cy + hy, 0], [cx - hx, cy + hy, 0], n, n, n, n);
    return m;
  }
  function geomMesh(g) {
    var s = g.size;
    switch (g.type) {
      case "box": return boxMesh(s[0], s[1], s[2]);
      case "sphere": return sphereMesh(s[0]);
      case "ellipsoid": return ellipsoidMesh(s[0], s[1], s[2]);
      case "cylinder": return cylinderMesh(s[0], s[1]);
      case "capsule": return capsuleMesh(s[0], s[1]);
      case "plane": return planeMesh(g);
    }
    throw new Error("unsupported geom type " + g.type);
  }
  var meshes = D.geoms.map(geomMesh);

  // ---- poses of frame f ----
  function bodyPose(f, b) {
    var o = (f * NB + b) * 7, F = D.frames;
    return { p: [F[o], F[o+1], F[o+2]], q: [F[o+3], F[o+4], F[o+5], F[o+6]] };
  }
  function geomPose(f, g) {
    if (g.body < 0) return { p: g.pos, R: qrot(g.quat) };  // fixed in the world
    var bp = bodyPose(f, g.body), R = qrot(bp.q), off = apply3(R, g.pos);
    return { p: [bp.p[0] + off[0], bp.p[1] + off[1], bp.p[2] + off[2]], R: qrot(qmul(bp.q, g.quat)) };
  }
  function robotsCentre(f) {  // mean position of the bodies that are not welded to the world
    var c = [0, 0, 0], k = D.moving.length;
    D.moving.forEach(function (b) { var p = bodyPose(f, b).p; c[0] += p[0]; c[1] += p[1]; c[2] += p[2]; });
    return k ? [c[0]/k, c[1]/k, c[2]/k] : [0, 0, 0];
  }

  // ---- camera: orbit around a target, z up ----
  var cam = { az: -Math.PI/2 + 0.35, el: 0.6, dist: 1.0, target: robotsCentre(0) };
  (function initialDistance() {
    var r = 0.1;
    D.moving.forEach(function (b) {
      var p = bodyPose(0, b).p;
      r = Math.max(r, Math.hypot(p[0] - cam.target[0], p[1] - cam.target[1]));
    });
    cam.dist = Math.min(Math.max(3.2 * r, 0.5), 20);
  })();
  function cameraEye() {
    var t = cam.target;
    return [t[0] + cam.dist*Math.cos(cam.el)*Math.cos(cam.az), t[1] + cam.dist*Math.cos(cam.el)*Math.sin(cam.az),
            t[2] + cam.dist*Math.sin(cam.el)];
  }
  var LIGHT = unit([0.35, -0.25, 1.0]);

  var canvas = document.getElementById("view");
  var force2d = /[?&]renderer=2d\b/.test(location.search);
  var gl = null;
  if (!force2d) {
    try {
      gl = canvas.getContext("webgl", { antialias: true, preserveDrawingBuffer: true }) ||
           canvas.getContext("experimental-webgl", { preserveDrawingBuffer: true });
    } catch (e) { gl = null; }
  }
  var renderer = gl ? webglRenderer(gl) : canvasRenderer(canvas.getContext("2d"));

  function viewProjection(width, height) {
    var near = Math.max(0.005, cam.dist * 0.02), far = cam.dist * 4 + floorHalf * 4;
    return mat4mul(perspective(0.75, width / Math.max(height, 1), near, far), lookAt(cameraEye(), cam.target, [0, 0, 1]));
  }
  function resize() {
    var dpr = window.devicePixelRatio || 1;
    var w = Math.max(1, Math.round(canvas.clientWidth * dpr)), h = Math.max(1, Math.round(canvas.clientHeight * dpr));
    if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  }

  // ---- WebGL: one program, Lambert lighting, a world-space checker for the floor ----
  function webglRenderer(gl) {
    var VS = "attribute vec3 aPos; attribute vec3 aNormal; uniform mat4 uModel; uniform mat4 uViewProj;" +
      "varying vec3 vNormal; varying vec3 vWorld;" +
      "void main() { vec4 w = uModel * vec4(aPos, 1.0); vWorld = w.xyz;" +
      " vNormal = (uModel * vec4(aNormal, 0.0)).xyz; gl_Position = uViewProj * w; }";
    var FS = "precision mediump float; uniform vec4 uColor; uniform vec3 uLight; uniform float uTile; uniform float uLit;" +
      "varying vec3 vNormal; varying vec3 vWorld;" +
      "void main() { vec3 c = uColor.rgb;" +
      " if (uTile > 0.0) { float k = mod(floor(vWorld.x / uTile) + floor(vWorld.y / uTile), 2.0); c *= 0.88 + 0.12 * k;" +
      "   vec2 m = abs(fract(vWorld.xy + 0.5) - 0.5); if (min(m.x, m.y) < 0.004) c *= 0.6; }" +
      " float lambert = max(dot(normalize(vNormal), uLight), 0.0);" +
      " float shade = mix(1.0, 0.35 + 0.65 * lambert, uLit);" +
      " gl_FragColor = vec4(c * shade, 1.0); }";
    function shader(type, src) {
      var s = gl.createShader(type);
      gl.shaderSource(s, src); gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error("shader: " + gl.getShaderInfoLog(s));
      return s;
    }
    var prog = gl.createProgram();
    gl.attachShader(prog, shader(gl.VERTEX_SHADER, VS));
    gl.attachShader(prog, shader(gl.FRAGMENT_SHADER, FS));
    gl.linkProgram(prog);
    if (!gl.getProgramParameter(prog, gl.LINK_STATUS)) throw new Error("link: " + gl.getProgramInfoLog(prog));
    gl.useProgram(prog);
    var aPos = gl.getAttribLocation(prog, "aPos"), aNormal = gl.getAttribLocation(prog, "aNormal");
    var u = {};
    ["uModel", "uViewProj", "uColor", "uLight", "uTile", "uLit"].forEach(function (n) { u[n] = gl.getUniformLocation(prog, n); });
    function buffer(data) {
      var b = gl.createBuffer();
      gl.bindBuffer(gl.ARRAY_BUFFER, b);
      gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(data), gl.STATIC_DRAW);
      return b;
    }
    var buffers = meshes.map(function (m) { return { p: buffer(m.p), n: buffer(m.n), count: m.p.length / 3 }; });
    var trails = D.trails.map(function (b) {  // floor-level path of each trail body, all frames
      var pts = [];
      for (var f = 0; f < NF; f++) { var p = bodyPose(f, b).p; pts.push(p[0], p[1], 0.002); }
      return buffer(pts);
    });
    var identity = poseMatrix([0, 0, 0], [[1, 0, 0], [0, 1, 0], [0, 0, 1]]);
    gl.enable(gl.DEPTH_TEST);
    gl.uniform3fv(u.uLight, new Float32Array(LIGHT));
    return {
      name: "webgl",
      draw: function (f) {
        resize();
        gl.viewport(0, 0, canvas.width, canvas.height);
        gl.clearColor(0.13, 0.14, 0.17, 1);
        gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
        gl.uniformMatrix4fv(u.uViewProj, false, viewProjection(canvas.width, canvas.height));
        gl.uniform1f(u.uLit, 1);
        D.geoms.forEach(function (g, i) {
          var pose = geomPose(f, g), bf = buffers[i];
          gl.uniformMatrix4fv(u.uModel, false, poseMatrix(pose.p, pose.R));
          gl.uniform4fv(u.uColor, new Float32Array(g.rgba));
          gl.uniform1f(u.uTile, g.type === "plane" ? 0.1 : 0);
          if (g.type === "plane") { gl.enable(gl.POLYGON_OFFSET_FILL); gl.polygonOffset(1, 1); }
          gl.bindBuffer(gl.ARRAY_BUFFER, bf.p); gl.enableVertexAttribArray(aPos);
          gl.vertexAttribPointer(aPos, 3, gl.FLOAT, false, 0, 0);
          gl.bindBuffer(gl.ARRAY_BUFFER, bf.n); gl.enableVertexAttribArray(aNormal);
          gl.vertexAttribPointer(aNormal, 3, gl.FLOAT, false, 0, 0);
          gl.drawArrays(gl.TRIANGLES, 0, bf.count);
          gl.disable(gl.POLYGON_OFFSET_FILL);
        });
        gl.uniformMatrix4fv(u.uModel, false, identity);
        gl.uniform1f(u.uTile, 0); gl.uniform1f(u.uLit, 0);
        gl.disableVertexAttribArray(aNormal); gl.vertexAttrib3f(aNormal, 0, 0, 1);
        trails.forEach(function (b, k) {
          var g = D.geoms.filter(function (gg) { return gg.body === D.trails[k]; })[0];
          var c = g ? g.rgba : [1, 1, 0, 1];
          gl.uniform4fv(u.uColor, new Float32Array([c[0], c[1], c[2], 1]));
          gl.bindBuffer(gl.ARRAY_BUFFER, b); gl.enableVertexAttribArray(aPos);
          gl.vertexAttribPointer(aPos, 3, gl.FLOAT, false, 0, 0);
          gl.drawArrays(gl.LINE_STRIP, 0, f + 1);
        });
        var err = gl.getError();
        if (err !== gl.NO_ERROR) throw new Error("WebGL error " + err);
      }
    };
  }

  // ---- 2D canvas: the same meshes, painter's algorithm (far triangles first) ----
  function canvasRenderer(ctx) {
    function project(VP, p) {
      var x = VP[0]*p[0] + VP[4]*p[1] + VP[8]*p[2] + VP[12], y = VP[1]*p[0] + VP[5]*p[1] + VP[9]*p[2] + VP[13];
      var w = VP[3]*p[0] + VP[7]*p[1] + VP[11]*p[2] + VP[15];
      return [x / w, y / w, w];
    }
    function colour(rgb, k) {
      return "rgb(" + [0, 1, 2].map(function (i) { return Math.round(255 * Math.min(1, rgb[i] * k)); }).join(",") + ")";
    }
    return {
      name: "2d",
      draw: function (f) {
        resize();
        var W = canvas.width, H = canvas.height, VP = viewProjection(W, H), near = Math.max(0.005, cam.dist * 0.02);
        ctx.fillStyle = "rgb(33,36,43)"; ctx.fillRect(0, 0, W, H);
        function toScreen(q) { return [(q[0] + 1) * W / 2, (1 - q[1]) * H / 2]; }
        var tris = [];
        D.geoms.forEach(function (g, i) {
          var pose = geomPose(f, g), m = meshes[i];
          if (g.type === "plane") {  // tiles, so that the checker shows and no tile crosses the camera
            var P = m.p, x0 = Math.min(P[0], P[3], P[6]), x1 = Math.max(P[0], P[3], P[6]);
            var y0 = Math.min(P[1], P[4], P[7]), y1 = Math.max(P[1], P[4], P[7]);
            var tile = Math.max(0.1, (x1 - x0) / 40);
            for (var x = x0; x < x1 - 1e-9; x += tile) for (var y = y0; y < y1 - 1e-9; y += tile) {
              var corners = [[x, y, 0], [x + tile, y, 0], [x + tile, y + tile, 0], [x, y + tile, 0]].map(function (c) {
                var w = apply3(pose.R, c); return [w[0] + pose.p[0], w[1] + pose.p[1], w[2] + pose.p[2]];
              });
              var pr = corners.map(function (c) { return project(VP, c); });
              if (pr.some(function (q) { return q[2] < near; })) continue;
              var k = (Math.round(x / tile) + Math.round(y / tile)) % 2 ? 1.0 : 0.88;
              tris.push({ layer: 0, depth: (pr[0][2] + pr[2][2]) / 2, pts: pr.map(toScreen),
                          fill: colour(g.rgba, k * (0.35 + 0.65 * LIGHT[2])) });
            }
            return;
          }
          for (var t = 0; t < m.p.length; t += 9) {
            var pts = [], depth = 0, ok = true;
            for (var v = 0; v < 3; v++) {
              var loc = [m.p[t + 3*v], m.p[t + 3*v + 1], m.p[t + 3*v + 2]], w = apply3(pose.R, loc);
              var q = project(VP, [w[0] + pose.p[0], w[1] + pose.p[1], w[2] + pose.p[2]]);
              if (q[2] < near) ok = false;
              pts.push(toScreen(q)); depth += q[2] / 3;
            }
            if (!ok) continue;
            var area = (pts[1][0] - pts[0][0]) * (pts[2][1] - pts[0][1]) - (pts[2][0] - pts[0][0]) * (pts[1][1] - pts[0][1]);
            if (area > 0) continue;  // back face (screen y points down)
            var n = apply3(pose.R, unit([m.n[t] + m.n[t+3] + m.n[t+6], m.n[t+1] + m.n[t+4] + m.n[t+7], m.n[t+2] + m.n[t+5] + m.n[t+8]]));
            tris.push({ layer: g.body < 0 ? 1 : 2, depth: depth, pts: pts, fill: colour(g.rgba, 0.35 + 0.65 * Math.max(0, dot(n, LIGHT))) });
          }
        });
        // floor tiles, then what lies flat on it (holes), then the robots; far to near in each layer
        tris.sort(function (a, b) { return (a.layer === b.layer) ? b.depth - a.depth : a.layer - b.layer; });
        function fill(tr) {
          ctx.beginPath(); ctx.moveTo(tr.pts[0][0], tr.pts[0][1]);
          for (var k = 1; k < tr.pts.length; k++) ctx.lineTo(tr.pts[k][0], tr.pts[k][1]);
          ctx.closePath(); ctx.fillStyle = tr.fill; ctx.strokeStyle = tr.fill; ctx.lineWidth = 0.5; ctx.fill(); ctx.stroke();
        }
        tris.filter(function (tr) { return tr.layer < 2; }).forEach(fill);
        D.trails.forEach(function (b) {  // on the floor, under the robots
          ctx.beginPath();
          for (var ff = 0; ff <= f; ff++) {
            var p = bodyPose(ff, b).p, q = project(VP, [p[0], p[1], 0.002]);
            if (q[2] < near) continue;
            var s = toScreen(q);
            if (ff === 0) ctx.moveTo(s[0], s[1]); else ctx.lineTo(s[0], s[1]);
          }
          ctx.strokeStyle = "rgba(255,255,160,0.8)"; ctx.lineWidth = 1; ctx.stroke();
        });
        tris.filter(function (tr) { return tr.layer === 2; }).forEach(fill);
      }
    };
  }

  // ---- playback ----
  var slider = document.getElementById("slider"), frameEl = document.getElementById("frame");
  var playBtn = document.getElementById("play"), speedEl = document.getElementById("speed");
  var followEl = document.getElementById("follow");
  slider.max = String(NF - 1);
  var asked = /[?&]frame=(\d+)/.exec(location.search);
  var state = { frame: asked ? Math.min(NF - 1, parseInt(asked[1], 10)) : 0, playing: false, last: null, acc: 0 };
  function render() {
    if (followEl.checked) cam.target = robotsCentre(state.frame);
    renderer.draw(state.frame);
    slider.value = String(state.frame);
    frameEl.textContent = "frame " + state.frame + " / " + (NF - 1) + ", t = " + (state.frame * D.dt).toFixed(2) + " s";
  }
  function tick(now) {
    if (!state.playing) return;
    if (state.last !== null) state.acc += (now - state.last) / 1000 * parseFloat(speedEl.value);
    state.last = now;
    var step = D.dt > 0 ? Math.floor(state.acc / D.dt) : 1;
    if (step > 0) {
      state.acc -= step * D.dt;
      state.frame = (state.frame + step) % NF;
      render();
    }
    requestAnimationFrame(tick);
  }
  playBtn.onclick = function () {
    state.playing = !state.playing;
    playBtn.textContent = state.playing ? "pause" : "play";
    state.last = null; state.acc = 0;
    if (state.playing) requestAnimationFrame(tick);
  };
  slider.oninput = function () { state.frame = parseInt(slider.value, 10); render(); };
  followEl.onchange = render;
  var drag = null;
  canvas.addEventListener("mousedown", function (e) { drag = [e.clientX, e.clientY]; canvas.style.cursor = "grabbing"; });
  window.addEventListener("mouseup", function () { drag = null; canvas.style.cursor = "grab"; });
  window.addEventListener("mousemove", function (e) {
    if (!drag) return;
    cam.az -= (e.clientX - drag[0]) * 0.008;
    cam.el = Math.min(1.55, Math.max(0.05, cam.el + (e.clientY - drag[1]) * 0.008));
    drag = [e.clientX, e.clientY];
    render();
  });
  canvas.addEventListener("wheel", function (e) {
    e.preventDefault();
    cam.dist = Math.min(50, Math.max(0.05, cam.dist * Math.exp(e.deltaY * 0.001)));
    render();
  }, { passive: false });
  window.addEventListener("resize", render);

  render();
  var status = document.getElementById("status");
  status.textContent = "rendered frame " + state.frame + " of " + NF + ", " + D.geoms.length + " geoms (" + renderer.name + ")" +
    (D.skipped.length ? ", skipped " + D.skipped.join(" ") : "");
  status.setAttribute("data-rendered", "1");
})();
</script>
</body>
</html>
"""
