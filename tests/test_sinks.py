"""``--log tensorboard``: the scalars of metrics.jsonl, which stays byte-identical with and without it."""

from __future__ import annotations

import json
import struct
import sys

import numpy as np
import pytest

from evojax_swarm.cli import main

RUN = ["run", "sphere_binary_ga", "--profile", "quick", "--quiet", "--set", "generations=3", "--set", "replications=2"]


def read_events(log_dir) -> dict[tuple[str, int], float]:
    """Every scalar of the TensorBoard event files in ``log_dir``: (tag, step) -> value."""
    from tensorboardX.proto import event_pb2

    scalars = {}
    for path in sorted(log_dir.glob("events.out.tfevents.*")):
        data, i = path.read_bytes(), 0
        while i < len(data):  # TFRecord: u64 length, u32 crc, payload, u32 crc
            (length,) = struct.unpack("<Q", data[i:i + 8])
            event = event_pb2.Event.FromString(data[i + 12:i + 12 + length])
            i += 12 + length + 4
            for value in event.summary.value:
                assert (value.tag, event.step) not in scalars, f"{value.tag} at step {event.step} twice"
                scalars[(value.tag, event.step)] = value.simple_value
    return scalars


def test_tensorboard_mirrors_metrics_and_leaves_them_unchanged(tmp_path):
    pytest.importorskip("tensorboardX")
    plain, logged = tmp_path / "plain", tmp_path / "logged"
    assert main(RUN + ["--out", str(plain)]) == 0
    assert main(RUN + ["--out", str(logged), "--log", "tensorboard"]) == 0
    assert (plain / "metrics.jsonl").read_bytes() == (logged / "metrics.jsonl").read_bytes()
    assert not (plain / "tensorboard").exists()

    scalars = read_events(logged / "tensorboard")
    expected = {}
    for row in map(json.loads, (logged / "metrics.jsonl").read_text().splitlines()):
        for name, value in row.items():
            if name not in ("generation", "replication"):
                expected[(f"replication_{row['replication']}/{name}", row["generation"])] = value
    assert len(expected) > 50  # 3 generations x 2 replications x every field
    assert scalars.keys() == expected.keys()
    for key, value in expected.items():  # TensorBoard keeps float32
        assert scalars[key] == pytest.approx(np.float32(value), rel=1e-6, abs=1e-30), key


def test_missing_tensorboardx_is_one_line_exit_2(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "tensorboardX", None)  # import tensorboardX -> ImportError
    assert main(RUN + ["--out", str(tmp_path / "r"), "--log", "tensorboard"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tensorboardX" in err[0] and "[tensorboard]" in err[0], err
    assert not (tmp_path / "r" / "metrics.jsonl").exists()  # refused before anything ran
