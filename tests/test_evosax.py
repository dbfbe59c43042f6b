"""evosax's algorithms through the Strategy contract (evojax_swarm.strategies.evosax_adapter).

Driven by evosax's own registry: an algorithm evosax adds is tested by being there.
"""

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

evosax = pytest.importorskip("evosax")

from evojax_swarm import STRATEGIES, Trainer, cli, config, experiment, make_strategy, make_task  # noqa: E402
from evojax_swarm.io import checkpoint  # noqa: E402
from evojax_swarm.registry import Registry  # noqa: E402
from evojax_swarm.strategies import evosax_adapter  # noqa: E402
from evojax_swarm.tasks.base import Evaluation, Evaluator  # noqa: E402
from evojax_swarm.tasks.functions import sphere  # noqa: E402

# evosax's names, not resolved at collection: resolving would add them to STRATEGIES,
# which the registry-driven tests of our own strategies iterate.
ALGORITHMS = evosax_adapter.algorithm_names()
# 5, not 3: evosax's own LM_MA_ES diverges to NaN on a 3-d sphere within 3 generations
DIM, POP = 5, 8


@pytest.fixture(scope="module", autouse=True)
def _quick_compiles():
    """XLA's optimizations off: the compile of 37 algorithms is this module's cost, and
    these tests check the contract, not speed. Restored for the modules that follow."""
    before = jax.config.read("jax_disable_most_optimizations")
    jax.config.update("jax_disable_most_optimizations", True)
    yield
    jax.config.update("jax_disable_most_optimizations", before)


# One algorithm of each kind the adapter treats apart (a distribution with a centre, CMA's
# derived weights, a population told at init, Stein-variational sub-populations, a schedule over
# the run's generations, a sampler from the box) runs in the fast suite; every other algorithm of
# evosax's registry with -m extended, which CI runs after the fast suite (.ci/run): 37 compiles
# are ~85 s of CPU.
FAST = {"Open_ES", "CMA_ES", "SimpleGA", "PSO", "DifferentialEvolution", "SV_Open_ES", "DiffusionEvolution",
        "RandomSearch"}
EVERY = [a if a in FAST else pytest.param(a, marks=[pytest.mark.slow, pytest.mark.extended]) for a in ALGORITHMS]


@pytest.mark.parametrize("algorithm", EVERY)
def test_every_algorithm_runs_three_generations_compiled_once(algorithm):
    strategy = make_strategy(f"evosax:{algorithm}", dim=DIM, pop_size=POP)
    assert strategy.name == f"evosax:{algorithm}"
    trainer = Trainer(strategy, make_task("sphere", dim=DIM), chunk=3)
    state, hist = trainer.run(trainer.init(jax.random.key(0)), 3)
    assert trainer.trace_count == 1 and trainer.compiled_chunks == 1
    assert list(hist["generation"]) == [1, 2, 3] and int(state.evaluations) == 3 * POP
    for k, v in hist.items():
        assert np.all(np.isfinite(v)), k
    theta, best = trainer.best(state)
    # the reported best is the best candidate evaluated (maximized: sphere's sign flipped)
    assert best == pytest.approx(float(np.max(hist["fitness_best"])))
    assert best == pytest.approx(-float(sphere(jnp.asarray(theta))), rel=1e-5)
    # the search state is finite (not every leaf: GuidedES keeps NaN as "no gradient given")
    astate = state.strategy_state.algorithm
    search = astate.population if strategy.population_based else astate.mean
    assert np.all(np.isfinite(np.asarray(search)))


class _Poisoned(Evaluator):
    """Sphere, but NaN / +inf for a third of the candidates (a diverging simulation)."""

    @property
    def dim(self):
        return DIM

    def evaluate(self, key, thetas):
        f = -sphere(thetas)
        u = jax.random.uniform(key, f.shape)
        return Evaluation(fitness=jnp.where(u < 0.2, jnp.nan, jnp.where(u < 0.33, jnp.inf, f)), components={})


def test_failures_are_told_as_the_worst_finite_score():
    told = evosax_adapter._minimized(jnp.array([-1.0, -jnp.inf, -3.0, 2.0]))
    np.testing.assert_array_equal(told, [1.0, 3.0, 3.0, -2.0])  # evosax minimizes
    np.testing.assert_array_equal(evosax_adapter._minimized(jnp.full(3, -jnp.inf)), [0.0, 0.0, 0.0])


