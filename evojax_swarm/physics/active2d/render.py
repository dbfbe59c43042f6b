"""Snapshots and trajectories of an active2d world as PNG (matplotlib, Agg).

Colours follow Ben Zion et al. (2023), Figs. 2-3: aligners (kappa > 0) cyan,
fronters (kappa < 0) green; neutral active discs grey, passive discs brown,
fallen discs red. The lit spot is pale yellow, walls and obstacles dark grey,
holes black.
"""

from __future__ import annotations

import numpy as np

__all__ = ["draw", "render", "disc_colours"]

ALIGNER = "#00b7c7"
FRONTER = "#2ca02c"
NEUTRAL = "#7f7f7f"
PASSIVE = "#8c564b"
FALLEN = "#d62728"
WALL = "#404040"
LIGHT = "#fff3a0"


def disc_colours(params, world=None) -> list[str]:
    """One colour per disc, from ``kappa``'s sign, activity and (if given) fallen."""
    b = params.bodies
    kappa, active = np.asarray(b.kappa), np.asarray(b.active)
    fallen = np.zeros_like(active) if world is None else np.asarray(world.fallen)
    out = []
    for k, act, gone in zip(kappa, active, fallen):
        if gone:
            out.append(FALLEN)
        elif not act:
            out.append(PASSIVE)
        else:
            out.append(ALIGNER if k > 0 else FRONTER if k < 0 else NEUTRAL)
    return out


def _draw_shapes(ax, shapes, *, hole: bool):
    from matplotlib import patches, transforms

    colour = "black" if hole else WALL
    circles = (shapes.circle_centre, shapes.circle_radius, shapes.circle_container)
    for c, r, container in zip(*map(np.asarray, circles)):
        if container:
            ax.add_patch(patches.Circle(c, r, fill=False, lw=2.5, ec=colour, hatch="//" if hole else None))
        else:
            ax.add_patch(patches.Circle(c, r, fc=colour, ec=colour, alpha=0.9 if hole else 0.6))
    boxes = (shapes.box_centre, shapes.box_half, shapes.box_angle, shapes.box_container)
    for c, h, ang, container in zip(*map(np.asarray, boxes)):
        rect = patches.Rectangle(-h, 2 * h[0], 2 * h[1])
        rect.set_transform(transforms.Affine2D().rotate(ang).translate(*c) + ax.transData)
        if container:
            rect.set(fill=False, lw=2.5, ec=colour)
        else:
            rect.set(fc=colour, ec=colour, alpha=0.9 if hole else 0.6)
        ax.add_patch(rect)


def draw(ax, world, params, *, trajectory=None, headings: bool = True, title: str | None = None):
    """Draw one unbatched world on a matplotlib ``ax``.

    trajectory: optional ``f32[T, n, 2]`` positions (e.g. ``frames.position``),
    drawn as thin lines in each disc's colour.
    """
    from matplotlib import collections, patches

    light = params.light
    for c, r in zip(np.asarray(light.centre), np.asarray(light.radius)):
        ax.add_patch(patches.Circle(c, r, fc=LIGHT, ec="#e0c000", lw=1, zorder=0))
    _draw_shapes(ax, params.walls, hole=False)
    _draw_shapes(ax, params.holes, hole=True)

    pos = np.asarray(world.position)
    rad = np.asarray(params.bodies.radius)
    colours = disc_colours(params, world)
    if trajectory is not None:
        traj = np.asarray(trajectory)
        segs = np.transpose(traj, (1, 0, 2))
        ax.add_collection(collections.LineCollection(segs, colors=colours, lw=0.6, alpha=0.6, zorder=1))
    discs = [patches.Circle(p, r) for p, r in zip(pos, rad)]
    ax.add_collection(
        collections.PatchCollection(discs, facecolors=colours, edgecolors="black", linewidths=0.3, zorder=2)
    )
    if headings:
        n = np.stack([np.cos(np.asarray(world.theta)), np.sin(np.asarray(world.theta))], -1)
        tips = pos + n * rad[:, None]
        ax.add_collection(
            collections.LineCollection(np.stack([pos, tips], 1), colors="black", lw=0.6, zorder=3)
        )

    pts = [pos - rad[:, None], pos + rad[:, None]]
    if trajectory is not None:
        pts.append(np.asarray(trajectory).reshape(-1, 2))
    try:  # the arena's bounding box, when there is one
        from .walls import bounds

        lo, hi = bounds(params.walls)
        pts.append(np.array([lo, hi]))
    except ValueError:
        pass
    allp = np.concatenate(pts)
    finite = allp[np.all(np.isfinite(allp), axis=1)]
    lo, hi = finite.min(0), finite.max(0)
    pad = 0.03 * max(hi - lo)
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title)
    return ax


def render(
    path, world, params, *, trajectory=None, headings: bool = True, title=None, size: float = 6.0, dpi: int = 150
):
    """Write a PNG of one unbatched world (and optional trajectory) to ``path``.

    Uses a bare Agg canvas, not pyplot: no global figure state, safe in threads and
    on headless machines.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size, size))
    FigureCanvasAgg(fig)
    draw(fig.add_subplot(), world, params, trajectory=trajectory, headings=headings, title=title)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    return path
