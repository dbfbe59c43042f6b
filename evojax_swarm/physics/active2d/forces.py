"""Soft-disc repulsion between overlapping discs.

Ben Zion et al. (2023) simulate "Brownian dynamics of active soft discs"
(Materials and Methods); the force ``F`` of eq. 1 on disc ``i`` is the sum of
harmonic contact forces::

    F_ij = k_rep * (R_i + R_j - d_ij) * (r_i - r_j) / d_ij     when d_ij < R_i + R_j

(``k (2R - d)`` for equal discs). The law is written for one pair
(:func:`pair_force`) and lifted with ``vmap``; two paths find the pairs:

* :func:`grid_contact_forces`: the fixed-capacity cell grid of :mod:`.grid`,
  ``O(n * 9 * capacity)``, returning the grid's ``overflow`` flag;
* :func:`dense_contact_forces`: all ``n^2`` pairs, for tests and small swarms.

Discs not ``in_play`` (fallen into a hole) neither push nor are pushed. Two
discs at exactly the same point have no separation direction and exert nothing.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .grid import CellGrid, _fill, block_starts, build_cells, candidates, gather_block

Array = jax.Array

__all__ = [
    "pair_force",
    "grid_contact_forces",
    "dense_contact_forces",
    "grid_contacts",
    "dense_contacts",
]

# Where empty slots of the cell table live: far from everything, of zero size.
_FAR = 1e6


def _pair_xy(sep_x, sep_y, contact, k_rep):
    """Force of one pair from its separation ``r_i - r_j`` and contact distance
    ``R_i + R_j``, componentwise (no length-2 reductions: XLA's CPU code for those
    is slow).

    ``k (R_i + R_j - d) / d`` with one rsqrt. The ``d2 > 0`` guard of the rsqrt
    must not be the ``touching`` test: XLA may compute ``d2`` with an FMA in one
    fusion and without in another, and when the two tests disagree for a pair at
    the contact distance, a guarded ``d2 = 1`` would make the force jump to
    ``k (contact - 1) sep`` (about 1 N on equal Morphobots). Here a disagreement
    only decides between 0 and a force of ~1 ulp. The final ``where`` keeps NaN
    discs from leaking.
    """
    d2 = sep_x * sep_x + sep_y * sep_y
    touching = (d2 < contact * contact) & (d2 > 0)
    c = k_rep * (contact * jax.lax.rsqrt(jnp.where(d2 > 0, d2, 1.0)) - 1.0)
    return jnp.where(touching, c * sep_x, 0.0), jnp.where(touching, c * sep_y, 0.0)


def pair_force(x_i: Array, x_j: Array, r_i: Array, r_j: Array, k_rep: Array) -> Array:
    """Force ``f32[2]`` of disc j on disc i (zero unless they overlap)."""
    sep = x_i - x_j
    return jnp.stack(_pair_xy(sep[0], sep[1], r_i + r_j, k_rep))


def _overlaps(x_i, x_j, r_i, r_j):
    sep = x_i - x_j
    return jnp.sum(sep * sep) < (r_i + r_j) ** 2


def _cutoff_exceeded(grid: CellGrid, radius: Array, in_play: Array) -> Array:
    # The grid only sees pairs in adjacent cells: a cell must span the largest R_i + R_j.
    return 2.0 * jnp.max(jnp.where(in_play, radius, 0.0), initial=0.0) > grid.cell_size


def _default_batch(n: int) -> int:
    # On CPU, chunks of discs keep the [chunk, 9 * capacity] temporaries in cache
    # (timing: benchmarks/results/NOTES.md); accelerators take all discs at once.
    return min(n, 512) if jax.default_backend() == "cpu" else n


def grid_contacts(grid: CellGrid, position: Array, radius: Array, in_play: Array):
    """Candidates ``int32[n, m]`` and which of them overlap ``bool[n, m]`` (grid path),
    plus ``overflow: bool[]`` (a cell over capacity, or discs larger than a cell)."""
    n = position.shape[0]
    cells = build_cells(grid, position, in_play)
    cand = candidates(grid, cells)
    pos = jnp.concatenate([position, jnp.zeros((1, 2), position.dtype)], axis=0)
    rad = jnp.concatenate([radius, jnp.zeros((1,), radius.dtype)], axis=0)
    me = jnp.arange(n, dtype=jnp.int32)[:, None]
    valid = (cand != me) & (cand < n) & in_play[:, None]
    touch = jax.vmap(jax.vmap(_overlaps, (None, 0, None, 0)))(position, pos[cand], radius, rad[cand])
    overflow = cells.overflow | _cutoff_exceeded(grid, radius, in_play)
    return cand, valid & touch, overflow


def dense_contacts(position: Array, radius: Array, in_play: Array) -> Array:
    """``bool[n, n]``: discs i and j overlap (all pairs; i != j, both in play)."""
    n = position.shape[0]
    touch = jax.vmap(jax.vmap(_overlaps, (None, 0, None, 0)), (0, None, 0, None))(
        position, position, radius, radius
    )
    both = in_play[:, None] & in_play[None, :]
    return touch & both & ~jnp.eye(n, dtype=bool)


def _force_on_one(x_i, r_i, x_j, y_j, r_j, k_rep):
    """Sum of the pair forces on one disc from candidates ``x_j, y_j, r_j: f32[m]``."""
    fx, fy = jax.vmap(_pair_xy, (0, 0, 0, None))(x_i[0] - x_j, x_i[1] - y_j, r_i + r_j, k_rep)
    return jnp.stack([jnp.sum(fx), jnp.sum(fy)])


# How grid_contact_forces evaluates the candidates when not told (read at trace time):
# "windowed" gathers each disc's 3 runs of 3 * capacity slots as a [n, 9 * capacity]
# block and reduces it; "fused" adds the 9 * capacity candidates one by one, so the pass
# is one elementwise fusion that never materialises the block (XLA's bytes accessed per
# disc ~3.5x lower at capacity 3; on a 2-core CPU 2x slower: scalar gathers).
DEFAULT_FORCE_PASS = "windowed"


def grid_contact_forces(
    grid: CellGrid,
    position: Array,
    radius: Array,
    in_play: Array,
    k_rep: Array,
    *,
    batch_size: int | None = None,
    force_pass: str | None = None,
) -> tuple[Array, Array]:
    """Contact forces ``f32[n, 2]`` through the cell grid, and ``overflow: bool[]``.

    ``overflow`` is True when some pair may have been missed: a cell held more than
    ``grid.capacity`` discs, or a disc in play is larger than half a cell.
    ``batch_size`` discs are handled at a time (default: 512 on CPU, all elsewhere;
    windowed pass only). ``force_pass``: ``"windowed"`` or ``"fused"`` (default
    :data:`DEFAULT_FORCE_PASS`); the two differ only in the order of the sums.
    A disc's own slot is skipped because its separation is exactly zero.
    """
    force_pass = DEFAULT_FORCE_PASS if force_pass is None else force_pass
    if force_pass not in ("windowed", "fused"):
        raise ValueError(f"force_pass must be 'windowed' or 'fused', got {force_pass!r}")
    n = position.shape[0]
    (nx, ny), cap = grid.shape, grid.capacity
    f = _fill(grid, position, in_play)
    # per-slot data in the padded table's layout, structure of arrays: x, y, radius;
    # each placed disc is scattered to its own slot (unique), the rest is dropped
    flat = ((f.coords[:, 0] + 1) * (ny + 2) + f.coords[:, 1] + 1) * cap + f.slot
    flat = jnp.where(in_play & ~f.unplaced, flat, (nx + 2) * (ny + 2) * cap)
    empty = jnp.array([[_FAR], [_FAR], [0.0]], position.dtype)
    slots = jnp.broadcast_to(empty, (3, (nx + 2) * (ny + 2) * cap))
    slots = slots.at[:, flat].set(jnp.concatenate([position.T, radius[None, :]]), mode="drop",
                                  unique_indices=True)
    starts = block_starts(grid, f.coords)
    if force_pass == "fused":
        force = _fused_sum(slots, starts, position, radius, k_rep, 3 * cap)
        force = jnp.where(in_play[:, None], force, 0.0)
        return force, jnp.any(f.unplaced) | _cutoff_exceeded(grid, radius, in_play)

    def one(args):
        x_i, r_i, start = args
        x_j, y_j, r_j = gather_block(grid, slots, start)
        return _force_on_one(x_i, r_i, x_j, y_j, r_j, k_rep)

    batch = _default_batch(n) if batch_size is None else batch_size
    force = jax.lax.map(one, (position, radius, starts), batch_size=batch)
    force = jnp.where(in_play[:, None], force, 0.0)
    return force, jnp.any(f.unplaced) | _cutoff_exceeded(grid, radius, in_play)


def _fused_sum(slots, starts, position, radius, k_rep, width):
    """The windowed pass's sum, one candidate at a time: ``3 * width`` gathers of ``[n]``
    from ``slots: f32[3, L]`` feeding one running sum (no ``[n, 3 * width]`` block)."""
    x_i, y_i = position[:, 0], position[:, 1]
    fx, fy = jnp.zeros_like(x_i), jnp.zeros_like(y_i)
    for run in range(3):
        for offset in range(width):
            at = starts[:, run] + offset
            x_j, y_j, r_j = (slots[c].at[at].get(mode="promise_in_bounds") for c in range(3))
            ax, ay = _pair_xy(x_i - x_j, y_i - y_j, radius + r_j, k_rep)
            fx, fy = fx + ax, fy + ay
    return jnp.stack([fx, fy], axis=1)


def dense_contact_forces(position: Array, radius: Array, in_play: Array, k_rep: Array) -> Array:
    """Contact forces ``f32[n, 2]`` from all ``n^2`` pairs (exact; for tests)."""
    # out-of-play discs are moved far away and shrunk, so they touch nothing
    x = jnp.where(in_play[:, None], position, _FAR)
    r = jnp.where(in_play, radius, 0.0)
    force = jax.vmap(_force_on_one, (0, 0, None, None, None, None))(x, r, x[:, 0], x[:, 1], r, k_rep)
    return jnp.where(in_play[:, None], force, 0.0)
