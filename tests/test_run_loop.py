"""The one run loop: replications, budgets, stages, post-evaluation, resume (evojax_swarm.experiment.run)."""

import json

import jax
import numpy as np

from evojax_swarm import cli, config, experiment
from evojax_swarm.io import checkpoint
from evojax_swarm.io.metrics import read_metrics

BASE = ["generations=6", "chunk=2", "checkpoint_every=2", "strategy.pop_size=8", "task.dim=4"]


def _exp(*overrides):
    return experiment.build(config.load("noisy_rosenbrock", overrides=[*BASE, *overrides]))


def test_replications_run_together_and_equal_single_runs(tmp_path):
    exp = _exp("replications=3", "post.episodes=4")
    summary = experiment.run(exp, tmp_path / "r", draw=False)
    assert summary["replications"] == 3 and summary["complete"]
    rows = read_metrics(tmp_path / "r" / "metrics.jsonl")
    assert [(r["generation"], r["replication"]) for r in rows[:4]] == [(1, 0), (1, 1), (1, 2), (2, 0)]
    assert len(rows) == 18
    best = np.load(tmp_path / "r" / "best_genome.npy")
    assert best.shape == (3, 4)
    post = [json.loads(x) for x in (tmp_path / "r" / "post.jsonl").read_text().splitlines()]
    assert [p["replication"] for p in post] == [0, 1, 2] and all(len(p["post_fitness"]) == 4 for p in post)
    # replication r is the run seeded with split(key(seed), R)[r], run alone
    keys = jax.random.split(jax.random.key(exp.seed), 3)
    single = _exp()
    state, hist = single.trainer.run(single.trainer.init(keys[1]), 6)
    np.testing.assert_allclose([r["fitness_best"] for r in rows if r["replication"] == 1], hist["fitness_best"],
                               rtol=1e-6)
    # one compiled chunk for every chunk of the run
    assert exp.trainer._chunk_many_jit._cache_size() == 1


def test_replicated_resume_is_bit_identical(tmp_path):
    full = tmp_path / "full"
    experiment.run(_exp("replications=2"), full, draw=False)
    part = tmp_path / "part"
    experiment.run(_exp("replications=2", "generations=4"), part, draw=False)
    exp = _exp("replications=2")
    experiment.run(exp, part, resume_from=checkpoint.latest(part / "checkpoints"), draw=False)
    assert (part / "metrics.jsonl").read_bytes() == (full / "metrics.jsonl").read_bytes()


def test_budget_stops_after_a_chunk_and_resume_goes_on(tmp_path):
    out = tmp_path / "b"
    # a budget spent at once: one chunk runs (and is saved), then the run stops
    summary = experiment.run(_exp("budget_s=1e-9"), out, draw=False)
    assert not summary["complete"] and "wall-clock" in summary["stopped_by"]
    assert summary["generations"] == 2  # one chunk ran, then the budget was spent
    assert checkpoint.latest(out / "checkpoints") is not None
    assert cli.main(["run", "--resume", str(out), "--set", "budget_s=0", "--quiet"]) == 0
    assert json.loads((out / "summary.json").read_text())["complete"]
    assert [r["generation"] for r in read_metrics(out / "metrics.jsonl")] == [1, 2, 3, 4, 5, 6]


def test_stages_switch_task_keys_on_one_strategy_state(tmp_path):
    staged = _exp("task.noise_std=0.0", "stages=[{until = 4, task = { noise_std = 50.0 }}]")
    assert [u for u, _ in staged.stages] == [4] and staged.stages[0][1].task.noise_std == 50.0
    experiment.run(staged, tmp_path / "s", draw=False)
    rows = read_metrics(tmp_path / "s" / "metrics.jsonl")
    assert [r["stage"] for r in rows] == [0, 0, 0, 0, 1, 1]
    # the first stage is the noisy run itself, generation for generation
    noisy = _exp("task.noise_std=50.0", "generations=4")
    experiment.run(noisy, tmp_path / "n", draw=False)
    first = read_metrics(tmp_path / "n" / "metrics.jsonl")
    assert [r["fitness_best"] for r in rows[:4]] == [r["fitness_best"] for r in first]
    # after the switch the noise is gone: best and true fitness agree
    assert abs(rows[-1]["best/true"] - rows[-1]["fitness_best"]) < 1e-3 * abs(rows[-1]["fitness_best"])
    # the resolved config keeps its stages and builds again
    assert experiment.build(json.loads((tmp_path / "s" / "config.json").read_text())).stages[0][0] == 4


def test_post_evaluates_the_best_of_the_last_generation(tmp_path):
    # The swarm-bot papers' choice: "the best individual of the last generation", not the best ever.
    exp = experiment.build(config.load("noisy_rosenbrock_ga", overrides=[*BASE, "replications=2", "post.episodes=3",
                                                                         "post.genome=last"]))  # fmt: skip
    experiment.run(exp, tmp_path / "r", draw=False)
    rows = read_metrics(tmp_path / "r" / "metrics.jsonl")
    post = [json.loads(x) for x in (tmp_path / "r" / "post.jsonl").read_text().splitlines()]
    for p in post:
        last = [r for r in rows if r["replication"] == p["replication"]][-1]
        assert p["genome"] == "last" and p["generation"] == 6
        np.testing.assert_allclose(p["fitness_during_evolution"], last["fitness_best"], rtol=1e-6)  # this generation's best
        assert last["fitness_best"] <= last["best_so_far"]
    # A strategy that keeps no last generation's best refuses it at build time.
    try:
        experiment.build(config.load("rastrigin_openai_es", overrides=["post.episodes=2", "post.genome=last"]))
    except config.ConfigError as e:
        assert "last" in str(e)
    else:
        raise AssertionError("openai_es accepted post.genome = last")
