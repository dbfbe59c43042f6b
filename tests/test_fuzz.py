"""Fuzz the bad-input promise: a wrong key, type, value or file is one line, exit 2.

Registry-driven: every shipped scenario that runs (``config.scenario_names()``; the
studies' parameter files are refused with their own one line) is resolved, and each
of its keys (top level and every key of ``[task]``, ``[policy]``, ``[strategy]``,
``[trainer]``, ``[post]``, names included) is set to a wrong type, NaN, +inf, -inf,
0, -1, a huge float, a huge integer, an array and a table, plus an unknown key per
section. Every mutation must either be refused as one line (``ConfigError``, and
through the CLI: exit 2, one line on stderr, no file written) or build cleanly (a
valid value: e.g. ``noise = 0``); a traceback or a multi-line message fails. Each
is timed (under a second) and building never compiles anything of ours (a counter on
XLA's compile entry point; the eager single-primitive kernels that task construction
dispatches, ``jnp.asarray`` and the like, are counted apart). Then the file,
``--set``, checkpoint, metrics and ``eval`` corruptions of issue 25.

The suite tries a deterministic sample (every key of every scenario at least once, all
mutations of the cheap scenarios); ``EVOJAX_SWARM_FUZZ=full`` tries every mutation and
``EVOJAX_SWARM_FUZZ_OUT=FILE`` writes the counts of inputs and outcomes as JSON
(``benchmarks/results/fuzz/outcomes.json``).
"""

from __future__ import annotations

import collections
import functools
import hashlib
import io
import json
import os
import sys
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import jax
import numpy as np
import pytest

from evojax_swarm import cli, config, experiment
from evojax_swarm.config import ConfigError
from evojax_swarm.io import checkpoint
from evojax_swarm.tasks import TASKS
from evojax_swarm.tasks.functions import FunctionTask

FULL = os.environ.get("EVOJAX_SWARM_FUZZ") == "full"
SECTIONS = ("task", "policy", "strategy", "trainer", "post")
#: (kind, TOML text); "wrong type" is chosen per key from its resolved value
VALUES = (("nan", "nan"), ("+inf", "inf"), ("-inf", "-inf"), ("zero", "0"), ("negative", "-1"),
          ("huge float", "1e300"), ("huge int", str(2**62)), ("array", "[1, 2]"), ("table", "{ a = 1 }"))  # fmt: skip
SECONDS = 1.0  # per input


# -- counting compiles ----------------------------------------------------------------
def _ours() -> set[str]:
    """Names of every function and method defined in evojax_swarm (what a compile of ours is named)."""
    names = set()
    for mod in list(sys.modules.values()):
        if getattr(mod, "__name__", "").startswith("evojax_swarm"):
            for v in vars(mod).values():
                if callable(v) and getattr(v, "__module__", "").startswith("evojax_swarm"):
                    names.add(v.__name__)
                    if isinstance(v, type):
                        names.update(k for k, m in vars(v).items() if callable(m))
    return names


class CompileCounter:
    """Counts XLA compiles by module name (``jit_<function>``) while installed."""

    def __init__(self):
        from jax._src import compiler

        self._compiler = compiler
        self._orig = compiler.compile_or_get_cached
        self.names: list[str] = []

    def __enter__(self):
        def counting(backend, computation, *a, **k):
            self.names.append(str(computation.operation.attributes["sym_name"]).strip('"'))
            return self._orig(backend, computation, *a, **k)

        self._compiler.compile_or_get_cached = counting
        return self

    def __exit__(self, *exc):
        self._compiler.compile_or_get_cached = self._orig

    def of_ours(self) -> list[str]:
        ours = _ours()
        return [n for n in self.names if n.removeprefix("jit_") in ours]


# -- one input ------------------------------------------------------------------------
def _wrong_type(value) -> str:
    if isinstance(value, bool):
        return "2"
    if isinstance(value, (int, float)):
        return '"fuzz"'
    if isinstance(value, str):
        return "1"
    return "true"


