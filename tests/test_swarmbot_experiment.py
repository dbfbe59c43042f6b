"""The measures of the swarm-bot reproduction (experiments/swarmbot.py) on scripted data."""

import math

import numpy as np
import pytest

from evojax_swarm.experiments import swarmbot


def test_converged_time_is_the_last_entry_into_the_band():
    dt = 0.1
    t = np.arange(100)
    heading = np.zeros((100, 4))
    heading[:, 1] = np.where(t < 30, 1.0, 0.05)  # aligned from record 30 on ...
    heading[40, 2] = 0.5  # ... but one s-bot strays at record 40 (29 deg)
    assert math.isclose(swarmbot.converged_time(heading, dt), 42 * dt)  # records 41.. ok: 41 + 1 cycles
    heading[40, 2] = 0.0
    assert math.isclose(swarmbot.converged_time(heading, dt), 31 * dt)


def test_converged_time_wraps_angles_and_reports_never():
    heading = np.full((50, 3), math.pi - 0.05)
    heading[:, 0] = -math.pi + 0.05  # 0.1 rad apart across the +-pi cut: converged throughout
    assert math.isclose(swarmbot.converged_time(heading, 0.1), 0.1)
    heading[-1, 1] = 0.0  # not converged at the end
    assert math.isnan(swarmbot.converged_time(heading, 0.1))


def _circle(n_steps, turns, drift):
    t = np.linspace(0, 1, n_steps)
    phase = 2 * math.pi * turns * t
    centre = np.stack([drift * t, np.zeros_like(t)], axis=1)
    xy = np.stack([np.stack([np.cos(phase + k * math.pi / 2), np.sin(phase + k * math.pi / 2)], -1) for k in range(4)], 1)
    return centre[:, None, :] + 0.1 * xy, centre


def test_rotational_equilibrium_needs_turning_in_place():
    dt, full_speed = 0.1, 0.074  # 10 s window = 100 records
    xy, centre = _circle(100, turns=1.0, drift=0.01)
    assert swarmbot.rotational_equilibrium(xy, centre, dt, full_speed)
    xy, centre = _circle(100, turns=0.25, drift=0.01)  # a quarter turn only
    assert not swarmbot.rotational_equilibrium(xy, centre, dt, full_speed)
    xy, centre = _circle(100, turns=1.0, drift=0.5)  # turning while travelling (> 20% of 74 cm)
    assert not swarmbot.rotational_equilibrium(xy, centre, dt, full_speed)


def test_paper_conditions_are_buildable_tasks():
    import dataclasses

    base = swarmbot.load().task
    for name, fields in swarmbot.CONDITIONS.items():
        task = dataclasses.replace(base, n_steps=250, **fields)
        assert task.swarm.n_robots == fields["n_agents"], name
        assert math.isclose(task.max_distance * 100, 184.5, rel_tol=2e-3)  # 25 s at full speed


@pytest.mark.slow  # three MJX compiles: ~2 min of CPU
def test_evolve_posteval_generalize_end_to_end(tmp_path):
    """The three steps chained on a tiny budget write their files; the evolution is resumable data."""
    import json

    small = ["generations=2", "chunk=1", "strategy.pop_size=4", "strategy.n_parents=2", "trainer.n_trials=1",
             "task.n_steps=3", "task.physics_dt=0.1"]
    res = swarmbot.evolve(tmp_path, n_replications=2, overrides=small, progress=lambda s: None)
    assert res["timing"]["generations"] == 2
    lines = [json.loads(x) for x in (tmp_path / "evolution.jsonl").read_text().splitlines()]
    assert len(lines) == 2 * 2 and {x["replication"] for x in lines} == {0, 1}
    best = np.load(tmp_path / "best_genomes.npy")
    assert best.shape == (2, 10) and np.isfinite(best).all()
    post = swarmbot.posteval(tmp_path, n_trials=2, overrides=small, progress=lambda s: None)
    assert post["means"].shape == (2,) and np.all((post["means"] >= 0) & (post["means"] <= 1.5))
    controller = np.load(tmp_path / "best_controller.npy")
    tagged = swarmbot.posteval(tmp_path, n_trials=2, overrides=small, progress=lambda s: None, tag="again 2")
    assert (tmp_path / "posteval_again_2.md").is_file() and (tmp_path / "posteval_again_2_fitness.npy").is_file()
    np.testing.assert_array_equal(np.load(tmp_path / "best_controller.npy"), controller)  # untouched
    np.testing.assert_allclose(tagged["means"], post["means"], rtol=1e-6)  # the same trials
    gen = swarmbot.generalize(tmp_path, n_trials=2, n_steps=3, conditions=["line 4"], overrides=small,
                              progress=lambda s: None)
    (rec,) = gen["records"]
    assert rec["condition"] == "line 4" and rec["n_trials"] == 2 and rec["avg_cm"] >= 0
    assert (tmp_path / "generalization.png").stat().st_size > 0
    # resumed from state.npz: generation 3 follows, the first two are kept as they were
    more = swarmbot.evolve(tmp_path, n_replications=2, overrides=[*small, "generations=3"], resume=True,
                           progress=lambda s: None)  # fmt: skip
    assert more["timing"]["generations"] == 3
    again = [json.loads(x) for x in (tmp_path / "evolution.jsonl").read_text().splitlines()]
    assert sorted(x["generation"] for x in again) == [1, 1, 2, 2, 3, 3]
    old = {(x["replication"], x["generation"]): x["fitness_best"] for x in lines}
    assert all(math.isclose(old[(x["replication"], x["generation"])], x["fitness_best"], rel_tol=1e-6)
               for x in again if x["generation"] <= 2)  # fmt: skip


def test_evolution_history_round_trips_through_its_jsonl(tmp_path):
    history = {"generation": np.array([[1, 2, 3], [1, 2, 3]], np.int32),
               "fitness_best": np.arange(6, dtype=np.float32).reshape(2, 3) / 7}  # fmt: skip
    swarmbot._write_history(tmp_path / "evolution.jsonl", history)
    back = swarmbot._read_history(tmp_path / "evolution.jsonl", 2, 2)
    np.testing.assert_array_equal(back["generation"], history["generation"][:, :2])
    np.testing.assert_allclose(back["fitness_best"], history["fitness_best"][:, :2], rtol=1e-7)
    with pytest.raises(ValueError, match="expected 8"):
        swarmbot._read_history(tmp_path / "evolution.jsonl", 2, 4)
