"""What a new user meets in the first hour (issue 24, item 5): quiet imports, MuJoCo's log kept out of
the working directory, one-line errors, honest console lines and pictures."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from evojax_swarm.cli import _fmt, main

WARP = ("Failed to import warp", "Failed to import mujoco_warp")


def _python(code: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)


def test_import_prints_no_warp_lines_and_nothing_else_is_silenced():
    raw = _python("import mujoco.mjx")
    if not any(w in raw.stdout for w in WARP):
        pytest.skip("this mujoco-mjx prints no warp lines (warp installed?)")
    ours = _python("import evojax_swarm; print('after import')")
    assert ours.returncode == 0, ours.stderr
    assert not any(w in ours.stdout + ours.stderr for w in WARP)
    assert ours.stdout == "after import\n"
    # the filter drops exactly those two lines, whatever else the import prints around them
    from evojax_swarm.physics.mjx import _WARP_LINE

    text = ("a\nFailed to import warp: No module named 'warp'\nb\nFailed to import mujoco_warp: x\n"
            "Failed to import other: y\n")
    assert _WARP_LINE.sub("", text) == "a\nb\nFailed to import other: y\n"


def _unstable_step():
    import mujoco

    model = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><freejoint/><geom size=".1"/></body>'
                                           "</worldbody></mujoco>")  # fmt: skip
    data = mujoco.MjData(model)
    data.qvel[:] = 1e30  # "Nan, Inf or huge value in QVEL": C MuJoCo warns
    mujoco.mj_step(model, data)


def test_mujoco_warnings_go_to_the_run_directory_or_nowhere(tmp_path, monkeypatch):
    from evojax_swarm.physics import mjx

    monkeypatch.chdir(tmp_path)
    log = tmp_path / "run" / "mujoco_log.txt"
    log.parent.mkdir()
    mjx.set_mujoco_log(log)
    try:
        _unstable_step()
    finally:
        mjx.set_mujoco_log(None)
    assert "unstable" in log.read_text()
    _unstable_step()  # no log set: nowhere
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["mujoco_log.txt", "run"]
    assert log.read_text().count("unstable") == 1


def test_counts_print_in_full():
    assert _fmt(10000) == "10000" and _fmt(np.int32(20000)) == "20000" and _fmt(1e4) == "10000"
    assert _fmt(np.float32(0.3412345)) == "0.3412" and _fmt(-180.305) == "-180.3" and _fmt(1.5e-7) == "1.5e-07"
    assert _fmt(True) == "True" and _fmt(None) == "None" and _fmt("stage") == "stage"


def test_out_at_a_file_is_one_line(tmp_path, capsys):
    target = tmp_path / "taken"
    target.write_text("")
    assert main(["run", "sphere_binary_ga", "--profile", "quick", "--out", str(target), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(target) in err[0] and "Errno" not in err[0], err


def test_the_wrote_line_lists_every_file(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "sphere_binary_ga", "--profile", "quick", "--out", str(out), "--quiet",
                 "--set", "post.episodes=2"]) == 0  # fmt: skip
    lines = capsys.readouterr().out.strip().splitlines()
    assert "evaluations 20," in lines[0]  # counts in full
    listed = lines[-1].split(": ", 1)[1].split(", ")
    assert listed == sorted(p.name + ("/" if p.is_dir() else "") for p in out.iterdir())
    assert {"post.jsonl", "post_genome.npy", "summary.json", "timing.jsonl", "best.json"} <= set(listed)


def test_the_phototaxis_picture_says_whose_fitness_it_shows(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from evojax_swarm import experiment
    from evojax_swarm.io import pictures

    task = experiment.build(experiment.load_scenario("phototaxis", profile="quick")).task
    n, frames = task.n_agents, 4
    recording = {"time": np.arange(1, frames + 1) * 10.0, "position": np.zeros((frames, n, 2), np.float32),
                 "theta": np.zeros((frames, n), np.float32), "fallen": np.zeros((frames, n), bool),
                 "frame_lit_fraction": np.full(frames, 0.25), "fitness": np.float32(0.25),
                 "lit_fraction": np.float32(0.25)}  # fmt: skip
    texts = []
    monkeypatch.setattr(Figure, "savefig", lambda fig, *a, **k: texts.extend(t.get_text() for t in fig.findobj(
        lambda o: hasattr(o, "get_text"))))  # fmt: skip
    pictures.draw(task, recording, tmp_path, np.zeros(task.dim, np.float32))
    said = " ".join(texts)
    assert "0.250: this trial's fitness" in said and "one new trial" in said and "best_fitness" in said