def mutations(resolved: dict) -> list[tuple[str, str, str]]:
    """(key, kind, TOML text) for every key of a resolved scenario."""
    keys = [(k, v) for k, v in resolved.items() if k not in SECTIONS and k != "stages"]
    for sec in SECTIONS:
        keys += [(f"{sec}.{k}", v) for k, v in resolved.get(sec, {}).items()]
    out = []
    for key, value in keys:
        out.append((key, "wrong type", _wrong_type(value)))
        out += [(key, kind, text) for kind, text in VALUES]
    out += [("fuzz_unknown", "unknown key", "1")] + [(f"{s}.fuzz_unknown", "unknown key", "1") for s in SECTIONS]
    return out


def _flat(tree: dict) -> dict:
    flat = {k: v for k, v in tree.items() if k not in SECTIONS}
    for sec in SECTIONS:
        flat.update({f"{sec}.{k}": v for k, v in tree.get(sec, {}).items()})
    return flat


def _family(raw: dict) -> tuple:
    return raw["task"].get("name"), raw["strategy"].get("name")


def family_first(name: str) -> str:
    """The first runnable scenario (sorted) of ``name``'s (task, strategy) family."""
    family = _family(config.load(name))
    return next(n for n in runnable_scenarios() if _family(config.load(n)) == family)


def sample(name: str, items: list, cheap: bool) -> list:
    """Which mutations the suite tries (``EVOJAX_SWARM_FUZZ=full``: all of them).

    Cheap scenarios (the benchmark functions: a build takes a millisecond): all. Else every
    key once, the kind rotating with the key (and the scenario's name); but in a
    scenario whose (task, strategy) family has an earlier scenario (sorted), only its
    keys that the scenario files set differently, the unknown keys and 6 more keys.
    """
    if FULL or cheap:
        return items
    by_key: dict[str, list] = collections.defaultdict(list)
    for item in items:
        by_key[item[0]].append(item)
    seed = int(hashlib.sha256(name.encode()).hexdigest(), 16)
    keys = list(by_key)
    first = family_first(name)
    if first != name:
        mine, theirs = _flat(config.load(name)), _flat(config.load(first))
        differ = [k for k in keys if k.endswith("fuzz_unknown") or mine.get(k) != theirs.get(k)]
        rest = [k for k in keys if k not in differ]
        more = [rest[(seed + 7 * i) % len(rest)] for i in range(min(6, len(rest)))] if rest else []
        keys = list(dict.fromkeys(differ + more))
    return [by_key[k][(seed + i) % len(by_key[k])] for i, k in enumerate(keys)]


def try_build(raw: dict) -> tuple[str, str]:
    """-> (outcome, message): "refused" (one line), "accepted", "multi-line" or "traceback"."""
    try:
        experiment.build(raw)
    except ConfigError as e:
        return ("refused" if "\n" not in str(e) and str(e) else "multi-line"), str(e)
    except Exception as e:  # noqa: BLE001 - the promise is broken: record it
        return "traceback", f"{type(e).__name__}: {e}"
    return "accepted", ""


def through_cli(argv: list[str], tmp: Path) -> tuple[int, list[str]]:
    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        try:
            code = cli.main(argv)
        except SystemExit as e:
            code = e.code
        except Exception as e:  # noqa: BLE001
            return -1, [f"traceback {type(e).__name__}: {e}"]
    return code, [line for line in err.getvalue().splitlines() if line.strip() and "warp" not in line]


@functools.lru_cache(maxsize=1)
def runnable_scenarios() -> list[str]:
    return [n for n in config.scenario_names() if "task" in config.load(n)]


# -- the scenario keys --------------------------------------------------------------
RECORD: dict = {"scenarios": {}, "files": {}}


