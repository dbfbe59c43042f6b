"""Batched MJX stepping on the fast path, without LAPACK on CPU.

See the package docstring (:mod:`evojax_swarm.physics.mjx`) for the reasons behind
every choice made here (the timings are in ``benchmarks/results/NOTES.md``). In short:

- **Solver options decide the speed.** :func:`configure` applies what
  ``mujoco.mjx._src.test_util.benchmark`` applies: Newton, ``iterations = 1`` (the
  solver body is called once, no vmapped ``while_loop``), ``ls_iterations = 4``
  (a vmapped line search pays every step); ``eulerdamp`` off for damping-free
  models (MJX would factor ``M + h D`` every step even with ``D == 0``); the sparse
  mass matrix on CPU, dense on accelerators.
- **No LAPACK on CPU.** :func:`substeps` traces MJX inside :func:`jax_cholesky`,
  which swaps ``jax.scipy.linalg.cho_factor``/``cho_solve`` for pure-JAX versions
  during the trace: the compiled step has no LAPACK custom call, so jaxlib 0.10.2's
  blocking batched Cholesky kernels (which deadlock two-core runs) never run.
  :func:`check_no_concurrent_cholesky` refuses the deadlocking configurations when
  LAPACK is asked for explicitly.
- Physics substeps are a ``lax.scan`` of ``mjx.step`` inside one control step, the
  sensor stage only in the last one; the model is closed over (constants), the
  data is the scan carry (updated in place inside the one compiled function).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import os
import threading

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

__all__ = [
    "carry_state",
    "SolverOptions",
    "FAST",
    "configure",
    "put_model",
    "substeps",
    "without_sensors",
    "check_no_concurrent_cholesky",
    "cpu_threads",
    "cho_factor",
    "cho_solve",
    "jax_cholesky",
]

_SOLVERS = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG}
_JACOBIANS = {
    "dense": mujoco.mjtJacobian.mjJAC_DENSE,
    "sparse": mujoco.mjtJacobian.mjJAC_SPARSE,
}


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """Constraint-solver options applied to a model before ``mjx.put_model``.

    ``jacobian="auto"`` is sparse on the CPU backend and dense elsewhere.
    ``cholesky="auto"`` factors in pure JAX on the CPU backend (no LAPACK call, so no
    deadlock; see :func:`jax_cholesky`) and with the backend's library elsewhere.
    """

    solver: str = "newton"
    iterations: int = 1
    ls_iterations: int = 4
    jacobian: str = "auto"
    cholesky: str = "auto"

    def __post_init__(self):
        if self.solver not in _SOLVERS:
            raise ValueError(f"solver must be one of {tuple(_SOLVERS)}, got {self.solver!r}")
        if self.jacobian not in ("auto",) + tuple(_JACOBIANS):
            raise ValueError(f"jacobian must be auto, dense or sparse, got {self.jacobian!r}")
        if self.iterations < 1 or self.ls_iterations < 1:
            raise ValueError("iterations and ls_iterations must be >= 1")
        if self.cholesky not in ("auto", "jax", "lapack"):
            raise ValueError(f"cholesky must be auto, jax or lapack, got {self.cholesky!r}")

    def resolved_cholesky(self, backend: str | None = None) -> str:
        if self.cholesky != "auto":
            return self.cholesky
        backend = jax.default_backend() if backend is None else backend
        return "jax" if backend == "cpu" else "lapack"

    def resolved_jacobian(self, backend: str | None = None) -> str:
        if self.jacobian != "auto":
            return self.jacobian
        backend = jax.default_backend() if backend is None else backend
        return "sparse" if backend == "cpu" else "dense"


#: the options of MJX's own benchmark (Newton, 1 iteration, 4 line-search steps)
FAST = SolverOptions()


def configure(model: mujoco.MjModel, options: SolverOptions = FAST, backend: str | None = None) -> mujoco.MjModel:
    """A copy of ``model`` with the solver options set and needless passes disabled."""
    m = copy.deepcopy(model)
    m.opt.solver = _SOLVERS[options.solver]
    m.opt.iterations = options.iterations
    m.opt.ls_iterations = options.ls_iterations
    m.opt.jacobian = _JACOBIANS[options.resolved_jacobian(backend)]
    if not np.any(m.dof_damping):
        # MJX factors M + h*D every Euler step unless told not to, even with D == 0.
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    return m


def cpu_threads() -> int:
    """Threads of XLA's CPU intra-op pool: the cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def check_no_concurrent_cholesky(model: mujoco.MjModel, backend: str | None = None) -> None:
    """Raise if one MJX step could run two independent batched LAPACK Cholesky calls on CPU.

    jaxlib 0.10.2's CPU ``potrf`` splits the batch over XLA's intra-op pool and
    *blocks* a pool worker until its pieces finish; when the thunk executor runs two
    such factorizations at once, every worker waits and the process hangs. A step
    has at most one dense factorization on its critical path when the mass matrix
    is sparse (pure-JAX LDL) or when neither the implicit integrators nor implicit
    Euler damping add a second, independent one.
    """
    backend = jax.default_backend() if backend is None else backend
    if backend != "cpu" or cpu_threads() < 2:
        return
    dense = model.opt.jacobian == mujoco.mjtJacobian.mjJAC_DENSE or (
        model.opt.jacobian == mujoco.mjtJacobian.mjJAC_AUTO and model.nv < 60
    )
    if not dense:
        return
    implicit = model.opt.integrator in (mujoco.mjtIntegrator.mjINT_IMPLICIT, mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
    eulerdamp = model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER and not (
        model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    )
    if implicit or eulerdamp:
        raise RuntimeError(
            "this MJX configuration runs two independent batched Cholesky factorizations per "
            "step, which deadlock jaxlib's CPU LAPACK kernels on more than one core; use "
            "jacobian='sparse', or the Euler integrator with eulerdamp disabled "
            "(evojax_swarm.physics.mjx.configure does both)"
        )


def put_model(model: mujoco.MjModel, options: SolverOptions = FAST, backend: str | None = None) -> mjx.Model:
    """``configure`` + the deadlock check + ``mjx.put_model``.

    Step the result with :func:`substeps` and the same ``options``: with the pure-JAX
    Cholesky (the CPU default) no configuration can deadlock; with LAPACK the ones
    that can are refused here.
    """
    m = configure(model, options, backend)
    if options.resolved_cholesky(backend) == "lapack":
        check_no_concurrent_cholesky(m, backend)
    return mjx.put_model(m)


# -- a Cholesky factorization without LAPACK --------------------------------------


def _cholesky_upper(a: jax.Array) -> jax.Array:
    """U with U^T U = a (one SPD matrix f[n, n]); column by column, O(n^3) in n matvecs."""
    n = a.shape[-1]
    rows = jnp.arange(n)

    def column(j, lower):
        v = a[:, j] - lower @ lower[j]  # lower[j, k] is 0 for k >= j
        d = jnp.sqrt(v[j])  # NaN for a matrix that is not SPD, as LAPACK's path gives
        col = jnp.where(rows > j, v / d, jnp.where(rows == j, d, 0.0))
        return lower.at[:, j].set(col)

    lower = jax.lax.fori_loop(0, n, column, jnp.zeros_like(a))
    return lower.T


def _solve_upper(u: jax.Array, b: jax.Array, transpose: bool) -> jax.Array:
    """Solve U x = b (or U^T x = b) for triangular U f[n, n], b f[n] or f[n, k]."""
    n = u.shape[-1]
    vector = b.ndim == 1
    b = b[:, None] if vector else b
    t = u.T if transpose else u  # lower triangular when transposed

    def forward(i, x):  # t lower: x[i] = (b[i] - t[i] . x) / t[i, i], x[k >= i] still 0
        return x.at[i].set((b[i] - t[i] @ x) / t[i, i])

    def backward(k, x):  # t upper, from the last row up
        i = n - 1 - k
        return x.at[i].set((b[i] - t[i] @ x) / t[i, i])

    x = jax.lax.fori_loop(0, n, forward if transpose else backward, jnp.zeros_like(b))
    return x[:, 0] if vector else x


def cho_factor(a, lower=False, overwrite_a=False, check_finite=True):
    """Drop-in for ``jax.scipy.linalg.cho_factor`` in pure JAX: returns ``(U, False)``."""
    del lower, overwrite_a, check_finite
    a = jnp.asarray(a)
    fn = _cholesky_upper
    for _ in range(a.ndim - 2):
        fn = jax.vmap(fn)
    return fn(a), False


def cho_solve(c_and_lower, b, overwrite_b=False, check_finite=True):
    """Drop-in for ``jax.scipy.linalg.cho_solve`` in pure JAX (either triangle)."""
    del overwrite_b, check_finite
    c, lower = c_and_lower
    c = jnp.asarray(c)
    u = jnp.swapaxes(jnp.tril(c), -1, -2) if lower else jnp.triu(c)

    def solve(u, b):
        return _solve_upper(u, _solve_upper(u, b, transpose=True), transpose=False)

    fn = solve
    for _ in range(c.ndim - 2):
        fn = jax.vmap(fn)
    return fn(u, jnp.asarray(b))


_PATCH_LOCK = threading.RLock()


@contextlib.contextmanager
def jax_cholesky(enabled: bool = True):
    """While MJX is *traced* inside this block, its Cholesky calls are pure JAX.

    MJX factors with ``jax.scipy.linalg.cho_factor``/``cho_solve`` (the dense mass
    matrix, the Newton Hessian, implicit integration). On the CPU backend these lower
    to jaxlib's LAPACK kernels, which block XLA's intra-op workers and can deadlock
    (package docstring). Swapping in :func:`cho_factor`/:func:`cho_solve` for the
    duration of the trace removes every LAPACK call from the compiled step; nothing
    outside the block is affected. Tracing is what matters: the patch can be lifted
    before the function is compiled or run.
    """
    if not enabled:
        yield
        return
    import jax.scipy.linalg as jsl

    with _PATCH_LOCK:
        saved = jsl.cho_factor, jsl.cho_solve
        jsl.cho_factor, jsl.cho_solve = cho_factor, cho_solve
        try:
            yield
        finally:
            jsl.cho_factor, jsl.cho_solve = saved


def without_sensors(mx: mjx.Model) -> mjx.Model:
    """``mx`` with the sensor stage disabled (``sensordata`` then keeps its last values)."""
    return mx.replace(opt=mx.opt.replace(disableflags=mx.opt.disableflags | mjx.DisableBit.SENSOR))


def carry_state(src: mjx.Data, dst: mjx.Data) -> mjx.Data:
    """``dst`` with every array of ``src`` that has its shape and dtype: the state of
    ``src`` (qpos, qvel, act, ctrl, warm start, time, applied forces) and its body poses
    and sensors, moved into the ``mjx.Data`` of another model of the same bodies and
    joints (a model with other static geoms: another terrain). What differs in shape
    (contacts, constraint rows, geom poses) stays as ``dst`` has it: ``mjx.step``
    computes all of it anew from the state.
    """
    same = {}
    for field in dataclasses.fields(src):
        a, b = getattr(src, field.name), getattr(dst, field.name)
        if isinstance(a, jax.Array) and (a.shape, a.dtype) == (b.shape, b.dtype):
            same[field.name] = a
    return dst.replace(**same)


def substeps(
    mx: mjx.Model, data: mjx.Data, n: int, options: SolverOptions = FAST, sensors: str = "last"
) -> mjx.Data:
    """``n`` physics steps under one ``lax.scan`` (one world; ``vmap`` for batches).

    ``sensors="last"`` runs the sensor stage only in the last step, which is all a
    control step reads (the force sensor costs an extra ``rne_postconstraint``
    pass, 15-20% of a step on CPU); ``"every"`` runs it in each step.
    ``options`` only decides the Cholesky implementation here (the solver options
    were fixed in the model by :func:`put_model`).
    """
    if sensors not in ("last", "every"):
        raise ValueError(f"sensors must be 'last' or 'every', got {sensors!r}")
    with jax_cholesky(options.resolved_cholesky() == "jax"):
        if n == 1:
            return mjx.step(mx, data)
        if sensors == "every":
            return jax.lax.scan(lambda d, _: (mjx.step(mx, d), None), data, None, length=n)[0]
        quiet = without_sensors(mx)
        data = jax.lax.scan(lambda d, _: (mjx.step(quiet, d), None), data, None, length=n - 1)[0]
        return mjx.step(mx, data)
