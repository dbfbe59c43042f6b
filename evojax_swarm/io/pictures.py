"""Pictures of the best controller at work, for every task: one entry point, :func:`draw_best`.

The task side only records (``Evaluator.record(key, theta)``, :mod:`evojax_swarm.tasks.base`):
it runs its own episode(s) and returns host arrays. This module, above the tasks,
draws those arrays; :func:`draw` dispatches on the task's type (``functools.singledispatch``,
so a subclass draws like its parent unless it registers its own drawing):

- Khepera obstacle avoidance and aggregation: a top view of one episode, every
  robot's path from a dot at its start to its disc and heading at the end, fixed
  robots grey (``<task name>_best.png``);
- Morphobot phototaxis (Ben Zion et al. 2023): the swarm's last frame over its last
  minute of paths, and the fraction in the light F(t) of eq. 5 beside its time
  average, the fitness (``phototaxis_best.png``);
- swarm-bot coordinated motion (Baldassarre et al. 2006, Fig. 9): top views of three
  trials (``trajectories.png``) and a 3D HTML replay of the first (``replay.html``),
  through :mod:`.replay`;
- hole avoidance (Trianni et al. 2006): the same, each epoch in two panels, e1 on
  flat ground and e2 among the holes, and the replay of the first e2;
- ant aggregation (Pagliuca et al., seed 004, Fig. 5): the torsos' paths
  (``ant_tracks.png``).

A task whose ``record`` returns ``None`` (the benchmark functions) has nothing to draw.
"""

from __future__ import annotations

import functools
import os
import warnings
from pathlib import Path
from typing import NamedTuple

import jax
import numpy as np
from matplotlib import collections, colormaps, patches
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from evojax_swarm.io import replay
from evojax_swarm.physics.active2d import diffdrive, render
from evojax_swarm.tasks.ant_aggregation import AntAggregation
from evojax_swarm.tasks.base import Evaluator
from evojax_swarm.tasks.coordinated_motion import CoordinatedMotion
from evojax_swarm.tasks.hole_avoidance import HoleAvoidance
from evojax_swarm.tasks.khepera import KheperaObstacleAvoidance
from evojax_swarm.tasks.morphobots import Phototaxis

__all__ = ["draw_best", "draw", "sbot_recordings", "plot_tracks"]

#: what a picture of the best controller shows, said on it (the console reports another number)
_ONE_TRIAL = ("the best genome in one new trial; the evolution's best_fitness (console, summary.json) "
              "is its estimate over the evolution's own trials")

#: the frame arrays of an MJX recording; every other entry but ``fitness`` is a fitness component
_SBOT_FRAMES = ("time", "qpos", "mocap_pos")


def draw_best(task: Evaluator, out_dir: str | os.PathLike, theta, key: jax.Array) -> list[Path]:
    """Record ``theta`` (f32[dim]) at work in ``task`` with ``key`` and draw it into ``out_dir``.

    Returns the files written, ``[]`` for a task with nothing to draw.
    """
    theta = np.asarray(theta, np.float32)
    recording = task.record(key, theta)
    if recording is None:
        return []
    return draw(task, recording, Path(out_dir), theta)


@functools.singledispatch
def draw(task: Evaluator, recording: dict, out_dir: Path, theta: np.ndarray) -> list[Path]:
    """Draw what ``task.record`` returned; one registered drawing per task type."""
    warnings.warn(f"{type(task).__name__} records trajectories but no drawing is registered for it "
                  "(evojax_swarm.io.pictures.draw.register)", stacklevel=2)  # fmt: skip
    return []


# -- Khepera robots --------------------------------------------------------------------
@draw.register
def _draw_khepera(task: KheperaObstacleAvoidance, recording: dict, out_dir: Path, theta: np.ndarray) -> list[Path]:
    pos, heading = recording["position"], recording["heading"][-1]
    n = pos.shape[1]
    fig = Figure(figsize=(6.4, 6))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    render._draw_shapes(ax, task.walls, hole=False)
    colours = [f"C{i % 10}" if i < task.n_learners else render.NEUTRAL for i in range(n)]
    ax.add_collection(collections.LineCollection(np.transpose(pos, (1, 0, 2)), colors=colours, lw=0.8, alpha=0.8))
    ax.scatter(pos[0, :, 0], pos[0, :, 1], s=8, c=colours, zorder=2)
    r = diffdrive.KHEPERA_RADIUS
    for i in range(n):
        ax.add_patch(patches.Circle(pos[-1, i], r, fc=colours[i], ec="black", lw=0.4, zorder=3))
        tip = pos[-1, i] + r * np.array([np.cos(heading[i]), np.sin(heading[i])])
        ax.plot(*np.stack([pos[-1, i], tip]).T, color="black", lw=0.6, zorder=4)
    h = task.arena_size / 2 + 0.02
    ax.set_xlim(-h, h)
    ax.set_ylim(-h, h)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fit = float(recording["fitness"])
    ax.set_title(f"{task.name}: N = {n}, {task.n_steps * task.control_dt:.0f} s, fitness in this trial {fit:.3f}\n"
                 f"{_ONE_TRIAL}", fontsize=8)  # fmt: skip
    path = out_dir / f"{task.name}_best.png"
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return [path]


# -- Morphobots -------------------------------------------------------------------------
class _Frame(NamedTuple):
    """The fields of an active2d ``World`` that :func:`render.draw` reads, for one frame."""

    position: np.ndarray
    theta: np.ndarray
    fallen: np.ndarray


