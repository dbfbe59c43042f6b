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

Measurements (CPU only, 2 shared Xeon cores under other load, jax 0.10.2; ratios
of the old code to this one, interleaved in one process, compile apart; the
benchmark system of ``benchmarks/active2d_scaling.py``, packing 0.5, capacity 4,
dt = 0.01 s, rbg keys):

* where a step goes (8 swarms x 8192, vmapped): contact forces ~80 % (of that
  the cell build ~10 %, the rest the windowed gathers of the 3 x 12 candidate
  slots and the pair law; a variant that only gathers is no faster), random
  numbers (``normal(n, 3)`` + ``bits(n)``) ~20 %, walls and holes < 1 %; rbg and
  threefry cost the same on CPU;
* full rollout, old / new: 1 x 512: 1.03; 1 x 2048: 1.14; 1 x 8192: 1.15-1.16;
  8 x 512: 1.37-1.39; 8 x 2048: 1.05; 8 x 8192: 1.05; 16 x 8192: 1.02 (the force
  pass alone, outside a rollout: 0.96-1.01, i.e. within noise);
* tried and rejected on CPU: a per-cell dense pass (``[cap, nx, ny]`` arrays,
  static shifted slices, all 9 neighbour cells or the half shell of 5 with the
  reactions added by shifted pads: no gathers, but 144 or 80 slot pairs per cell
  against 36 per disc at 0.64 discs per cell): 6x and 4x slower (with the
  capacity axis minor: 15x, 10x); candidate index gathers ``[n, 36]`` instead of
  windowed slices: 2x slower (4x without chunks); three windows summed apart, or
  x, y, r sliced apart: 1.5x slower; chunks of 128 / 2048 discs: 1.1x / 1.5x
  slower than 512; ``k max(contact / d - 1, 0)`` without ``where``: as fast
  standalone but 2x slower inside an unbatched rollout (XLA CPU codegen). A
  Verlet skin cannot be exact here: cells are exactly the cutoff wide, so a skin
  needs larger cells (more discs per cell, a new capacity meaning).

Fixed on the way: the old pair law gave a pair at the contact distance a kick
of up to ``k (1 - R_i - R_j) d`` (0.7-1.1 N, in 3 of 8 benchmark swarms after 200
steps; the dense path had it too, so the equivalence tests could not see it): see
``forces._pair_xy``. Against a float64 reference the grid forces now agree to
2e-7 N.

On the H100 (one NVIDIA H100 80GB HBM3, jax 0.11.2, the same benchmark; before and
after are runs of different days on the same card model, not one interleaved run),
agent-steps/s before -> after these passes (unrolled, no while loop; dropped instead
of contended scatters; no ``bincount``; the ``n``-sized data scatter): 1 x 512
6.8e6 -> 9.9e6, 1 x 2048 2.5e7 -> 3.8e7, 1 x 8192 7.5e7 -> 1.4e8, 16 x 8192
4.9e8 -> 7.1e8, 64 x 8192 5.4e8 -> 8.6e8 (1.4-1.9x). Files:
``benchmarks/results/active2d_scaling_gpu_nvidia_h100_80gb_hbm3{,_after_fix}.jsonl``.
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