@pytest.mark.parametrize("algorithm", ["ARS", "SimpleGA"])  # raw-fitness gradient; population-based
def test_nonfinite_fitness_never_becomes_best_nor_poisons_the_state(algorithm):
    trainer = Trainer(make_strategy(f"evosax:{algorithm}", dim=DIM, pop_size=POP), _Poisoned(), chunk=6)
    state, hist = trainer.run(trainer.init(jax.random.key(2)), 6)
    assert hist["n_nonfinite"].sum() > 0
    theta, best = trainer.best(state)
    assert np.isfinite(best) and best <= 0.0 and np.all(np.isfinite(theta))
    assert best == pytest.approx(-float(sphere(jnp.asarray(theta))), rel=1e-5)
    astate = state.strategy_state.algorithm
    search = astate.population if trainer.strategy.population_based else astate.mean
    assert np.all(np.isfinite(np.asarray(search)))


def test_open_es_equals_a_plain_evosax_loop():
    """Same keys, same initial state, evosax told sphere where we maximize -sphere."""
    from evosax.algorithms import Open_ES

    import optax

    strategy = make_strategy("evosax:Open_ES", dim=5, pop_size=10)
    params = strategy.Params(std=0.3, learning_rate=0.05)
    ours = strategy.init(jax.random.key(1), params)
    es = Open_ES(population_size=10, solution=jnp.zeros(5), optimizer=optax.sgd(0.05),
                 std_schedule=optax.constant_schedule(0.3))  # fmt: skip
    plain, eparams = ours.algorithm, es.default_params
    ask, tell = jax.jit(strategy.ask), jax.jit(strategy.tell)
    for key in jax.random.split(jax.random.key(2), 4):
        k_ask, k_tell = jax.random.split(key)
        genomes, ours = ask(k_ask, ours, params)
        population, plain = es.ask(k_ask, plain, eparams)
        np.testing.assert_array_equal(genomes, population)
        ours, _ = tell(k_tell, genomes, -sphere(genomes), ours, params)
        plain, _ = es.tell(k_tell, population, sphere(population), plain, eparams)
        np.testing.assert_array_equal(ours.algorithm.mean, plain.mean)
    assert not np.allclose(ours.algorithm.mean, strategy.init(jax.random.key(1), params).algorithm.mean)
    np.testing.assert_array_equal(strategy.center(ours), plain.mean)
    assert float(ours.best_fitness) == -float(plain.best_fitness)
    np.testing.assert_array_equal(ours.best_theta, plain.best_solution)


@pytest.mark.parametrize("algorithm", ["Open_ES", "PSO"])
def test_params_are_traced_a_sweep_is_a_vmap(algorithm):
    """Stacked params under vmap give each value's own run (the schedule and the optimizer
    of Open_ES are rebuilt from traced numbers; PSO's first tell builds evosax's state)."""
    strategy = make_strategy(f"evosax:{algorithm}", dim=DIM, pop_size=POP)
    field = {"Open_ES": "learning_rate", "PSO": "inertia_coeff"}[algorithm]
    values = [0.1, 0.9]
    trainer = Trainer(strategy, make_task("sphere", dim=DIM))
    state = trainer.init(jax.random.key(0))

    def three(p):
        s = state
        for _ in range(3):
            s, _ = trainer._generation(s, p)
        return s.strategy_state.best_theta, s.strategy_state.algorithm

    points = [strategy.Params(**{field: v}) for v in values]
    stacked = jax.tree.map(lambda *x: jnp.stack([jnp.asarray(y) for y in x]), *points)
    swept = jax.jit(jax.vmap(three))(stacked)
    for i, v in enumerate(values):
        one = jax.jit(three)(strategy.Params(**{field: v}))
        for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(swept)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b)[i], rtol=1e-5, atol=1e-6)
    moved = swept[1].mean if algorithm == "Open_ES" else swept[1].population
    assert not np.allclose(moved[0], moved[1]), "the two values gave the same run"


@pytest.mark.parametrize("algorithm", ["RandomSearch", "SimpleGA", "CMA_ES"])
def test_the_initial_box_is_a_traced_param(algorithm):
    """init_min/init_max bound the first candidates: the initial population (population-based),
    the initial mean (distribution-based), every sample (RandomSearch)."""
    strategy = make_strategy(f"evosax:{algorithm}", dim=DIM, pop_size=POP)
    params = strategy.Params(init_min=2.0, init_max=3.0)
    state = strategy.init(jax.random.key(0), params)
    genomes, state = strategy.ask(jax.random.key(1), state, params)
    first = np.asarray(strategy.center(state) if algorithm == "CMA_ES" else genomes)
    assert np.all((first >= 2.0) & (first <= 3.0)), first


def test_structure_maps_onto_evosax_constructor_arguments():
    strategy = make_strategy("evosax:Open_ES", dim=DIM, pop_size=POP, use_antithetic_sampling=False)
    assert strategy.use_antithetic_sampling is False and "use_antithetic_sampling" not in strategy.Params.__annotations__
    assert "std" in strategy.Params.__annotations__ and "learning_rate" in strategy.Params.__annotations__
    # CMA-ES's weights and learning rates follow from the structure: not tunable on their own
    cma = STRATEGIES.lookup("evosax:CMA_ES")
    assert {"std_init", "c_mean"} <= set(cma.Params.__annotations__)
    assert not {"weights", "mu_eff", "c_1", "c_mu"} & set(cma.Params.__annotations__)
    with pytest.raises(ValueError, match="evosax ARS: Population size must be even"):
        make_strategy("evosax:ARS", dim=DIM, pop_size=7)


