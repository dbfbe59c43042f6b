"""The swarm-bot studies (seeds 001 and 002: studies/coordinated_motion.py, studies/hole_avoidance.py):
their measures on scripted data, their files in both layouts, the committed runs re-measured."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from evojax_swarm import config, experiment
from evojax_swarm.studies import STUDIES
from evojax_swarm.studies import coordinated_motion as cm
from evojax_swarm.studies import hole_avoidance as ha
from evojax_swarm.studies.base import StudyContext, fidelity_rows
from evojax_swarm.studies.swarmbot_common import read_last_generation, read_post

RESULTS = Path(__file__).resolve().parent.parent / "benchmarks" / "results"


def test_converged_time_is_the_last_entry_into_the_band():
    dt = 0.1
    t = np.arange(100)
    heading = np.zeros((100, 4))
    heading[:, 1] = np.where(t < 30, 1.0, 0.05)  # aligned from record 30 on ...
    heading[40, 2] = 0.5  # ... but one s-bot strays at record 40 (29 deg)
    assert math.isclose(cm.converged_time(heading, dt), 42 * dt)  # records 41.. ok: 41 + 1 cycles
    heading[40, 2] = 0.0
    assert math.isclose(cm.converged_time(heading, dt), 31 * dt)


def test_converged_time_wraps_angles_and_reports_never():
    heading = np.full((50, 3), math.pi - 0.05)
    heading[:, 0] = -math.pi + 0.05  # 0.1 rad apart across the +-pi cut: converged throughout
    assert math.isclose(cm.converged_time(heading, 0.1), 0.1)
    heading[-1, 1] = 0.0  # not converged at the end
    assert math.isnan(cm.converged_time(heading, 0.1))


def _circle(n_steps, turns, drift):
    t = np.linspace(0, 1, n_steps)
    phase = 2 * math.pi * turns * t
    centre = np.stack([drift * t, np.zeros_like(t)], axis=1)
    xy = np.stack([np.stack([np.cos(phase + k * math.pi / 2), np.sin(phase + k * math.pi / 2)], -1)
                   for k in range(4)], 1)  # fmt: skip
    return centre[:, None, :] + 0.1 * xy, centre


def test_rotational_equilibrium_needs_turning_in_place():
    dt, full_speed = 0.1, 0.074  # 10 s window = 100 records
    xy, centre = _circle(100, turns=1.0, drift=0.01)
    assert cm.rotational_equilibrium(xy, centre, dt, full_speed)
    xy, centre = _circle(100, turns=0.25, drift=0.01)  # a quarter turn only
    assert not cm.rotational_equilibrium(xy, centre, dt, full_speed)
    xy, centre = _circle(100, turns=1.0, drift=0.5)  # turning while travelling (> 20% of 74 cm)
    assert not cm.rotational_equilibrium(xy, centre, dt, full_speed)


def test_paper_conditions_are_buildable_tasks():
    base = experiment.build(config.load("coordinated_motion")).task
    params = config.load("coordinated_motion_generalization")["experiment"]
    assert (params["n_trials"], params["n_steps"]) == (20, 250)  # §IV: 20 trials of 25 s
    assert set(params["run"]) == set(params["conditions"])
    measured = {cond for _, _, cond in cm._MEASURED if cond is not None}
    assert measured <= set(params["conditions"])  # every claim's condition is run
    for name, fields in params["conditions"].items():
        task = dataclasses.replace(base, n_steps=params["n_steps"], **fields)
        assert task.swarm.n_robots == fields["n_agents"], name
        assert math.isclose(task.max_distance * 100, 184.5, rel_tol=2e-3)  # 25 s at full speed
        assert task.rotation_limit == (name != "line 4, no limit")


def test_profiles_hold_the_papers_protocols():
    for name, replications, trials in (("coordinated_motion", 30, 5), ("hole_avoidance", 10, 5)):
        exp = experiment.build(config.load(name, profile="paper"))
        cfg = exp.config
        assert (cfg["replications"], cfg["generations"], cfg["trainer"]["n_trials"]) == (replications, 100, trials)
        assert (cfg["post"]["episodes"], cfg["post"]["genome"]) == (100, "last")  # "the best ... of the last generation"
        assert (cfg["strategy"]["pop_size"], cfg["strategy"]["n_parents"], cfg["strategy"]["elitism"]) == (100, 20, 0)
        assert STUDIES[name].profiles["paper"].replications == replications
        assert STUDIES[name].profiles["default"].replications == replications
        quick = experiment.build(config.load(name, profile="quick")).config
        assert (quick["replications"], quick["generations"], quick["post"]["episodes"]) == (2, 2, 2)


def _write_jsonl(path, rows):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_post_and_last_generation_read_both_layouts(tmp_path):
    """The one run loop's files (evolution/) are read first; the committed runs' old layout otherwise."""
    old, new = tmp_path / "old", tmp_path / "new"
    _write_jsonl(old / "evolution.jsonl", [{"replication": r, "generation": g, "fitness_best": 0.1 * g + r,
                                            "best_so_far": 0.2 * g + r} for r in (0, 1) for g in (1, 2)])  # fmt: skip
    _write_jsonl(old / "posteval.jsonl", [{"replication": r, "mean": m, "std": 0.0, "min": m, "n_trials": 3,
                                           "components": {"distance": 2 * m}}
                                          for r, m in ((0, 0.5), (1, 0.25))])  # fmt: skip
    np.save(old / "posteval_fitness.npy", np.array([[0.5, 0.4, 0.6], [0.25, 0.25, 0.25]], np.float32))
    post = read_post(old)
    np.testing.assert_allclose(post.means, [0.5, 0.25])
    np.testing.assert_allclose(post.trials[0], [0.5, 0.4, 0.6], rtol=1e-6)
    np.testing.assert_allclose(post.during_evolution, [0.4, 1.4])  # best_so_far of the last generation
    np.testing.assert_allclose(post.components["distance"], [1.0, 0.5])
    np.testing.assert_allclose(read_last_generation(old)["fitness_best"], [0.2, 1.2])
    _write_jsonl(new / "evolution" / "metrics.jsonl", [{"replication": r, "generation": g, "fitness_best": g + r}
                                                        for g in (1, 2, 3) for r in (0, 1)])  # fmt: skip
    _write_jsonl(new / "evolution" / "post.jsonl", [
        {"replication": r, "generation": 3, "genome": "best", "episodes": 2, "seed": 1,
         "fitness_during_evolution": 0.9, "post_fitness_mean": 0.3 + r, "post_fitness_std": 0.1,
         "post_fitness": [0.2 + r, 0.4 + r], "post_distance": 1.5} for r in (1, 0)])  # fmt: skip
    post = read_post(new)
    np.testing.assert_allclose(post.means, [0.3, 1.3])  # sorted by replication
    np.testing.assert_allclose(post.trials, [[0.2, 0.4], [1.2, 1.4]])
    assert post.components == {"distance": pytest.approx(np.array([1.5, 1.5]))} and post.n_trials == 2
    last = read_last_generation(new)
    np.testing.assert_allclose(last["fitness_best"], [3, 4])
    np.testing.assert_allclose(last["generation"], [3, 3])
    assert read_post(tmp_path / "none") is None and read_last_generation(tmp_path / "none") == {}


def test_generalization_claims_from_scripted_trials(tmp_path):
    """Each measure on trials written by hand: distances, fractions, the front inversion's cost, the ratios."""
    rows = []
    for i in range(4):
        rows.append({"condition": "line 4", "trial": i, "distance_cm": 150.0 + i, "fitness": 0.8,
                     "convergence_s": [4.0, 6.0, None, 8.0][i], "rotational_equilibrium": i == 0, "inversions": 1.0})
        rows.append({"condition": "line 4, no limit", "trial": i, "distance_cm": 160.0 + i, "fitness": 0.9,
                     "convergence_s": 5.0, "rotational_equilibrium": False, "inversions": 0.0})
        rows.append({"condition": "star 8", "trial": i, "distance_cm": 100.0, "fitness": 0.5,
                     "convergence_s": 12.0, "rotational_equilibrium": False, "inversions": 2.0})  # fmt: skip
    _write_jsonl(tmp_path / "generalization_trials.jsonl", rows)
    samples = cm.measure(tmp_path)
    assert "001.posteval" not in samples and "001.tableII_line6" not in samples  # no files: not run
    np.testing.assert_allclose(samples["001.tableI_line4"].values, [150, 151, 152, 153])
    np.testing.assert_allclose(samples["001.tableII_line4_roteq"].values, [1, 0, 0, 0])
    np.testing.assert_allclose(samples["001.tableI_line4_partial"].values, [0, 0, 1, 0])
    np.testing.assert_allclose(samples["001.tableVI_line4"].values, [4, 6, 8])  # the never-converged left out
    assert math.isclose(np.mean(samples["001.front_inversion_cost"].values), 1 - 151.5 / 161.5)
    np.testing.assert_allclose(samples["001.tableVI_larger_slower_star8"].values, [2.0] * 4)  # 12 s over 6 s
    rows_out = fidelity_rows(STUDIES["coordinated_motion"], samples, profile="quick", command="test", device="cpu",
                             run_dir=str(tmp_path), versions={})  # fmt: skip
    verdicts = {r["claim"]: r["verdict"] for r in rows_out}
    assert len(verdicts) == len(cm.CLAIMS) and verdicts["001.tableII_line6"] == "not run"
    assert verdicts["001.tableVI_larger_slower_star8"] == "reproduced"