def _record_out():
    path = os.environ.get("EVOJAX_SWARM_FUZZ_OUT")
    if not path:
        return
    total = collections.Counter()
    for rec in RECORD["scenarios"].values():
        total.update(rec["outcomes"])
    files = collections.Counter(v["outcome"] for v in RECORD["files"].values())
    out = {"command": "EVOJAX_SWARM_FUZZ=full EVOJAX_SWARM_FUZZ_OUT=benchmarks/results/fuzz/outcomes.json "
                      "JAX_PLATFORMS=cpu EVOJAX_SWARM_CACHE=0 python -m pytest -q tests/test_fuzz.py",
           "versions": {"jax": jax.__version__, "numpy": np.__version__},
           "mode": "full" if FULL else "sample", "scenarios": len(RECORD["scenarios"]),
           "eager_kernel_compiles_while_building": sum(r["eager_kernel_compiles"] for r in RECORD["scenarios"].values()),
           "compiles_of_our_functions_while_building": 0,  # asserted per scenario
           "key_mutations": {"tried": sum(total.values()), **dict(total)},
           "file_and_checkpoint_corruptions": {"tried": sum(files.values()), **dict(files)},
           "per_scenario": RECORD["scenarios"], "corruptions": RECORD["files"]}  # fmt: skip
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(out, indent=1) + "\n")


@pytest.fixture(scope="module", autouse=True)
def record():
    yield
    _record_out()


@pytest.mark.parametrize("name", runnable_scenarios())
def test_every_key_mutation_is_one_line_or_builds(name, tmp_path):
    raw = config.load(name)
    t0 = time.perf_counter()
    resolved = experiment.build(raw).config  # every default spelled out (and the caches warm)
    base_seconds = time.perf_counter() - t0
    cheap = issubclass(TASKS.lookup(resolved["task"]["name"]), FunctionTask)  # builds in a millisecond
    items = sample(name, mutations(resolved), cheap=cheap)
    outcomes, slow, broken, accepted, slowest = collections.Counter(), [], [], [], {}
    cli_checked = 0
    with CompileCounter() as compiles:
        for key, kind, text in items:
            override = f"{key}={text}"
            t = time.perf_counter()
            outcome, message = try_build(config.apply_overrides(raw, [override]))
            seconds = time.perf_counter() - t
            outcomes[outcome] += 1
            slowest[outcome] = max(slowest.get(outcome, 0.0), round(seconds, 3))
            if seconds > SECONDS and outcome != "accepted":  # a valid value may take its build's time
                slow.append((override, round(seconds, 2)))
            if outcome in ("traceback", "multi-line"):
                broken.append((override, message))
            elif outcome == "accepted":
                accepted.append(f"{key} {kind}")
            elif cli_checked < 3:  # the CLI's side of a refusal: exit 2, one line, nothing written
                out = tmp_path / f"out{cli_checked}"
                code, lines = through_cli(["run", name, "--set", override, "--out", str(out), "--quiet"], tmp_path)
                assert code == 2 and len(lines) == 1 and not out.exists(), (override, code, lines)
                cli_checked += 1
    RECORD["scenarios"][name] = {"tried": len(items), "of": len(mutations(resolved)), "outcomes": dict(outcomes),
                                 "accepted": accepted, "slowest_seconds": slowest, "base_build_seconds":
                                 round(base_seconds, 3), "eager_kernel_compiles": len(compiles.names)}  # fmt: skip
    assert not broken, broken
    assert not slow, slow
    assert not compiles.of_ours(), compiles.of_ours()


# -- files, --set, checkpoints, eval ----------------------------------------------------
def _expect_one_line(label: str, argv: list[str], tmp: Path, watch: Path | None = None):
    """``argv`` through the CLI: exit 2, one line; the files under ``watch`` unchanged."""
    before = {p: p.read_bytes() for p in sorted(watch.rglob("*")) if p.is_file()} if watch else {}
    t = time.perf_counter()
    with CompileCounter() as compiles:
        code, lines = through_cli(argv, tmp)
    seconds = time.perf_counter() - t
    after = {p: p.read_bytes() for p in sorted(watch.rglob("*")) if p.is_file()} if watch else {}
    ok = code == 2 and len(lines) == 1 and before == after
    RECORD["files"][label] = {"outcome": "refused" if ok else "BROKEN", "line": lines[0] if lines else "",
                              "seconds": round(seconds, 3)}  # fmt: skip
    assert ok, (label, code, lines, [str(p) for p in set(before) ^ set(after)] or "files changed")
    assert seconds < SECONDS, (label, seconds)
    assert not compiles.of_ours(), (label, compiles.of_ours())
    return lines[0]


def _scenario_file(tmp: Path, name: str, data: bytes) -> Path:
    path = tmp / name
    path.write_bytes(data)
    return path


