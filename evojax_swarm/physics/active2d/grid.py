"""Uniform cell grid of fixed capacity for finding overlapping discs.

The region ``[origin, origin + shape * cell_size)`` is cut into square cells no
smaller than the interaction cutoff (the largest ``R_i + R_j``), so every
overlapping pair sits in the same or in adjacent cells. Each step:

1. every disc gets a cell (discs outside the region are clamped to the border
   cells; clamping never separates two neighbours, it can only crowd a cell);
2. the slots are filled without a sort: pass ``s`` scatters, into every cell, the
   largest index of the discs not yet placed (``scatter-max``), which becomes slot
   ``s``. The ``capacity`` passes are unrolled (no while loop); discs already
   placed, or out of play, scatter to an index out of range and are dropped (not
   to a spare cell, which on a GPU would take thousands of contending atomics).
   Each disc learns its slot, so the force pass scatters the ``n`` discs' data
   into the padded slot layout (unique indices) instead of gathering the whole
   table. :func:`build_cells` still returns the index table
   ``int32[nx + 2, ny + 2, capacity]``: empty slots and a ring of empty cells
   around the grid hold the sentinel ``n``, so the 3x3 block of any cell is in range;
3. in that layout the three cells ``(cx + dx, cy - 1 .. cy + 1)`` are contiguous,
   so a disc's ``9 * capacity`` candidates are three contiguous slices.

A cell holding more than ``capacity`` discs cannot be represented: the table
keeps ``capacity`` of them and ``overflow`` is set (in the force path: some disc
in play is left unplaced after the passes, the same condition as ``occupancy >
capacity`` without the ``bincount``). A dropped pair is an error, never silent:
the integrator ORs this flag into ``World.overflow`` and the caller must rebuild
with a larger capacity (:func:`required_capacity`, outside ``jit``), as jax-md
does with its neighbour lists.

Cost per step: ``capacity`` scatters of ``n`` indices, one scatter of the discs'
data, and ``9 * capacity`` pair evaluations per disc; no sort (XLA's CPU sort is
slow) and no scatter of forces.

Why this layout and not a sort, a per-cell dense pass or a Verlet skin: the
measurements and the variants tried are in ``benchmarks/results/NOTES.md``. (A
Verlet skin cannot be exact here: cells are exactly the cutoff wide, so a skin would
need larger cells, more discs per cell and a new meaning of capacity.)
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

from evojax_swarm import struct

Array = jax.Array

__all__ = [
    "CellGrid",
    "CellList",
    "build_cells",
    "block_starts",
    "gather_block",
    "candidates",
    "required_capacity",
]

@dataclasses.dataclass(frozen=True)
class CellGrid:
    """Static geometry of the grid (hashable: part of the jit cache key).

    origin: lower-left corner (m); cell_size: side of a cell (m), at least the
    cutoff; shape: (nx, ny) cells; capacity: discs one cell can hold.
    """

    origin: tuple[float, float]
    cell_size: float
    shape: tuple[int, int]
    capacity: int

    @classmethod
    def covering(cls, lower, upper, cutoff: float, capacity: int) -> "CellGrid":
        """The coarsest-valid grid (cells of side ``cutoff``) covering ``[lower, upper]``."""
        if cutoff <= 0:
            raise ValueError(f"cutoff must be positive, got {cutoff}")
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        nx = max(1, math.ceil((upper[0] - lower[0]) / cutoff))
        ny = max(1, math.ceil((upper[1] - lower[1]) / cutoff))
        return cls((float(lower[0]), float(lower[1])), float(cutoff), (nx, ny), int(capacity))

    @property
    def n_cells(self) -> int:
        return self.shape[0] * self.shape[1]


@struct.dataclass
class CellList:
    """table: int32[nx + 2, ny + 2, capacity], disc indices per cell with a ring of
    empty cells (sentinel ``n``); coords: int32[n, 2], each disc's cell (unpadded);
    occupancy: int32[], discs in the fullest cell; overflow: bool[], occupancy >
    capacity (some disc is missing from the table)."""

    table: Array
    coords: Array
    occupancy: Array
    overflow: Array


def _cell_coords(grid: CellGrid, position: Array) -> Array:
    rel = (position - jnp.asarray(grid.origin, position.dtype)) / grid.cell_size
    rel = jnp.where(jnp.isfinite(rel), rel, 0.0)  # a NaN disc must not index garbage
    hi = jnp.asarray(grid.shape, position.dtype) - 1
    return jnp.clip(jnp.floor(rel), 0, hi).astype(jnp.int32)


@struct.dataclass
class _Filling:
    """What one filling of the table gives (internal): cell: int32[n] flat cell of
    each disc (``n_cells`` out of play); coords: int32[n, 2]; slot: int32[n], the
    disc's slot in its cell (valid where placed); unplaced: bool[n], in play but
    left out (its cell is over capacity); winners: int32[capacity, n_cells], the
    disc of every slot, -1 where empty."""

    cell: Array
    coords: Array
    slot: Array
    unplaced: Array
    winners: Array


def _fill(grid: CellGrid, position: Array, in_play: Array) -> _Filling:
    n = position.shape[0]
    ny, n_cells, cap = grid.shape[1], grid.n_cells, grid.capacity
    coords = _cell_coords(grid, position)
    cell = jnp.where(in_play, coords[:, 0] * ny + coords[:, 1], n_cells)
    index = jnp.arange(n, dtype=jnp.int32)
    unplaced, slot, winners = in_play, jnp.zeros(n, jnp.int32), []
    # ``capacity`` is static and small: the passes are unrolled (no while loop).
    # Placed and out-of-play discs scatter to ``n_cells``, out of range, and are
    # dropped: no spare cell that thousands of updates would contend for.
    for s in range(cap):
        target = jnp.where(unplaced, cell, n_cells)
        winner = jnp.full((n_cells,), -1, jnp.int32).at[target].max(index, mode="drop")
        won = unplaced & (jnp.take(winner, target, mode="clip") == index)
        slot = jnp.where(won, s, slot)
        unplaced = unplaced & ~won
        winners.append(winner)
    return _Filling(cell=cell, coords=coords, slot=slot, unplaced=unplaced, winners=jnp.stack(winners))


def build_cells(grid: CellGrid, position: Array, in_play: Array) -> CellList:
    """Cell table of the discs ``position: f32[n, 2]`` marked ``in_play: bool[n]``."""
    n = position.shape[0]
    (nx, ny), n_cells, cap = grid.shape, grid.n_cells, grid.capacity
    f = _fill(grid, position, in_play)
    table = jnp.where(f.winners < 0, n, f.winners).T.reshape(nx, ny, cap)
    table = jnp.pad(table, ((1, 1), (1, 1), (0, 0)), constant_values=n)
    occupancy = jnp.max(jnp.bincount(f.cell, length=n_cells + 1)[:n_cells]).astype(jnp.int32)
    return CellList(table=table, coords=f.coords, occupancy=occupancy, overflow=occupancy > cap)


def block_starts(grid: CellGrid, coords: Array) -> Array:
    """``int32[n, 3]``: where, in the flattened table, the three contiguous runs of
    ``3 * capacity`` slots of each disc's 3x3 block begin."""
    ny2, cap = grid.shape[1] + 2, grid.capacity
    # padded coordinates of cell (cx + dx, cy - 1) are (cx + dx + 1, cy)
    dx = jnp.arange(3, dtype=jnp.int32)
    return ((coords[:, :1] + dx[None, :]) * ny2 + coords[:, 1:2]) * cap


def gather_block(grid: CellGrid, flat: Array, starts: Array) -> Array:
    """The ``9 * capacity`` entries of one disc's block from ``flat: [..., L]``
    (the table, or per-slot data laid out like it), ``starts: int32[3]``."""
    width = 3 * grid.capacity
    runs = [jax.lax.dynamic_slice_in_dim(flat, starts[i], width, axis=-1) for i in range(3)]
    return jnp.concatenate(runs, axis=-1)


def candidates(grid: CellGrid, cells: CellList) -> Array:
    """``int32[n, 9 * capacity]``: possible partners of each disc (itself and the
    sentinel ``n`` included; the caller masks them)."""
    flat = cells.table.reshape(-1)
    starts = block_starts(grid, cells.coords)
    return jax.vmap(lambda s: gather_block(grid, flat, s))(starts)


def required_capacity(grid: CellGrid, position, in_play=None) -> int:
    """Occupancy of the fullest cell (outside ``jit``): the capacity to rebuild with."""
    position = jnp.asarray(position)
    if in_play is None:
        in_play = jnp.ones(position.shape[0], bool)
    return int(build_cells(grid, position, in_play).occupancy)
