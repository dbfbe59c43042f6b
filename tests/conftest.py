import functools
import os
import shutil
import tempfile

# Tests run on the CPU, single-threaded XLA where it matters for determinism.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# The project's own persistent compilation cache stays off in tests: nothing is written under
# ~/.cache (tests/test_xla_cache.py tests that cache itself). The session cache below is a
# fresh folder per test session instead.
os.environ.setdefault("EVOJAX_SWARM_CACHE", "0")
# The suite's cost is XLA's CPU compiles (two thirds of it); LLVM at -O1 instead of -O2 takes
# a quarter to a third off each, and every bit-exact comparison of the suite holds at -O1 as
# at -O2 (both were run). -O0 would halve the compiles but changes results by an ulp and
# slows the longer runs several times. A level set by the caller is kept.
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=1").strip()

import jax  # noqa: E402
import pytest  # noqa: E402

from evojax_swarm import STRATEGIES, experiment  # noqa: E402

STRATEGY_NAMES = sorted(STRATEGIES)


def pytest_configure(config):
    """One JAX persistent compilation cache for the whole test session, in a fresh folder.

    Tests (and pytest-xdist workers) that compile the same program -- a task's quick-profile
    generation built by several test modules -- compile it once and load it after. The
    in-memory counts the compile-count tests assert (``_cache_size``, trace counts) are the
    same with or without it: a program loaded from this cache is still traced and lowered.
    """
    workerinput = getattr(config, "workerinput", None)
    if workerinput is not None:  # an xdist worker: the controller's folder
        folder = workerinput["evojax_swarm_xla_cache"]
    else:  # the controller, or a run without xdist
        folder = tempfile.mkdtemp(prefix="evojax_swarm_test_xla_cache_")
        config._evojax_swarm_xla_cache = folder
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


#: the registry-driven runs (every study's quick profile, every task's compiled generation) are
#: the suite's longest single tests: handed out first, so that no worker starts one at the end
_LONG_FIRST = ("test_quick_profile_runs_and_writes_every_claim", "test_one_compiled_generation_and_no_recompile",
               "test_padded_run_matches_one_device", "test_sharded_population_matches_one_device")


def pytest_collection_modifyitems(config, items):
    items.sort(key=lambda item: getattr(item, "originalname", item.name) not in _LONG_FIRST)  # stable


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    """xdist: every worker gets the controller's cache folder."""
    node.workerinput["evojax_swarm_xla_cache"] = node.config._evojax_swarm_xla_cache


def pytest_unconfigure(config):
    folder = getattr(config, "_evojax_swarm_xla_cache", None)
    if folder is not None:
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(params=STRATEGY_NAMES)
def strategy_name(request):
    return request.param


@pytest.fixture(scope="session")
def quick_experiment():
    """``quick_experiment(scenario, *overrides)``: the shipped scenario under its quick profile,
    built once per session and worker. Tests that run the same quick experiment share its
    trainer, so its generation is traced and compiled once (tests/test_tasks.py and
    tests/test_ant_aggregation.py share the ants'; both run on one xdist worker)."""

    @functools.lru_cache(maxsize=None)
    def build(name: str, *overrides: str) -> experiment.Experiment:
        return experiment.build(experiment.load_scenario(name, profile="quick", overrides=list(overrides)))

    return build