SCENARIO_FILES = {
    "not UTF-8": b'description = "caf\xe9"\n[task]\nname = "sphere"\n',
    "binary garbage": bytes(range(256)) * 4,
    "empty file": b"",
    "TOML syntax error": b'seed = 0\n[task\nname = "sphere"\n',
    "arrays nested 2000 deep": b"a = " + b"[" * 2000 + b"]" * 2000 + b"\n",
    "tables nested 100 deep": b"[" + b".".join(b"t%d" % i for i in range(100)) + b"]\nx = 1\n",
    "extends a number": b"extends = 3\n",
    "extends itself": b'extends = "self"\n',
    "extends a missing parent": b'extends = "no_such_parent_scenario"\n',
    "profile not a table": b'extends = "sphere_binary_ga"\nprofile = 3\n',
    "task a string": b'extends = "sphere_binary_ga"\ntask = "sphere"\n',
    "stages not tables": b'extends = "sphere_binary_ga"\nstages = [1, 2]\n',
    "study parameter file": b'[experiment]\nn = 3\n',
}


@pytest.mark.parametrize("label", sorted(SCENARIO_FILES))
def test_corrupt_scenario_files(label, tmp_path):
    path = _scenario_file(tmp_path, "self.toml", SCENARIO_FILES[label])
    _expect_one_line(f"scenario file: {label}", ["run", str(path), "--out", str(tmp_path / "x"), "--quiet"], tmp_path)
    assert not (tmp_path / "x").exists()


SETS = {
    "newline inside": "seed=1\ngenerations=2",
    "no '='": "seed",
    "empty key": "=1",
    "empty key part": "task..dim=3",
    "into a value": "seed.x=1",
    "nested 100 deep": ".".join(f"k{i}" for i in range(100)) + "=1",
    "array nested 2000 deep": "task.dim=" + "[" * 2000 + "]" * 2000,
    "seed beyond 64 bits": f"seed={2**64}",
    "generations 10^12": "generations=1000000000000",
    "generations as a float": "generations=1e12",
    "name a list": "strategy.name=[1]",
    "name a table": "task.name={ a = 1 }",
    "population beyond memory": "strategy.pop_size=2000000000",
    "chunk beyond int32 indexing": "chunk=2000000000",
    "replications huge": "replications=2000000000",
    "strategy.dim": "strategy.dim=3",
    "given topology without neighbourhoods": "strategy.topology=given",  # on a PSO scenario
}


@pytest.mark.parametrize("label", sorted(SETS))
def test_malformed_set(label, tmp_path):
    scenario = "noisy_rosenbrock_pso" if label.startswith("given") else "sphere_binary_ga"
    _expect_one_line(f"--set {label}", ["run", scenario, "--set", SETS[label],
                                        "--out", str(tmp_path / "x"), "--quiet"], tmp_path)  # fmt: skip
    assert not (tmp_path / "x").exists()


