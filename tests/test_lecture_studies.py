"""The lecture's studies (seed 000): fair tests as scenario data, the measures on the committed
tables (old row format) and on new ones (per-seed values), the run-directory helpers, and the
homing claims declared as not built. The quick profiles themselves run in tests/test_studies.py."""

import dataclasses
import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_swarm import config, experiment, make_task
from evojax_swarm.studies import STUDIES, khepera_aggregation, khepera_group_size, khepera_noise_study
from evojax_swarm.studies import khepera_obstacle_avoidance, noisy_rosenbrock
from evojax_swarm.studies.base import StudyContext
from evojax_swarm.studies.khepera_common import final_population, final_state, keys_beyond, last_generation, override

RESULTS = Path(__file__).resolve().parent.parent / "benchmarks" / "results"
SEED_000 = ("noisy_rosenbrock", "khepera_obstacle_avoidance", "khepera_noise_study", "khepera_group_size",
            "khepera_aggregation", "homing")


def _rows(name):
    return [json.loads(x) for x in (RESULTS / name / f"{name}.jsonl").read_text().splitlines()]


def test_every_lecture_study_is_registered_with_its_claims():
    for name in SEED_000:
        study = STUDIES[name]
        assert study.seed == "000" and study.claims
        assert all(c.id.startswith("000.") for c in study.claims)
    homing = STUDIES["homing"]
    assert homing.run is not None and homing.measure is not None and not homing.not_built


@pytest.mark.parametrize("profile", [None, "quick"])
def test_fair_tests_are_in_the_scenario_files(profile):
    """Same candidate evaluations (Rosenbrock, noise study, group size), same episodes (aggregation)."""

    def build(name, *overrides):
        return experiment.build(config.load(name, profile=profile, overrides=overrides))

    def evaluations(exp):
        return exp.strategy.evals_per_generation * exp.config["generations"]

    for methods in (noisy_rosenbrock.METHODS, khepera_noise_study.METHODS):
        exps = {m: build(s) for m, s in methods.items()}
        assert len({evaluations(e) for e in exps.values()}) == 1, {m: evaluations(e) for m, e in exps.items()}
        assert exps["pso"].config["generations"] == 2 * exps["noise_resistant_pso"].config["generations"]
    sizes = [build(khepera_group_size.RING, override("task.n_agents", n)) for n in (1, 2, 5, 10, 20)]
    assert len({evaluations(e) for e in sizes}) == 1
    assert [e.trainer.n_teams for e in sizes] == [20, 10, 4, 2, 1]
    exps = {k: build(s) for k, s in khepera_aggregation.SCENARIOS.items()}
    episodes = {k: e.trainer.n_teams * e.config["generations"] for k, e in exps.items()}
    assert len(set(episodes.values())) == 1, episodes
    assert exps["PSO", True].config["generations"] == 10 * exps["PSO", False].config["generations"]


def test_the_lectures_aggregation_example_is_the_paper_profile():
    hom = experiment.build(config.load("khepera_aggregation", profile="paper"))
    het = experiment.build(config.load("khepera_aggregation_heterogeneous_ga", profile="paper"))
    assert hom.task.n_agents == het.task.n_agents == 20
    assert (hom.config["generations"], het.config["generations"]) == (5, 100)  # "100 generation vs 5 generations"


def test_noise_scenarios_are_overrides_of_the_method_files(tmp_path):
    ctx = StudyContext(out_dir=tmp_path, profile="quick")
    s3 = khepera_noise_study.scenario_overrides(ctx, 3)
    assert set(s3) == {"task.n_agents=2", "task.heterogeneous=true", "post.episodes=0"}
    exp = experiment.build(config.load("khepera_noise_scenario1_ga", profile="quick", overrides=s3))
    assert exp.strategy.name == "ga" and exp.task.team_size == 2 and exp.config["post"]["episodes"] == 0
    s2 = khepera_noise_study.scenario_overrides(ctx, 2)
    exp = experiment.build(config.load("khepera_noise_scenario1_pso", overrides=s2))
    assert exp.task.n_fixed == 1 and len(exp.task.fixed_controller) == 22
    # an override wins over the file (the study's own pre-evolved partner)
    mine = [0.5] * 22
    exp = experiment.build(config.load("khepera_noise_scenario2", overrides=[override("task.fixed_controller", mine)]))
    assert exp.task.fixed_controller == tuple(mine)
    assert keys_beyond({"task": {"a": 1, "b": True}}, {"task": {"a": 1}}) == ("task.b=true",)