@pytest.mark.parametrize("name, run_dir", [("coordinated_motion", "swarmbot"),
                                           ("hole_avoidance", "hole_avoidance_h100")])
def test_committed_runs_are_measured_from_their_files(name, run_dir):
    """`reproduce NAME --measure-only` on the runs committed before the one run loop: every claim measured."""
    study = STUDIES[name]
    samples = study.measure(RESULTS / run_dir)
    assert set(samples) == {c.id for c in study.claims}
    if name == "coordinated_motion":
        assert len(samples["001.posteval"].values) == 30
        assert all(len(samples[c.id].values) == 20 for c, kind, _ in cm._MEASURED if kind == "distance")
    else:
        assert len(samples["002.table1_posteval"].values) == 10 and len(samples["002.table1_best"].values) == 100


@pytest.mark.slow  # four MJX compiles: minutes of CPU
def test_study_runs_measures_and_resumes(tmp_path):
    """The study's quick profile with one generalization condition and one pivot range: its files, its
    post-evaluation (the same trials twice give the same means) and a resumed evolution (bit-identical)."""
    from evojax_swarm.io import checkpoint
    from evojax_swarm.studies import runner

    out = tmp_path / "cm"
    sets = ('experiment.run=["line 4"]', "experiment.semirigid_sweep.pivot_ranges=[10.0]")
    ctx = StudyContext(out_dir=out, profile="quick", overrides=sets, progress=lambda s: None, draw=False)
    rows = runner.reproduce(STUDIES["coordinated_motion"], ctx)
    assert {r["claim"] for r in rows} == {c.id for c in cm.CLAIMS}
    metrics = [json.loads(x) for x in (out / "evolution" / "metrics.jsonl").read_text().splitlines()]
    assert len(metrics) == 2 * 2 and {x["replication"] for x in metrics} == {0, 1}
    best = np.load(out / "evolution" / "best_genome.npy")
    assert best.shape == (2, 10) and np.isfinite(best).all()
    post = read_post(out)
    assert post.means.shape == (2,) and np.all((post.means >= 0) & (post.means <= 1.5))
    # the post-evaluated genomes are the best of the last generation ([post] genome = "last")
    post_genomes = np.load(out / "evolution" / "post_genome.npy")
    assert post_genomes.shape == (2, 10)
    np.testing.assert_array_equal(np.load(out / "best_controller.npy"), post_genomes[int(np.argmax(post.means))])
    (rec,) = [json.loads(x) for x in (out / "generalization.jsonl").read_text().splitlines()]
    assert rec["condition"] == "line 4" and rec["n_trials"] == 2 and rec["avg_cm"] >= 0
    assert (out / "generalization.png").stat().st_size > 0 and (out / "semirigid_sweep.png").stat().st_size > 0
    (sweep,) = [json.loads(x) for x in (out / "semirigid_sweep.jsonl").read_text().splitlines()]
    assert sweep["pivot_range_deg"] == 10.0 and len(sweep["distances_cm"]) == 2
    # post-evaluated again: the same trials, the same means
    again = dataclasses.replace(ctx, overrides=(), resume=True, replications=2)
    runner.run_scenario(again, "coordinated_motion", sub="evolution", post_only=True)
    np.testing.assert_allclose(read_post(out).means, post.means, rtol=1e-6)
    # an evolution stopped after generation 1 goes on from its checkpoint to the same generation 2
    (out / "evolution" / "summary.json").unlink()
    checkpoint.checkpoint_path(out / "evolution" / "checkpoints", 2).unlink()
    runner.run_scenario(again, "coordinated_motion", sub="evolution")
    resumed = [json.loads(x) for x in (out / "evolution" / "metrics.jsonl").read_text().splitlines()]
    key = lambda x: (x["replication"], x["generation"])  # noqa: E731
    assert [key(x) for x in resumed] == [key(x) for x in metrics]
    assert all(math.isclose(a["fitness_best"], b["fitness_best"], rel_tol=1e-6) for a, b in zip(metrics, resumed))