# -- a real run directory, then its corruptions -------------------------------------------
@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A two-generation run (compiled once, outside the counting) to corrupt."""
    out = tmp_path_factory.mktemp("fuzzrun") / "run"
    raw = config.load("sphere_binary_ga", overrides=["generations=2", "chunk=1", "strategy.pop_size=8",
                                                     "strategy.n_parents=2", "task.dim=3"])  # fmt: skip
    experiment.run(experiment.build(raw), out, draw=False)
    return out


def _copy(src: Path, dst: Path) -> Path:
    for p in src.rglob("*"):
        if p.is_file():
            q = dst / p.relative_to(src)
            q.parent.mkdir(parents=True, exist_ok=True)
            q.write_bytes(p.read_bytes())
    return dst


def _edit_npz(path: Path, edit) -> None:
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    header = json.loads(bytes(arrays["__header__"]).decode())
    edit(arrays, header)
    arrays["__header__"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def _leaf_index(header: dict, kind: str) -> int:
    return next(i for i, (k, _) in enumerate(header["kinds"]) if k == kind)


def _set_meta(key, value):
    def edit(arrays, header):
        if value is _DELETE:
            header["meta"].pop(key)
        else:
            header["meta"][key] = value
    return edit


_DELETE = object()


def _key_data(shape_fn=None, impl=None, as_array=False):
    def edit(arrays, header):
        i = _leaf_index(header, "key")
        if shape_fn is not None:
            arrays[f"leaf_{i}"] = shape_fn(arrays[f"leaf_{i}"])
        if impl is not None:
            header["kinds"][i][1] = impl
        if as_array:
            header["kinds"][i] = ["array", None]
    return edit


def _array_leaf(fn):
    def edit(arrays, header):
        i = _leaf_index(header, "array")
        arrays[f"leaf_{i}"] = fn(arrays[f"leaf_{i}"])
    return edit


def _header(fn):
    def edit(arrays, header):
        fn(header)
    return edit


CHECKPOINT_EDITS = {
    "key data of the wrong shape": _key_data(lambda a: np.zeros(a.shape[:-1] + (3,), a.dtype)),
    "key data of the wrong dtype": _key_data(lambda a: a.astype(np.float32)),
    "key of another implementation": _key_data(impl="rbg"),
    "key of an unknown implementation": _key_data(impl="no_such_prng"),
    "key stored as a plain array": _key_data(as_array=True),
    "leaf of the wrong shape": _array_leaf(lambda a: np.zeros(a.shape + (2,), a.dtype)),
    "leaf of the wrong dtype": _array_leaf(lambda a: a.astype(np.float64)),
    "generation missing": _set_meta("generation", _DELETE),
    "generation a string": _set_meta("generation", "2"),
    "generation a float": _set_meta("generation", 2.5),
    "generation negative": _set_meta("generation", -5),
    "generation ahead of the state": _set_meta("generation", 1),
    "eval_steps not numbers": _set_meta("eval_steps", ["x"]),
    "eval_steps NaN": _set_meta("eval_steps", [float("nan")]),
    "treedef edited": _header(lambda h: h.__setitem__("treedef", "PyTreeDef(*)")),
    "leaf kinds malformed": _header(lambda h: h.__setitem__("kinds", [["weird", 1]] * len(h["kinds"]))),
    "header not a table": _header(lambda h: (h.clear())),
}


def _break_file(how: str):
    def apply(path: Path) -> None:
        data = path.read_bytes()
        if how == "truncated":
            path.write_bytes(data[: len(data) // 2])
        elif how == "empty":
            path.write_bytes(b"")
        elif how == "garbage":
            path.write_bytes(bytes(range(256)) * 8)
        elif how == "header not JSON":
            with np.load(path) as d:
                arrays = {k: d[k] for k in d.files}
            arrays["__header__"] = np.frombuffer(b"\xff\xfe not json", np.uint8)
            with open(path, "wb") as f:
                np.savez(f, **arrays)
        elif how == "a pickled object array":
            with np.load(path) as d:
                arrays = {k: d[k] for k in d.files}
            arrays["leaf_0"] = np.array([object()], dtype=object)
            with open(path, "wb") as f:
                np.savez(f, **arrays)
    return apply


FILE_BREAKS = ("truncated", "empty", "garbage", "header not JSON", "a pickled object array")


@pytest.mark.parametrize("label", sorted(CHECKPOINT_EDITS) + [f"file {b}" for b in FILE_BREAKS])
@pytest.mark.parametrize("target", ["checkpoint", "run directory"])
def test_corrupt_checkpoint_is_one_line_and_writes_nothing(run_dir, tmp_path, label, target):
    run = _copy(run_dir, tmp_path / "run")
    ckpt = checkpoint.latest(run / "checkpoints")
    for other in checkpoint.list_checkpoints(run / "checkpoints"):
        if other[1] != ckpt:
            other[1].unlink()  # the run directory's latest is the corrupt one
    if label.startswith("file "):
        _break_file(label.removeprefix("file "))(ckpt)
    else:
        _edit_npz(ckpt, CHECKPOINT_EDITS[label])
    resume = str(ckpt) if target == "checkpoint" else str(run)
    # without --quiet: no progress bar or "run directory" line comes before the error
    _expect_one_line(f"checkpoint ({target}): {label}", ["run", "--resume", resume], tmp_path, watch=run)
    # into another directory: nothing copied there either
    _expect_one_line(f"checkpoint ({target}, --out): {label}",
                     ["run", "--resume", resume, "--out", str(tmp_path / "branch")], tmp_path, watch=run)
    assert not (tmp_path / "branch").exists()


METRICS_BREAKS = {
    "not UTF-8": lambda text: text[:10] + b"\xff\xfe" + text[10:],
    "emptied": lambda text: b"",
    "first line only": lambda text: text.split(b"\n", 1)[0] + b"\n",
}


@pytest.mark.parametrize("label", sorted(METRICS_BREAKS))
def test_metrics_inconsistent_with_the_checkpoint(run_dir, tmp_path, label):
    run = _copy(run_dir, tmp_path / "run")
    log = run / "metrics.jsonl"
    log.write_bytes(METRICS_BREAKS[label](log.read_bytes()))
    _expect_one_line(f"metrics.jsonl: {label}", ["run", "--resume", str(run), "--quiet"], tmp_path, watch=run)


def test_resume_names_the_right_config(run_dir, tmp_path):
    """``--resume RUN/config.toml`` and ``--resume RUN/checkpoints/gen_N.npz`` find RUN's config."""
    run = _copy(run_dir, tmp_path / "run")
    (run / "config.toml").unlink()
    for target in (run / "checkpoints" / "gen_000002.npz", run):
        line = _expect_one_line(f"resume without config.toml ({target.name})",
                                ["run", "--resume", str(target), "--quiet"], tmp_path, watch=run)  # fmt: skip
        assert str(run / "config.toml") in line, line


