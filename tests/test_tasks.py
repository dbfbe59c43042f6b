"""Every registered task, driven by the registry: one compiled generation through the trainer,
and nothing recompiles on the second. Each task is run from a shipped scenario that uses it
under its ``quick`` profile, so a new task is tested by shipping such a scenario."""

import jax
import numpy as np
import pytest

from evojax_swarm import config, experiment
from evojax_swarm.tasks import TASKS


def _quick_scenarios() -> dict[str, str]:
    """task name -> the first shipped scenario that runs it and has a quick profile."""
    found: dict[str, str] = {}
    for name in config.scenario_names():
        if "quick" not in config.profile_names(name):
            continue
        raw = config.load(name, profile="quick")
        task = raw.get("task", {}).get("name")
        if task is not None and not raw.get("stages"):
            found.setdefault(task, name)
    return found


QUICK = _quick_scenarios()


def test_every_task_has_a_quick_scenario():
    assert set(TASKS) <= set(QUICK), f"tasks without a scenario with [profile.quick]: {sorted(set(TASKS) - set(QUICK))}"


@pytest.mark.parametrize("task_name", sorted(TASKS))
def test_one_compiled_generation_and_no_recompile(task_name):
    exp = experiment.build(config.load(QUICK[task_name], profile="quick", overrides=["chunk=1"]))
    trainer = exp.trainer
    state = trainer.init(jax.random.key(0))
    state, first = trainer.run(state, 1)
    state, second = trainer.run(state, 1)  # the same executable
    assert trainer.compiled_chunks == 1 and trainer.trace_count == 1
    assert int(state.generation) == 2 and int(state.evaluations) == 2 * exp.strategy.evals_per_generation
    for hist in (first, second):
        assert np.isfinite(hist["fitness_best"]).all()
        assert hist["n_nonfinite"][0] == 0