# -- measures on the committed tables (means over seeds only) --------------------------------
def test_noisy_rosenbrock_measures_the_committed_table():
    rows = {(r["method"], r["noise_std"]): r for r in _rows("noisy_rosenbrock")}
    samples = noisy_rosenbrock.measure(RESULTS / "noisy_rosenbrock")
    f = {k: r["true_best_mean"] for k, r in rows.items()}
    expected = [math.log10(f["pso", n]) - math.log10(f["noise_resistant_pso", n]) for n in (1.0, 10.0, 100.0)]
    np.testing.assert_allclose(samples["000.rosenbrock_nr_pso"].values, expected)
    assert samples["000.rosenbrock_nr_pso"].unit_of_n == "noise levels"
    assert "20000 evaluations each" in samples["000.rosenbrock_nr_ga"].note
    hurts = samples["000.rosenbrock_noise_hurts"].values
    assert len(hurts) == 4 and min(hurts) > 0  # sigma 100 against 0, every method


def test_khepera_measures_read_the_committed_tables():
    noise = khepera_noise_study.measure(RESULTS / "khepera_noise_study")
    rows = {(r["scenario"], r["method"]): r for r in _rows("khepera_noise_study")}
    np.testing.assert_allclose(noise["000.noise_best_pso"].values,
                               [rows[k, "noise_resistant_pso"]["best_post_mean"] - rows[k, "pso"]["best_post_mean"]
                                for k in (1, 2, 3)])  # fmt: skip
    assert "000.noise_more_robots" not in noise  # the old table kept no per-episode spread
    group = khepera_group_size.measure(RESULTS / "khepera_group_size")
    assert len(group["000.group_size_parallel"].values) == 4  # N = 2, 5, 10, 20 against N = 1
    assert len(group["000.neighbourhood_realistic"].values) == 2  # 2-closest and radius against the ring
    assert "000.range_neighbours" not in group
    agg = khepera_aggregation.measure(RESULTS / "khepera_aggregation")
    rows = {(r["method"], r["fitness"]): r for r in _rows("khepera_aggregation")}
    # the old table named the heterogeneous mapping HGA / HPSO
    expected = [rows["H" + a, f]["best_group_mean"] - rows[a, f]["best_group_mean"]
                for a, f in (("GA", "group"), ("GA", "individual"), ("PSO", "group"), ("PSO", "individual"))]
    np.testing.assert_allclose(agg["000.aggregation_best_parallel"].values, expected)
    assert agg["000.aggregation_fitness_aligned"].values[0] > 0.99


