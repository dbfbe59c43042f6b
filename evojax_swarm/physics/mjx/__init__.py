"""MJX physics: s-bots, swarm-bot formations, the traction sensor, batched stepping.

    from mujoco import mjx
    from evojax_swarm.physics import mjx as sbots
    swarm = sbots.build(sbots.line(4))                 # SwarmModel: MjModel + index tables
    mx = sbots.put_model(swarm.model)                  # fast-path options, deadlock guard
    data = mjx.make_data(mx).replace(qpos=swarm.qpos_rest)
    data = sbots.substeps(mx, data, 10)                # one 100 ms control step
    traction = sbots.swarm_traction(data, swarm)       # f32[n, 2] (front, left), N

Modules: :mod:`.sbot` (one s-bot as MJCF), :mod:`.formations` (line, square, star,
object; rigid and semi-rigid links), :mod:`.sensors` (traction, eq. 2),
:mod:`.stepping` (solver options, substeps, the pure-JAX Cholesky, the guard).

The fast path
-------------
``mujoco.mjx._src.test_util.benchmark`` is fast because of the options it sets on the
model before ``put_model``: ``solver = Newton``, ``iterations = 1``,
``ls_iterations = 4``. Its ``pmap``/``vmap``/``scan`` structure is the same as a plain
``jit(scan(vmap(mjx.step)))``; what a plain loop around a stock model pays for is:

1. ``opt.iterations > 1`` (default 100): ``mjx.solve`` runs a ``lax.while_loop``.
   Vmapped, the loop runs until *every* world of the batch meets the tolerance
   (1e-8, rarely met in float32 with stick-slip friction), and on a GPU each trip
   copies the predicate to the host. With ``iterations == 1`` MJX calls the solver
   body once, no loop at all.
2. ``opt.ls_iterations`` (default 50): the line search is a ``scan`` over
   ``lax.cond``; under ``vmap`` a ``cond`` with a batched predicate becomes a
   ``select`` that evaluates both branches, so every one of the 50 steps is paid in
   full, every solver iteration.
3. Model-specific passes MJX does not skip: implicit Euler damping factors
   ``M + h D`` every step even when ``D == 0`` (C MuJoCo checks); we disable
   ``eulerdamp`` for the damping-free s-bot.
4. The Jacobian layout: on CPU the sparse layout (MJX's pure-JAX LDL of the
   tree-sparse mass matrix) needs no LAPACK call; on GPUs dense is MJX's choice.
5. Sensors where they are read: a control step of 10 physics steps runs the sensor
   stage (the force sensor's extra ``rne_postconstraint``) only in its last step
   (``substeps(..., sensors="last")``); the fitness is bit-identical.

Beyond the options, the model itself: MJX's cost grows with ``nv`` and the number
of constraint rows (dense ``efc_J``, dense Newton Hessian). A rigidly linked
swarm-bot is built as *one* rigid body carrying the turrets, each chassis hinged
below its turret (:mod:`.formations`): a line of four has 18 degrees of freedom and
only contact rows, instead of 36 and 18 extra weld rows with four free s-bots, and
it is exactly rigid where a weld is a soft constraint.

These options are chosen for speed at unchanged fidelity; the timings
(``benchmarks/mjx_swarmbot.py``) are in ``benchmarks/results/NOTES.md``.

Fidelity of the fast path: from a pose settled on the floor
(``SwarmModel.qpos_rest``), float32 MJX with these options and float64 C MuJoCo
with the same options give the same traction over 80 steps of a pull with
stick-slip (tests/test_mjx_sbot.py checks 5e-3 N). Starting at ``qpos0``, with
every wheel at contact distance exactly 0, the first impact resolves differently in
C and MJX (either precision) and the trajectories drift apart, which is why
episodes start from ``qpos_rest``.

The CPU Cholesky deadlock (jaxlib 0.10.2)
-----------------------------------------
jaxlib's batched CPU Cholesky kernel (``lapack_spotrf_ffi`` ->
``jax::ParallelBatchMap`` -> ``absl::BlockingCounter::Wait``) splits its batch over
the *same* intra-op pool it runs on and blocks its worker until the pieces finish;
XLA's thunk executor runs independent thunks concurrently, so two *independent*
factorizations in one step can occupy every worker while the pieces they wait for
never get a thread, and the process sleeps forever. On one core the kernel runs its
batch inline. An MJX step has two independent factorizations with a dense mass
matrix and either an implicit integrator (``M - h D`` beside the Newton Hessian) or
Euler with implicit damping (``M + h D`` beside it); with eulerdamp off they are
chained, and the sparse mass matrix (pure-JAX LDL) leaves only the Hessian. Which
configurations hung, in how many runs, is in ``benchmarks/results/NOTES.md``.

The cure, by construction: on the CPU backend :func:`substeps` traces MJX with a
pure-JAX Cholesky (:func:`~.stepping.jax_cholesky`: ``cho_factor``/``cho_solve``
swapped for column-by-column ``fori_loop`` versions *during the trace only*), so
the compiled step contains no LAPACK custom call at all and cannot deadlock in any
configuration, also with several CPU devices sharing one pool. The fast path adds
a second guarantee: sparse mass matrix and no implicit damping leave at most one
factorization (the Newton Hessian), on the critical path.
:func:`check_no_concurrent_cholesky` refuses the hanging configurations when the
LAPACK path is asked for explicitly (``cholesky="lapack"``); the dense LAPACK layout
is safe only while its factorizations stay chained.
"""

