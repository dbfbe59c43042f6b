"""The persistent compilation cache helper: where it points, how it is turned off."""

import subprocess
import sys
import textwrap

import jax

from evojax_swarm.io import xla_cache


def test_default_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("EVOJAX_SWARM_CACHE", "off")
    assert xla_cache.default_dir() is None
    monkeypatch.setenv("EVOJAX_SWARM_CACHE", str(tmp_path / "c"))
    assert xla_cache.default_dir() == tmp_path / "c"
    monkeypatch.delenv("EVOJAX_SWARM_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert xla_cache.default_dir() == tmp_path / "evojax_swarm" / "jax"


def test_enable_off_leaves_jax_alone(monkeypatch, tmp_path):
    # tests/conftest.py points JAX at a session cache: set it aside (nothing compiles here)
    session = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", None)
    try:
        monkeypatch.setenv("EVOJAX_SWARM_CACHE", "0")
        assert xla_cache.enable() is None and not jax.config.jax_compilation_cache_dir
        # a folder already configured is left as it is
        jax.config.update("jax_compilation_cache_dir", str(tmp_path / "set"))
        assert xla_cache.enable(tmp_path / "other") == tmp_path / "set" and not (tmp_path / "other").exists()
    finally:
        jax.config.update("jax_compilation_cache_dir", session)


def test_a_second_process_loads_the_compiled_program(tmp_path):
    # A fresh process each time: JAX decides once per process whether it uses the cache.
    script = textwrap.dedent(
        """
        import jax, jax.numpy as jnp
        from evojax_swarm.io import xla_cache
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        hits = []
        jax.monitoring.register_event_listener(lambda event, **kw: hits.append(event) if "cache_hits" in event else None)
        print(xla_cache.enable())
        f = jax.jit(lambda x: jnp.sin(x) @ jnp.cos(x).T + 1.0)
        print(float(f(jnp.ones((64, 64))).sum()), len(hits))
        """
    )
    env = {"EVOJAX_SWARM_CACHE": str(tmp_path / "cache"), "JAX_PLATFORMS": "cpu", "PATH": ""}
    entries = lambda: sorted(p for p in (tmp_path / "cache").rglob("*") if p.is_file())
    runs, written = [], []
    for _ in range(2):
        runs.append(subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120))
        assert runs[-1].returncode == 0, runs[-1].stderr
        written.append(entries())
    outs = [r.stdout.splitlines()[-2:] for r in runs]  # (mujoco may print its own lines first)
    assert outs[0][0] == outs[1][0] == str(tmp_path / "cache") and written[0]
    (value0, hits0), (value1, hits1) = (o[1].split() for o in outs)
    assert value0 == value1 and int(hits0) == 0 and int(hits1) >= 1  # the second process loaded it
