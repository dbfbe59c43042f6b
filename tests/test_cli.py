"""The command line: run directory, determinism, resume, kills, and one-line errors."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from evojax_swarm import cli, experiment
from evojax_swarm.io import checkpoint
from evojax_swarm.io.metrics import read_metrics

SMALL = ["--set", "generations=6", "--set", "chunk=2", "--set", "checkpoint_every=2",
         "--set", "strategy.pop_size=8", "--quiet"]


def _run(args, capsys=None):
    code = cli.main(["run", *args])
    return code


def test_run_writes_the_run_directory(tmp_path):
    out = tmp_path / "run"
    assert _run(["noisy_rosenbrock", "--out", str(out), *SMALL]) == 0
    for name in ("config.toml", "config.json", "metrics.jsonl", "best_genome.npy", "best.json", "fitness.png"):
        assert (out / name).is_file(), name
    rows = read_metrics(out / "metrics.jsonl")
    assert [r["generation"] for r in rows] == [1, 2, 3, 4, 5, 6]
    assert {"fitness_best", "fitness_mean", "evaluations", "best/true"} <= set(rows[0])
    assert [g for g, _ in checkpoint.list_checkpoints(out / "checkpoints")] == [2, 4, 6]
    best = json.loads((out / "best.json").read_text())
    assert np.allclose(np.load(out / "best_genome.npy"), best["theta"])
    # the resolved config is itself a valid scenario
    raw = experiment.load_scenario(str(out / "config.toml"))
    assert experiment.build(raw).config == json.loads((out / "config.json").read_text())


def test_same_seed_gives_identical_metrics(tmp_path):
    for d in ("a", "b"):
        assert _run(["sphere_binary_ga", "--out", str(tmp_path / d), *SMALL[:-3], "--quiet"]) == 0
    a = (tmp_path / "a" / "metrics.jsonl").read_bytes()
    b = (tmp_path / "b" / "metrics.jsonl").read_bytes()
    assert a == b and len(a) > 0


@pytest.mark.parametrize("scenario", ["noisy_rosenbrock", "rastrigin_openai_es", "sphere_binary_ga"])
def test_resume_from_any_checkpoint_is_bit_identical(tmp_path, scenario):
    base = ["--set", "generations=6", "--set", "chunk=2", "--set", "checkpoint_every=2", "--quiet"]
    full = tmp_path / "full"
    assert _run([scenario, "--out", str(full), *base]) == 0
    final = checkpoint.latest(full / "checkpoints")
    for g in (2, 4):
        ckpt = checkpoint.checkpoint_path(full / "checkpoints", g)
        out = tmp_path / f"from{g}"
        assert cli.main(["run", "--resume", str(ckpt), "--out", str(out), "--quiet"]) == 0
        assert (out / "metrics.jsonl").read_bytes() == (full / "metrics.jsonl").read_bytes()
        a = np.load(final)
        b = np.load(checkpoint.latest(out / "checkpoints"))
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k])


def test_resume_run_dir_continues_in_place(tmp_path):
    out = tmp_path / "run"
    assert _run(["noisy_rosenbrock", "--out", str(out), *SMALL]) == 0
    # extend the same run by 4 generations from its latest checkpoint
    assert cli.main(["run", "--resume", str(out), "--set", "generations=10", "--quiet"]) == 0
    rows = read_metrics(out / "metrics.jsonl")
    assert [r["generation"] for r in rows] == list(range(1, 11))


@pytest.mark.parametrize(
    "args, needle",
    [
        (["noisy_rosenbrock", "--set", "strategy.sgima=1"], "strategy.sgima"),
        (["noisy_rosenbrock", "--set", "task.dim=ten"], "task.dim"),
        (["noisy_rosenbrock", "--set", "task.dim=1.5"], "task.dim"),
        (["noisy_rosenbrock", "--set", "strategy.pop_size=0"], "pop_size"),
        (["noisy_rosenbrock", "--set", "task.noise_std=-1"], "noise_std"),
        (["noisy_rosenbrock", "--set", "generations=0"], "generations"),
        (["noisy_rosenbrock", "--set", "chunk=3", "--set", "checkpoint_every=10"], "checkpoint_every"),
        (["noisy_rosenbrock", "--set", "trainer.aggregate=max"], "aggregate"),
        (["noisy_rosenbrock", "--set", "task.name=spheer"], "task.name"),
        (["noisy_rosenbrock", "--set", "bogus=1"], "bogus"),
        (["no/such/file.toml"], "no/such/file.toml"),
        (["no_such_scenario"], "no_such_scenario"),
        (["--resume", "/no/such/run"], "/no/such/run"),
    ],
)
def test_bad_input_is_one_line_error(tmp_path, capsys, args, needle):
    # in-process (a raw exception would fail the test); the process exit is checked below
    assert cli.main(["run", *args, "--out", str(tmp_path / "x"), "--quiet"]) == 2
    lines = [l for l in capsys.readouterr().err.splitlines() if l.strip()]
    assert len(lines) == 1, lines
    assert needle in lines[0]


def test_bad_input_exits_2_from_the_process(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "evojax_swarm.cli", "run", "noisy_rosenbrock", "--set", "bogus=1",
                           "--out", str(tmp_path / "x")], capture_output=True, text=True, timeout=300)
    lines = [l for l in proc.stderr.splitlines() if l.strip() and "warp" not in l]
    assert proc.returncode == 2 and len(lines) == 1 and "bogus" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_torn_checkpoint_is_rejected_cleanly(tmp_path):
    out = tmp_path / "run"
    assert _run(["noisy_rosenbrock", "--out", str(out), *SMALL]) == 0
    bad = out / "checkpoints" / "gen_000004.npz"
    bad.write_bytes(bad.read_bytes()[:100])
    code = cli.main(["run", "--resume", str(bad), "--out", str(tmp_path / "r"), "--quiet"])
    assert code == 2


def test_killed_run_leaves_a_loadable_checkpoint(tmp_path):
    out = tmp_path / "run"
    args = [sys.executable, "-m", "evojax_swarm.cli", "run", "sphere_binary_ga", "--out", str(out), "--quiet",
            "--set", "generations=100000", "--set", "chunk=1", "--set", "checkpoint_every=1",
            "--set", "strategy.pop_size=20", "--set", "strategy.n_parents=4"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 240
        while len(checkpoint.list_checkpoints(out / "checkpoints")) < 5:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.time() < deadline, "no checkpoints appeared"
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    latest = checkpoint.latest(out / "checkpoints")
    raw = experiment.load_scenario(str(out / "config.toml"))
    exp = experiment.build(raw)
    state, meta = checkpoint.load(latest, exp.trainer.init(jax.random.key(0)))
    assert int(state.generation) == meta["generation"] >= 5
    rows = read_metrics(out / "metrics.jsonl")
    assert rows and rows[-1]["generation"] >= meta["generation"] - 1
    # and the run continues from it
    assert cli.main(["run", "--resume", str(out), "--set", f"generations={meta['generation'] + 2}", "--quiet"]) == 0


def test_list_names_everything(capsys):
    assert cli.main(["list"]) == 0
    text = capsys.readouterr().out
    for word in ("noisy_rosenbrock", "ga", "pso", "openai_es", "sphere", "perceptron"):
        assert word in text


def test_eval_post_evaluates_the_best_genome(tmp_path, capsys):
    out = tmp_path / "run"
    assert _run(["noisy_rosenbrock", "--out", str(out), *SMALL]) == 0
    assert cli.main(["eval", str(out), "--trials", "32", "--batch", "8"]) == 0
    rows = [json.loads(x) for x in (out / "eval.jsonl").read_text().splitlines()]
    assert [r["trial"] for r in rows] == list(range(32))
    assert {"fitness", "true"} <= set(rows[0])
    # noisy evaluations of one genome: the noise varies, the true value does not
    true = json.loads((out / "best.json").read_text())["best_true_fitness"]
    np.testing.assert_allclose([r["true"] for r in rows], true, rtol=1e-5)
    assert np.std([r["fitness"] for r in rows]) > 0
    assert "| fitness |" in (out / "eval.md").read_text()
    # bad input: one line, exit code 2
    capsys.readouterr()
    assert cli.main(["eval", str(tmp_path / "nothing")]) == 2
    assert "config.toml is missing" in capsys.readouterr().err
    assert cli.main(["eval", str(out), "--trials", "0"]) == 2
    assert "--trials" in capsys.readouterr().err


def test_a_run_made_under_a_profile_with_replications_evaluates_and_resumes(tmp_path, capsys):
    """A run's config.toml records the profile applied (``profile = "quick"``) and may hold R
    replications: ``eval`` scores each replication's best genome, ``--resume`` reads it back."""
    out = tmp_path / "r"
    assert cli.main(["run", "sphere_binary_ga", "--profile", "quick", "--set", "replications=2",
                     "--out", str(out), "--quiet"]) == 0
    assert 'profile = "quick"' in (out / "config.toml").read_text()
    assert cli.main(["eval", str(out), "--trials", "3"]) == 0
    rows = [json.loads(x) for x in (out / "eval.jsonl").read_text().splitlines()]
    assert [(r["replication"], r["trial"]) for r in rows] == [(r, t) for r in range(2) for t in range(3)]
    best = np.load(out / "best_genome.npy")
    for r in range(2):  # the sphere is noise-free: every trial scores -|theta|^2 of that replication's best
        assert all(np.isclose(row["fitness"], -float(np.sum(best[r] ** 2)), rtol=1e-5)
                   for row in rows if row["replication"] == r)
    assert cli.main(["run", "--resume", str(out), "--set", "generations=3", "--quiet"]) == 0
    assert len(read_metrics(out / "metrics.jsonl")) == 3 * 2
    assert "generations = 3" in (out / "config.toml").read_text()