import contextlib
import io
import os
import re
import sys

# mujoco-mjx's import prints two lines when the optional NVIDIA Warp backend is absent
# ("Failed to import warp: ...", "Failed to import mujoco_warp: ..."); we never use that
# backend. Those two lines, and only those, are dropped; anything else it prints passes.
_WARP_LINE = re.compile(r"^Failed to import (warp|mujoco_warp): .*\n?", re.MULTILINE)
if "mujoco.mjx" not in sys.modules:
    _printed = io.StringIO()
    with contextlib.redirect_stdout(_printed):
        import mujoco.mjx  # noqa: F401
    sys.stdout.write(_WARP_LINE.sub("", _printed.getvalue()))

import mujoco  # noqa: E402

_mujoco_log: list = [None]  # the file C MuJoCo's warnings go to; None: nowhere


def _mujoco_warning(message: str) -> None:
    # C MuJoCo's default appends warnings (e.g. "Nan, Inf or huge value in QACC") to
    # MUJOCO_LOG.TXT in the working directory; here they go to the run directory's log.
    path = _mujoco_log[0]
    if path is not None:
        with open(path, "a") as f:
            f.write(message.rstrip() + "\n")


def set_mujoco_log(path: str | os.PathLike | None) -> None:
    """Send C MuJoCo's warnings to ``path`` (appended), or nowhere with ``None`` (the default)."""
    _mujoco_log[0] = None if path is None else os.fspath(path)


mujoco.set_mju_user_warning(_mujoco_warning)

from evojax_swarm.physics.mjx.formations import (  # noqa: E402
    FORMATIONS,
    Formation,
    SwarmModel,
    around_object,
    build,
    line,
    make_formation,
    square,
    star,
    swarm_mjcf,
)
from evojax_swarm.physics.mjx.sbot import SBotGeometry  # noqa: E402
from evojax_swarm.physics.mjx.sensors import encode_traction, swarm_traction  # noqa: E402
from evojax_swarm.physics.mjx.stepping import (  # noqa: E402
    FAST,
    SolverOptions,
    check_no_concurrent_cholesky,
    configure,
    jax_cholesky,
    put_model,
    substeps,
    without_sensors,
)

__all__ = [
    "set_mujoco_log",
    "FORMATIONS",
    "Formation",
    "SwarmModel",
    "SBotGeometry",
    "SolverOptions",
    "FAST",
    "around_object",
    "build",
    "line",
    "make_formation",
    "square",
    "star",
    "swarm_mjcf",
    "encode_traction",
    "swarm_traction",
    "check_no_concurrent_cholesky",
    "configure",
    "jax_cholesky",
    "put_model",
    "substeps",
    "without_sensors",
]