# -- measures on new tables (per-seed values) ---------------------------------------------------
def _write(path, rows):
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_new_tables_are_measured_seed_by_seed(tmp_path):
    base = dict(seeds=2, evaluations=2000, best_post_mean=0.0, population_post_mean=0.0)
    _write(tmp_path / "khepera_noise_study.jsonl", [
        {**base, "scenario": 1, "method": "pso", "best_post": [0.8, 0.7], "population_post": [0.6, 0.5],
         "best_post_episode_std": [0.1, 0.2]},
        {**base, "scenario": 1, "method": "noise_resistant_pso", "best_post": [0.9, 0.6], "population_post": [0.7, 0.7],
         "best_post_episode_std": [0.1, 0.1]},
        {**base, "scenario": 3, "method": "pso", "best_post": [0.5, 0.5], "population_post": [0.4, 0.4],
         "best_post_episode_std": [0.3, 0.4]},
    ])  # fmt: skip
    s = khepera_noise_study.measure(tmp_path)
    np.testing.assert_allclose(s["000.noise_best_pso"].values, [0.1, -0.1])
    np.testing.assert_allclose(s["000.noise_population_pso"].values, [0.1, 0.2])
    np.testing.assert_allclose(s["000.noise_more_robots"].values, [3.0, 2.0])
    assert "000.noise_best_ga" not in s
    _write(tmp_path / "khepera_group_size.jsonl", [
        {"study": "radius", "label": "radius:r=0.2 m", "comm_radius": 0.2, "best_post_mean": 0.8,
         "best_post": [0.8, 0.8], "neighbourhood_size": [2.0, 4.0], "seeds": 2},
        {"study": "radius", "label": "radius:r=0.8 m", "comm_radius": 0.8, "best_post_mean": 0.8,
         "best_post": [0.8, 0.8], "neighbourhood_size": [8.0, 6.0], "seeds": 2},
    ])  # fmt: skip
    np.testing.assert_allclose(khepera_group_size.measure(tmp_path)["000.range_neighbours"].values, [4.0, 1.5])
    _write(tmp_path / "khepera_obstacle_avoidance.jsonl",
           [{"front_first": [0.9, 0.8], "fitness_rise": [0.1, 0.2]}])
    s = khepera_obstacle_avoidance.measure(tmp_path)
    assert s["000.fm_front_first"].values == (0.9, 0.8) and s["000.fm_fitness_rises"].values == (0.1, 0.2)


# -- the run-directory helpers -----------------------------------------------------------------
@pytest.mark.parametrize("scenario", ["noisy_rosenbrock_nrga", "noisy_rosenbrock_ga", "noisy_rosenbrock"])
def test_final_state_and_population_of_a_run_directory(tmp_path, scenario):
    raw = config.load(scenario, overrides=["generations=3", "chunk=3", "replications=2", "task.dim=4"])
    experiment.run(experiment.build(raw), tmp_path, draw=False)
    exp, state = final_state(tmp_path)
    assert int(np.max(state.generation)) == 3
    pop = final_population(exp.strategy, state.strategy_state)
    assert pop.shape == (2, 20, 4) and np.all(np.isfinite(pop))
    s = state.strategy_state
    if exp.strategy.name == "noise_resistant_ga":
        np.testing.assert_array_equal(pop, s.members)
    elif exp.strategy.name == "ga":
        np.testing.assert_array_equal(pop, s.population)
    else:
        np.testing.assert_array_equal(pop, s.pbest_pos)
    # the reported best of each replication, as the table reads it from metrics.jsonl
    best = last_generation(experiment.read_run(tmp_path)["metrics"], "best_so_far")
    assert best.shape == (2,)


def test_khepera_forward_component_tells_which_side_leads():
    task = make_task("khepera_obstacle_avoidance", arena="open", arena_size=2.0, n_steps=20)
    theta = np.zeros(task.dim, np.float32)
    keys = jax.random.split(jax.random.key(0), 4)
    run = jax.jit(jax.vmap(task.evaluate, (0, None)))
    for bias, sign in ((10.0, 1.0), (-10.0, -1.0)):  # both motors saturated forward / backward
        theta[-2:] = bias
        ev = run(keys, jnp.asarray(theta)[None])
        np.testing.assert_allclose(np.asarray(ev.components["forward"]), sign, atol=1e-3)
        np.testing.assert_allclose(np.asarray(ev.components["speed"]), 1.0, atol=1e-3)
    # a heterogeneous pair's best is post-evaluated cloned on both robots
    pair = make_task("khepera_obstacle_avoidance", n_agents=2, heterogeneous=True, n_steps=5)
    assert dataclasses.replace(pair, heterogeneous=False).team_size == 1