@draw.register
def _draw_phototaxis(task: Phototaxis, recording: dict, out_dir: Path, theta: np.ndarray) -> list[Path]:
    _, params = task.system()
    times, lit = recording["time"], recording["frame_lit_fraction"]
    final = _Frame(recording["position"][-1], recording["theta"][-1], recording["fallen"][-1])
    tail = max(1, int(round(60.0 / times[0])))  # the last minute of paths (times[0]: one frame's span)

    fig = Figure(figsize=(11, 5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 2, 1)
    render.draw(ax, final, params, trajectory=recording["position"][-tail:])
    w = theta.ravel()
    ax.set_title(f"{task.design}s, N = {task.n_agents}, t = {times[-1]:.0f} s (w, b = {w[0]:.2f}, {w[1]:.2f})")
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.plot(times / 60, lit, color=render.FRONTER if task.design == "fronter" else render.ALIGNER)
    fitness = float(recording["lit_fraction"])
    ax2.axhline(fitness, color="k", ls="--", lw=1, label=f"time average {fitness:.3f}: this trial's fitness")
    ax2.set_xlabel("t (min)")
    ax2.set_ylabel("fraction in the light F (eq. 5)")
    ax2.set_ylim(0, 1)
    ax2.grid(alpha=0.3)
    ax2.legend()
    fig.suptitle(_ONE_TRIAL, fontsize=9)
    fig.tight_layout()
    path = out_dir / "phototaxis_best.png"
    fig.savefig(path, dpi=110)
    return [path]


# -- swarm-bots (MJX) -------------------------------------------------------------------
def sbot_recordings(task: CoordinatedMotion, recording: dict, holes=None) -> list[replay.Recording]:
    """:class:`replay.Recording` of every trial of ``recording``.

    ``recording`` is :meth:`CoordinatedMotion.record` (a leading trial axis) or
    :meth:`CoordinatedMotion.record_trial` (one trial). ``holes`` as
    :func:`replay.plot_trajectories` takes them.
    """
    if np.ndim(recording["fitness"]) == 0:
        recording = {name: np.asarray(v)[None] for name, v in recording.items()}
    swarm = task.swarm
    out = []
    for i in range(len(recording["fitness"])):
        components = {k: v[i] for k, v in recording.items() if k not in _SBOT_FRAMES and k != "fitness"}
        time, qpos, mocap_pos = (recording[k][i] for k in _SBOT_FRAMES)
        out.append(replay.from_frames(
            swarm.model, time, qpos, mocap_pos, turret_body=swarm.turret_body, chassis_body=swarm.chassis_body,
            fitness=recording["fitness"][i], components=components, holes=holes,
        ))  # fmt: skip
    return out


@draw.register
def _draw_coordinated_motion(task: CoordinatedMotion, recording: dict, out_dir: Path, theta: np.ndarray) -> list[Path]:
    recordings = sbot_recordings(task, recording)
    titles = [f"trial {i + 1}" for i in range(len(recordings))]
    png = replay.plot_trajectories(recordings, out_dir / "trajectories.png", titles=titles)
    html = replay.recording_html(recordings[0], out_dir / "replay.html", title=f"{type(task).__name__}: best controller")
    return [png, html]


@draw.register
def _draw_hole_avoidance(task: HoleAvoidance, recording: dict, out_dir: Path, theta: np.ndarray) -> list[Path]:
    e1 = task.e1_steps  # frame e1 is the fresh e2 pose (the world is re-initialised)
    panels, titles, first_e2 = [], [], None
    for i, rec in enumerate(sbot_recordings(task, recording, holes=task.holes)):
        comp = rec.components
        panels += [rec.frames(0, e1, holes=()), rec.frames(e1, holes=task.holes)]
        first_e2 = panels[-1] if first_e2 is None else first_e2
        titles += [
            f"epoch {i + 1}, e1: F_e1 {comp['f_e1']:.2f}",
            f"epoch {i + 1}, e2: {'survived' if comp['survival'] else 'fell'}, zones {comp['zones']:.0f}",
        ]
    png = replay.plot_trajectories(panels, out_dir / "trajectories.png", titles=titles, ncols=2)
    html = replay.recording_html(first_e2, out_dir / "replay.html", title=f"{type(task).__name__}: best controller, e2")
    return [png, html]


# -- ants (MJX) -------------------------------------------------------------------------
@draw.register
def _draw_ants(task: AntAggregation, recording: dict, out_dir: Path, theta: np.ndarray) -> list[Path]:
    path = out_dir / "ant_tracks.png"
    plot_tracks({"best": (recording["xy"], recording["alive"])}, path)
    return [path]


def plot_tracks(runs: dict, path) -> None:
    """Top view of the ants' paths (seed 004, Fig. 5): one panel per entry of ``runs``.

    ``runs``: label -> (torso positions f32[T, n, 2], alive bool[T]), as
    :func:`~evojax_swarm.tasks.ant_aggregation.torso_tracks` returns them; a path
    ends where a fall ended the episode.
    """
    fig = Figure(figsize=(4.6 * len(runs), 4.2), dpi=110)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(runs), squeeze=False)
    colors = colormaps["tab10"].colors
    for ax, (label, (xy, alive)) in zip(axes[0], runs.items()):
        last = int(np.argmin(alive)) if not alive.all() else len(alive) - 1
        for i in range(xy.shape[1]):
            ax.plot(xy[: last + 1, i, 0], xy[: last + 1, i, 1], color=colors[i % 10], lw=1.2, label=f"ant {i}")
            ax.plot(*xy[0, i], "o", color=colors[i % 10], ms=4)
            ax.plot(*xy[last, i], "s", color=colors[i % 10], ms=4)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(f"{label}" + ("" if alive.all() else " (a fall ended it)"), fontsize=9)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
