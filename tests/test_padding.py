"""Any population on any device count: teams that do not divide over the devices are padded.

One subprocess with 4 forced host devices runs every case (meshes over 3 and over 4 of
them, and the one-device reference on the first), so the jax start-up is paid once;
the tests below read its results.
"""

import json
import os
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.xdist_group("padding")  # the module fixture runs once

PADDING_SCRIPT = textwrap.dedent(
    """
    import json, warnings
    import jax, jax.numpy as jnp, numpy as np
    from evojax_swarm import Trainer, make_strategy, make_task
    from evojax_swarm.tasks.base import Evaluation, Evaluator
    from evojax_swarm.trainer import PaddingWarning
    assert len(jax.devices()) == 4, jax.devices()
    warnings.simplefilter("always")  # the trainer itself must say it only once
    seen = []
    def trainer(devices, **kw):
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            t = Trainer(devices=devices, **kw)
        seen.extend(str(x.message) for x in w if issubclass(x.category, PaddingWarning))
        return t

    out = {"cases": {}}
    parents = {20: 4, 21: 3, 100: 4}
    # the padding is the trainer's, whatever the strategy: the GA at every size, PSO at the odd one
    for name, pops in (("ga", (20, 21, 100)), ("pso", (21,))):
        for pop in pops:
            kw = {"n_parents": parents[pop]} if name == "ga" else {}
            runs = {}
            for n in (1, 3, 4):
                s = make_strategy(name, dim=4, pop_size=pop, **kw)
                t = trainer(jax.devices()[:n], strategy=s, task=make_task("rastrigin", dim=4, noise_std=0.3),
                            n_trials=2, chunk=2)
                st, h = t.run(t.init(jax.random.key(3)), 4)   # two chunk calls
                theta, best = t.best(st)
                runs[n] = dict(h=h, theta=theta, best=best, padded=t.n_teams_padded, compiles=t.compiled_chunks,
                               evaluations=int(st.evaluations), episodes=int(st.episodes))
            ref = runs[1]
            for n in (3, 4):
                r = runs[n]
                rel = {k: float(np.max(np.abs(r["h"][k] - ref["h"][k]) / (1.0 + np.abs(ref["h"][k]))))
                       for k in ref["h"]}
                out["cases"][f"{n}-{name}-{pop}"] = dict(
                    padded=r["padded"], compiles=r["compiles"], keys=sorted(r["h"]) == sorted(ref["h"]),
                    max_rel=max(rel.values()), worst=max(rel, key=rel.get),
                    counters=[r["evaluations"], r["episodes"]] == [ref["evaluations"], ref["episodes"]],
                    counters_hist=bool(np.array_equal(r["h"]["evaluations"], ref["h"]["evaluations"])
                                       and np.array_equal(r["h"]["episodes"], ref["h"]["episodes"])),
                    theta=float(np.max(np.abs(r["theta"] - ref["theta"]))), best=abs(r["best"] - ref["best"]),
                    bit_exact=all(np.array_equal(r["h"][k], ref["h"][k]) for k in ref["h"]))

    # Padded rows are copies of team 0: give team 0 a NaN and a huge component, and a
    # counted copy would show in n_nonfinite, in the mean and in the best.
    class Marked(Evaluator):
        dim = 2
        team_size = 1
        def evaluate(self, key, thetas):
            first = thetas[0, 0] == thetas[0, 1]   # team 0 is made with theta[0] == theta[1]
            f = jnp.where(first, jnp.nan, thetas[:, 0])
            return Evaluation(fitness=f, components={"mark": jnp.where(first, 1e6, 0.0) + 0 * thetas[:, 0]})
    thetas = jax.random.normal(jax.random.key(0), (21, 2)).at[0, 1].set(0.0).at[0, 0].set(0.0)
    evals = {}
    for n in (1, 3, 4):
        t = trainer(jax.devices()[:n], strategy=make_strategy("pso", dim=2, pop_size=21), task=Marked())
        f, comps, _ = jax.jit(t.evaluate)(jax.random.key(1), thetas)
        evals[n] = (np.asarray(f), np.asarray(comps["mark"]))
    out["marked"] = {n: dict(shape=list(evals[n][0].shape),
                             fitness_equal=bool(np.array_equal(evals[n][0], evals[1][0], equal_nan=True)),
                             marks=float(evals[n][1].sum())) for n in (3, 4)}
    out["warnings"] = seen
    print(json.dumps(out))
    """
)


#: LLVM at -O0 without its expensive passes: the subprocess's programs compile in about half
#: the time; every comparison below is between device counts under the same flags
FAST_COMPILE_FLAGS = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"


@pytest.fixture(scope="module")
def padded():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4 " + FAST_COMPILE_FLAGS, JAX_PLATFORMS="cpu")
    proc = subprocess.run([sys.executable, "-c", PADDING_SCRIPT], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


PADDED_TEAMS = {(3, 20): 21, (3, 21): 21, (3, 100): 102, (4, 20): 20, (4, 21): 24, (4, 100): 100}


@pytest.mark.parametrize("devices", [3, 4])
@pytest.mark.parametrize(("strategy", "pop"), [("ga", 20), ("ga", 21), ("ga", 100), ("pso", 21)])
def test_padded_run_matches_one_device(padded, devices, strategy, pop):
    case = padded["cases"][f"{devices}-{strategy}-{pop}"]
    assert case["padded"] == PADDED_TEAMS[devices, pop]  # sharded, never the one-device fallback
    assert case["compiles"] == 1  # two chunk calls, one executable
    assert case["keys"] and case["counters"] and case["counters_hist"]  # evaluations, episodes: the real rows only
    # the evaluation is partitioned, so XLA may round the last bit differently; nothing more
    assert case["max_rel"] < 1e-5, case
    assert case["theta"] < 1e-5 and case["best"] < 1e-4, case


@pytest.mark.parametrize("devices", ["3", "4"])
def test_padded_teams_are_never_counted(padded, devices):
    marked = padded["marked"][devices]
    assert marked["shape"] == [21]  # fitness of the real rows only, before tell
    assert marked["fitness_equal"]  # bit-identical to one device, NaN of team 0 included
    assert marked["marks"] == 1e6  # team 0's component once, not once per padded copy


def test_padding_is_said_once(padded):
    # sizes that pad: 20/3, 21/4, 100/3 (21/4 for ga and pso: same size, said once) and 21/4 again (Marked)
    assert len(padded["warnings"]) == 3, padded["warnings"]
    assert any("21 teams do not divide over 4 devices: padding to 24" in w for w in padded["warnings"])
