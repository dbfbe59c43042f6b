"""Several processes, one run (jax.distributed over localhost, gloo CPU collectives).

Two processes of 2 forced host devices each make one global mesh of 4 devices; the
population of 21 teams is padded to 24 and sharded across both processes. The same
``evojax-swarm run`` in one process (4 forced devices) is the reference.
Every process is bounded by a timeout: a hang fails the test instead of blocking it.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.xdist_group("distributed")  # the module fixture runs once

SCENARIO = "noisy_rosenbrock_pso"
SETS = ["strategy.pop_size=21", "chunk=2", "checkpoint_every=2"]
TIMEOUT_S = 240


def _port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _env(devices: int) -> dict:
    return dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}", JAX_PLATFORMS="cpu",
                EVOJAX_SWARM_CACHE="0", EVOJAX_SWARM_HEARTBEAT_S="10")  # fmt: skip


def _cli(args: list[str]) -> list[str]:
    return [sys.executable, "-m", "evojax_swarm.cli", "run", *args, "--quiet"]


def _one(args, devices=4):
    proc = subprocess.run(_cli(args), capture_output=True, text=True, env=_env(devices), timeout=TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr[-3000:]


def _many(args_of, n=2, devices=2):
    """``n`` processes of one run; ``args_of(i)`` are process i's arguments. Returns their results."""
    port = _port()
    procs = [subprocess.Popen(_cli(args_of(i) + ["--coordinator", f"localhost:{port}", "--num-processes", str(n),
                                                 "--process-id", str(i)]),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(devices))
             for i in range(n)]  # fmt: skip
    try:
        outs = [p.communicate(timeout=TIMEOUT_S) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    return [(p.returncode, err) for p, (_, err) in zip(procs, outs)]


def _metrics(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def _close(a: list[dict], b: list[dict], rtol=1e-5):
    assert [sorted(r) for r in a] == [sorted(r) for r in b]
    for ra, rb in zip(a, b):
        for k in ra:
            if isinstance(ra[k], (int, float)):
                assert abs(ra[k] - rb[k]) <= rtol * (1.0 + abs(rb[k])), (k, ra[k], rb[k])
        assert ra["evaluations"] == rb["evaluations"] and ra["episodes"] == rb["episodes"]


def _checkpoint(path: Path) -> dict:
    with np.load(path) as f:
        return {k: f[k] for k in f.files if k != "__header__"}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("distributed")
    t0 = time.perf_counter()
    _one([SCENARIO, "--set", "generations=6", *sum([["--set", s] for s in SETS], []), "--out", str(tmp / "one")])
    one_wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    first = _many(lambda i: [SCENARIO, "--set", "generations=4", *sum([["--set", s] for s in SETS], []),
                             "--out", str(tmp / ("two" if i == 0 else "two_p1"))])  # fmt: skip
    two_wall = time.perf_counter() - t0
    resumed = _many(lambda i: ["--resume", str(tmp / "two"), "--set", "generations=6"])
    return dict(tmp=tmp, first=first, resumed=resumed, one_wall=one_wall, two_wall=two_wall)


# The multi-process runs start 2-4 JAX processes each (45-70 s of CPU): CI runs them after the
# fast suite (-m "slow and extended", .ci/run); the flag errors stay in the fast suite.
@pytest.mark.slow
@pytest.mark.extended
def test_two_processes_match_one(runs):
    tmp = runs["tmp"]
    assert all(rc == 0 for rc, _ in runs["first"]), [err[-2000:] for _, err in runs["first"]]
    assert all(rc == 0 for rc, _ in runs["resumed"]), [err[-2000:] for _, err in runs["resumed"]]
    print(f"one process: {runs['one_wall']:.1f} s; two processes, 4 generations: {runs['two_wall']:.1f} s")
    # one global mesh of 4 devices, 2 in each process: the 21 teams are padded to 24
    assert all("21 teams do not divide over 4 devices: padding to 24" in err for _, err in runs["first"])
    # only process 0 writes: process 1's --out is never made
    assert not (tmp / "two_p1").exists()
    one, two = _metrics(tmp / "one"), _metrics(tmp / "two")
    assert [r["generation"] for r in two] == list(range(1, 7))  # 4, then resumed by both processes to 6
    _close(two, one)
    for gen in (4, 6):
        a, b = _checkpoint(tmp / "two" / "checkpoints" / f"gen_{gen:06d}.npz"), \
            _checkpoint(tmp / "one" / "checkpoints" / f"gen_{gen:06d}.npz")  # fmt: skip
        assert sorted(a) == sorted(b)
        for k in a:
            np.testing.assert_allclose(a[k], b[k], rtol=1e-5, atol=1e-5, err_msg=k)
    assert json.loads((tmp / "two" / "summary.json").read_text())["generations"] == 6


@pytest.mark.slow
@pytest.mark.extended
def test_four_processes_match_one(runs):
    # 4 processes of one device each: the same global mesh of 4, one device per process
    tmp = runs["tmp"]
    t0 = time.perf_counter()
    four = _many(lambda i: [SCENARIO, "--set", "generations=4", *sum([["--set", s] for s in SETS], []),
                            "--out", str(tmp / ("four" if i == 0 else f"four_p{i}"))], n=4, devices=1)  # fmt: skip
    wall = time.perf_counter() - t0
    assert all(rc == 0 for rc, _ in four), [err[-2000:] for _, err in four]
    print(f"four processes, 4 generations: {wall:.1f} s")
    assert not any((tmp / f"four_p{i}").exists() for i in (1, 2, 3))
    _close(_metrics(tmp / "four"), _metrics(tmp / "one")[:4])
    a, b = _checkpoint(tmp / "four" / "checkpoints" / "gen_000004.npz"), \
        _checkpoint(tmp / "one" / "checkpoints" / "gen_000004.npz")  # fmt: skip
    for k in a:
        np.testing.assert_allclose(a[k], b[k], rtol=1e-5, atol=1e-5, err_msg=k)


@pytest.mark.slow
@pytest.mark.extended
def test_a_killed_process_stops_the_others(tmp_path):
    port = _port()
    args = [SCENARIO, "--set", "generations=100000", "--set", "chunk=1", "--set", "checkpoint_every=100000"]
    procs = [subprocess.Popen(_cli(args + ["--out", str(tmp_path / f"p{i}"), "--coordinator", f"localhost:{port}",
                                           "--num-processes", "2", "--process-id", str(i)]),
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=_env(2))
             for i in range(2)]  # fmt: skip
    try:
        deadline = time.time() + TIMEOUT_S
        while not (tmp_path / "p0" / "metrics.jsonl").exists():  # running: generations are being written
            assert time.time() < deadline and procs[0].poll() is None
            time.sleep(0.5)
        procs[1].send_signal(signal.SIGKILL)
        t0 = time.perf_counter()
        _, err = procs[0].communicate(timeout=120)  # an error, not a hang
        waited = time.perf_counter() - t0
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    assert procs[0].returncode != 0, err[-2000:]
    # JAX's coordination service notices the missing heartbeats and ends the process with its reason
    assert "heartbeat timeout" in err or "another task died" in err, err[-3000:]
    print(f"process 0 stopped (exit {procs[0].returncode}) {waited:.1f} s after process 1 was killed")


def test_incomplete_flags_are_one_line_errors(capsys, monkeypatch):
    from evojax_swarm import cli

    for name in ("EVOJAX_SWARM_COORDINATOR", "EVOJAX_SWARM_NUM_PROCESSES", "EVOJAX_SWARM_PROCESS_ID"):
        monkeypatch.delenv(name, raising=False)
    assert cli.main(["run", SCENARIO, "--coordinator", "localhost:1", "--process-id", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--num-processes" in err[0], err