@pytest.mark.parametrize("algorithm", sorted(evosax_adapter.OPTIMIZERS))
def test_rebuilt_optimizers_equal_evosax_defaults(algorithm):
    """The traced optimizer at its default numbers updates as evosax's default one does."""
    import inspect

    default = inspect.signature(evosax.algorithms.algorithms[algorithm].__init__).parameters["optimizer"].default
    factory, numbers = evosax_adapter.OPTIMIZERS[algorithm]
    ours = factory(**numbers)
    x = jnp.linspace(-1.0, 1.0, 4)
    s_ref, s_ours = default.init(x), ours.init(x)
    for g in (jnp.array([0.3, -2.0, 0.0, 1.0]), jnp.array([-1.0, 0.5, 4.0, 0.2]), jnp.ones(4)):
        u_ref, s_ref = default.update(g, s_ref, x)
        u_ours, s_ours = ours.update(g, s_ours, x)
        np.testing.assert_allclose(u_ours, u_ref, rtol=1e-6)


SCENARIO = """
description = "CMA-ES from evosax on a 4-d sphere"
seed = 3
generations = 4
chunk = 2
checkpoint_every = 2
replications = 2

[task]
name = "sphere"
dim = 4

[strategy]
name = "evosax:CMA_ES"
pop_size = 8
std_init = 0.5

[post]
episodes = 2
genome = "center"
"""


def test_scenario_runs_through_the_cli_and_resumes_bit_identically(tmp_path):
    path = tmp_path / "cma.toml"
    path.write_text(SCENARIO)
    exp = experiment.build(config.load(str(path)))
    assert exp.strategy.name == "evosax:CMA_ES" and exp.strategy.pop_size == 8
    assert float(exp.trainer.params.std_init) == 0.5
    full, part = tmp_path / "full", tmp_path / "part"
    assert cli.main(["run", str(path), "--out", str(full), "--quiet"]) == 0
    assert cli.main(["run", str(path), "--out", str(part), "--set", "generations=2", "--quiet"]) == 0
    assert cli.main(["run", "--resume", str(part), "--set", "generations=4", "--quiet"]) == 0
    assert (part / "metrics.jsonl").read_bytes() == (full / "metrics.jsonl").read_bytes()
    a, b = np.load(checkpoint.latest(full / "checkpoints")), np.load(checkpoint.latest(part / "checkpoints"))
    assert sorted(a.files) == sorted(b.files)
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    # the resolved config names the algorithm and every tunable number, and is a scenario itself
    resolved = experiment.build(config.load(str(full / "config.toml")))
    assert resolved.config["strategy"]["name"] == "evosax:CMA_ES"
    assert resolved.config["strategy"]["std_init"] == 0.5 and "c_mean" in resolved.config["strategy"]
    # post-evaluated: CMA-ES's mean, one per replication
    center = np.load(full / "post_genome.npy")
    assert center.shape == (2, 4) and np.all(np.isfinite(center))


def test_unknown_algorithm_is_one_line_naming_evosax_names(tmp_path, capsys):
    with pytest.raises(LookupError) as e:
        STRATEGIES.lookup("evosax:CMA_EZ")
    message = str(e.value)
    assert "\n" not in message and "'CMA_EZ'" in message and "CMA_ES" in message and "Open_ES" in message
    path = tmp_path / "cma.toml"
    path.write_text(SCENARIO)
    code = cli.main(["run", str(path), "--set", "strategy.name=evosax:CMA_EZ", "--out", str(tmp_path / "x"),
                     "--quiet"])  # fmt: skip
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and "CMA_EZ" in lines[0], lines


def test_missing_evosax_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "evosax", None)  # an import of evosax now fails
    monkeypatch.setitem(sys.modules, "evosax.algorithms", None)
    registry = Registry("strategy")
    registry.register_namespace("evosax", evosax_adapter.resolve)
    with pytest.raises(LookupError) as e:
        registry.lookup("evosax:CMA_ES")
    assert str(e.value) == "strategy 'evosax:CMA_ES' needs evosax: pip install 'evojax_swarm[evosax]'"
    assert "evosax:CMA_ES" not in registry


def test_package_import_does_not_import_evosax():
    code = "import sys, evojax_swarm; assert 'evosax' not in sys.modules; print('ok')"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={"JAX_PLATFORMS": "cpu", "PATH": ""})  # fmt: skip
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-2000:]