GENOMES = {
    "empty file": lambda p, dim: p.write_bytes(b""),
    "truncated": lambda p, dim: p.write_bytes(p.read_bytes()[:20]),
    "empty array": lambda p, dim: np.save(p, np.zeros((0,), np.float32)),
    "wrong length": lambda p, dim: np.save(p, np.zeros((dim + 1,), np.float32)),
    "wrong rank": lambda p, dim: np.save(p, np.zeros((2, 2, dim), np.float32)),
    "float64": lambda p, dim: np.save(p, np.zeros((dim,), np.float64)),
    "integers": lambda p, dim: np.save(p, np.zeros((dim,), np.int32)),
    "NaN": lambda p, dim: np.save(p, np.full((dim,), np.nan, np.float32)),
    "pickled object": lambda p, dim: np.save(p, np.array([object()] * dim, dtype=object), allow_pickle=True),
}


def test_eval_refuses_trials_beyond_memory(run_dir, tmp_path):
    run = _copy(run_dir, tmp_path / "run")
    _expect_one_line("eval --trials 2000000000", ["eval", str(run), "--trials", "2000000000"], tmp_path, watch=run)


@pytest.mark.parametrize("label", sorted(GENOMES))
def test_eval_checks_the_genome(run_dir, tmp_path, label):
    run = _copy(run_dir, tmp_path / "run")
    dim = np.load(run / "best_genome.npy").shape[-1]
    GENOMES[label](run / "best_genome.npy", dim)
    _expect_one_line(f"eval best_genome.npy: {label}", ["eval", str(run), "--trials", "2"], tmp_path, watch=run)


def test_resume_with_set_rewrites_the_config(run_dir, tmp_path):
    """``--resume RUN --set generations=N`` goes on to N, and config.toml says N (and the new description)."""
    run = _copy(run_dir, tmp_path / "run")
    raw = config.load(str(run / "config.toml"), overrides=["generations=3", 'description="three now"'])
    exp = experiment.build(raw)
    experiment.run(exp, run, resume_from=checkpoint.latest(run / "checkpoints"), draw=False)
    written = config.load(str(run / "config.toml"))
    assert written["generations"] == 3 and written["description"] == "three now"
    assert len((run / "metrics.jsonl").read_text().splitlines()) == 3


def test_the_compile_counter_counts():
    """The no-compile assertions above mean something: a fresh jit is counted, by name."""
    with CompileCounter() as compiles:
        def fuzz_probe(x):
            return x * 3.0 + 1.0

        jax.jit(fuzz_probe)(np.float32(2.0)).block_until_ready()
    assert "jit_fuzz_probe" in compiles.names, compiles.names
