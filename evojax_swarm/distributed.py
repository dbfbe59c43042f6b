"""Several processes, one run: JAX's multi-controller runtime (``jax.distributed``).

Every process runs the same program on its own devices; :func:`initialize` joins them,
after which ``jax.devices()`` lists all processes' devices and the :class:`Trainer`'s
mesh is one global mesh over them: the teams are sharded across processes, the fitness
is gathered (an all-gather over the processes, inside the compiled generation) before
``tell``, and the optimizer state is replicated, so every process holds the whole state
and can save or resume it. Only process 0 writes files (:func:`is_main`).

Start-up: explicit ``coordinator`` (``host:port`` of process 0), ``num_processes`` and
``process_id``, or the environment: ``EVOJAX_SWARM_COORDINATOR``,
``EVOJAX_SWARM_NUM_PROCESSES``, ``EVOJAX_SWARM_PROCESS_ID``, else JAX's own cluster
detection (SLURM, Open MPI, Kubernetes, Cloud TPU) when ``auto`` is set or
``EVOJAX_SWARM_DISTRIBUTED=auto``. On the CPU the
cross-process collectives are gloo's.
"""

from __future__ import annotations

import os

import jax

__all__ = ["initialize", "is_main", "process_count", "process_index"]

ENV = ("EVOJAX_SWARM_COORDINATOR", "EVOJAX_SWARM_NUM_PROCESSES", "EVOJAX_SWARM_PROCESS_ID")


def initialize(
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    *,
    auto: bool = False,
    timeout_s: int = 300,
    heartbeat_s: int | None = None,
) -> bool:
    """Join the other processes of the run; True if this is a multi-process run.

    Must come before any other use of JAX (before the backend starts). Without any
    of the three values, from the flags or the environment, and without ``auto``,
    nothing happens (one process). ``timeout_s`` bounds the wait for the others at
    start-up; ``heartbeat_s`` (default ``EVOJAX_SWARM_HEARTBEAT_S`` or 100) how long a dead
    process goes unnoticed (then the others stop with an error instead of hanging in a
    collective).
    """
    auto = auto or os.environ.get("EVOJAX_SWARM_DISTRIBUTED", "").lower() == "auto"
    coordinator = coordinator or os.environ.get(ENV[0]) or None
    if num_processes is None and os.environ.get(ENV[1]):
        num_processes = int(os.environ[ENV[1]])
    if process_id is None and os.environ.get(ENV[2]):
        process_id = int(os.environ[ENV[2]])
    given = [v is not None for v in (coordinator, num_processes, process_id)]
    if not any(given) and not auto:
        return False
    if any(given) and not all(given) and not auto:
        raise ValueError("a multi-process run needs all of --coordinator, --num-processes and --process-id "
                         f"(or {', '.join(ENV)}), or JAX's cluster detection")  # fmt: skip
    if heartbeat_s is None:
        heartbeat_s = int(os.environ.get("EVOJAX_SWARM_HEARTBEAT_S", 100))
    if num_processes == 1:
        return False
    # gloo carries the CPU backend's collectives across processes (a no-op for GPUs)
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(
        coordinator_address=coordinator,
        num_processes=num_processes,
        process_id=process_id,
        initialization_timeout=timeout_s,
        heartbeat_timeout_seconds=heartbeat_s,
    )
    return jax.process_count() > 1


def process_count() -> int:
    return jax.process_count()


def process_index() -> int:
    return jax.process_index()


def is_main() -> bool:
    """The process that writes the run directory, checkpoints and pictures (process 0)."""
    return jax.process_index() == 0
