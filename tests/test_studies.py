"""Studies, driven by the registry: every study's quick profile runs and writes a fidelity row
for every claim; the verdict rule; the generated fidelity table."""

import json
import math

import pytest

from evojax_swarm import cli
from evojax_swarm.config import ConfigError
from evojax_swarm.studies import STUDIES
from evojax_swarm.studies.base import Claim, Sample, StudyContext, interval95, verdict
from evojax_swarm.studies.runner import fidelity_table, latest_rows, run_scenario, study_record

BUILT = sorted(name for name, s in STUDIES.items() if s.run is not None)
# The MJX studies' quick runs cost two to four MJX compiles each (1-2 min apiece on 2 cores);
# they run with -m slow. In the fast suite their scenarios and profiles build
# (test_config.py), each MJX task compiles a generation once (test_tasks.py), the ant
# study resumes and post-evaluates its centre (test_ant_aggregation.py), the swarm-bot
# steps are tested (test_swarmbot_experiment.py), and their committed runs are measured
# again below.
MJX_STUDIES = {"coordinated_motion", "hole_avoidance", "ant_aggregation", "ant_aggregation_variants"}
# The quick profiles that cost more than ~10 s of CPU on the quiet 2-core machine (their
# pieces are tested in the fast suite as the MJX studies' are: every scenario builds, every
# task compiles a generation once, the studies' own tests in test_lecture_studies.py and
# test_morphobots_studies.py) also run with -m slow. Measured per study, -n 0, 2-core CPU
# (benchmarks/results/test_suite/NOTES.md): the Khepera studies 35-100 s, homing 45 s, noisy
# Rosenbrock 38 s, Morphobots evolved 52 s under a load of ~3; the rest 6-27 s.
# CI runs every quick profile after the fast suite: `pytest -m extended` (.ci/run).
COSTLY_QUICK = {"khepera_noise_study", "khepera_group_size", "khepera_aggregation", "khepera_noise_map",
                "morphobots_evolved", "homing", "noisy_rosenbrock", "khepera_obstacle_avoidance",
                "morphobots_social", "morphobots_scaling", "morphobots_calibration",  # 9-12 s CPU each
                "morphobots_phototaxis"}  # 14 s quiet (30 s under a load of ~4); its study test is fast
QUICK_RUNS = [pytest.param(n, marks=[pytest.mark.extended] + ([pytest.mark.slow] if n in MJX_STUDIES | COSTLY_QUICK
                                                                  else []))
              for n in BUILT]


def test_the_registry_covers_every_seed():
    seeds = {s.seed for s in STUDIES.values()}
    assert seeds >= {"000", "001", "002", "003", "004"}, seeds
    ids = [c.id for s in STUDIES.values() for c in s.claims]
    assert len(ids) == len(set(ids))


@pytest.mark.parametrize("name", QUICK_RUNS)
def test_quick_profile_runs_and_writes_every_claim(tmp_path, name):
    study = STUDIES[name]
    out = tmp_path / name
    assert cli.main(["reproduce", name, "--profile", "quick", "--out", str(out), "--quiet"]) == 0
    rows = [json.loads(x) for x in (out / "fidelity.jsonl").read_text().splitlines()]
    assert [r["claim"] for r in rows] == [c.id for c in study.claims]
    for r in rows:
        assert r["profile"] == "quick" and r["device"].startswith("cpu") and r["versions"]["jax"]
        assert r["verdict"] in ("reproduced", "partial", "not reproduced", "not run")
        if r["ours"] is not None:
            assert r["ours"]["n"] >= 1 and math.isfinite(r["ours"]["mean"])
    # a study measures at least one claim from its quick run
    assert any(r["ours"] is not None for r in rows)
    assert "| claim |" in (out / "fidelity.md").read_text()
    # measuring again from the files gives the same numbers
    assert cli.main(["reproduce", name, "--measure-only", "--out", str(out), "--quiet"]) == 0
    again = [json.loads(x) for x in (out / "fidelity.jsonl").read_text().splitlines()]
    assert [r["ours"] for r in again] == [r["ours"] for r in rows]


def test_a_resumed_study_keeps_each_piece_and_names_every_device():
    one = study_record("s", "default", {}, {"device": "cpu:cpu", "command": "a", "wall_s": 10.0, "date": "d1"})
    assert one["wall_s"] == 10.0 and one["device"] == "cpu:cpu" and len(one["pieces"]) == 1
    two = study_record("s", "default", one, {"device": "gpu:H100", "command": "b", "wall_s": 2.5, "date": "d2"})
    assert two["wall_s"] == 12.5 and two["device"] == "cpu:cpu + gpu:H100" and two["command"] == "b"
    assert [p["wall_s"] for p in two["pieces"]] == [10.0, 2.5]
    # a record of the older format (no pieces) counts as one piece
    old = {"study": "s", "profile": "default", "device": "cpu:cpu", "command": "a", "wall_s": 7.0}
    again = study_record("s", "default", old, {"device": "cpu:cpu", "command": "b", "wall_s": 1.0, "date": "d"})
    assert again["wall_s"] == 8.0 and again["device"] == "cpu:cpu" and len(again["pieces"]) == 2


def test_a_complete_run_goes_on_when_more_generations_are_asked_for(tmp_path):
    """--resume with --set generations=N above a complete run's generations extends it from its
    last checkpoint, bit for bit the run that went to N at once; at N or below it is kept."""
    said = []

    def ctx(out, generations, resume):
        sets = (f"generations={generations}", "checkpoint_every=1")
        return StudyContext(out_dir=out, profile="quick", overrides=sets, resume=resume, progress=said.append)

    at_once = run_scenario(ctx(tmp_path / "once", 4, False), "sphere_binary_ga", sub="evo")
    two = run_scenario(ctx(tmp_path / "steps", 2, False), "sphere_binary_ga", sub="evo")
    assert json.loads((two / "summary.json").read_text())["complete"]
    run_scenario(ctx(tmp_path / "steps", 4, True), "sphere_binary_ga", sub="evo")
    assert any("extended to 4" in m for m in said), said
    assert (two / "metrics.jsonl").read_bytes() == (at_once / "metrics.jsonl").read_bytes()
    summary = json.loads((two / "summary.json").read_text())
    assert summary["complete"] and summary["generations"] == 4
    before = (two / "metrics.jsonl").read_bytes()
    run_scenario(ctx(tmp_path / "steps", 3, True), "sphere_binary_ga", sub="evo")
    assert said[-1].endswith("complete (4 generations), kept") and (two / "metrics.jsonl").read_bytes() == before
    for ckpt in (two / "checkpoints").iterdir():  # nothing to go on from: refused, nothing touched
        ckpt.unlink()
    with pytest.raises(ConfigError, match="no checkpoint"):
        run_scenario(ctx(tmp_path / "steps", 6, True), "sphere_binary_ga", sub="evo")
    assert (two / "metrics.jsonl").read_bytes() == before


def test_verdict_rule():
    c = Claim(id="x.a", statement="s", source="T1", quantity="q", paper=0.85, paper_range=(0.81, 0.91))
    assert verdict(c, None) == "not run"
    assert verdict(c, Sample([0.80, 0.82, 0.84])) == "reproduced"  # the interval overlaps 0.81-0.91
    assert verdict(c, Sample([0.70, 0.71, 0.72])) == "partial"  # within one spread-width below
    assert verdict(c, Sample([0.40, 0.41, 0.42])) == "not reproduced"
    assert verdict(c, Sample([0.85])) == "partial"  # one value shows no spread
    g = Claim(id="x.b", statement="s", source="F1", quantity="ratio", test="greater", threshold=1.0)
    assert verdict(g, Sample([1.5, 1.6, 1.7])) == "reproduced"
    assert verdict(g, Sample([0.5, 1.6, 1.7])) == "partial"  # the mean is beyond, the interval is not
    assert verdict(g, Sample([0.5, 0.6, 0.7])) == "not reproduced"
    mean, std, lo, hi = interval95([1.0, 2.0, 3.0])
    assert mean == 2.0 and std == 1.0 and math.isclose(hi - mean, 4.303 / math.sqrt(3), rel_tol=1e-6)


def test_fidelity_table_has_a_row_per_claim(tmp_path):
    text, counts = fidelity_table(tmp_path)  # nothing committed here: every claim "not run"
    n = sum(len(s.claims) for s in STUDIES.values())
    assert counts["not run"] == n
    assert text.count("\n| 0") == sum(1 for s in STUDIES.values() for _ in s.claims)


def test_a_variant_run_never_speaks_over_the_protocol(tmp_path):
    """A run with --set (a sweep's cell) ranks below the protocol's run, even with more values and later."""
    claim = next(iter(STUDIES.values())).claims[0]

    def row(command, n, date):
        return {"claim": claim.id, "verdict": "partial", "profile": "default", "ours": {"n": n}, "date": date,
                "command": command}  # fmt: skip

    for sub, r in (("a", row("evojax-swarm reproduce s --profile default", 10, "2026-01-01")),
                   ("b", row("evojax-swarm reproduce s --profile default --set generations=5", 40, "2026-02-01"))):
        (tmp_path / sub).mkdir()
        (tmp_path / sub / "fidelity.jsonl").write_text(json.dumps(r) + "\n")
    assert latest_rows(tmp_path)[claim.id]["_file"] == "a/fidelity.jsonl"
    (tmp_path / "a" / "fidelity.jsonl").unlink()  # only the variant: it speaks
    assert latest_rows(tmp_path)[claim.id]["_file"] == "b/fidelity.jsonl"


def test_reproduce_bad_input_is_one_line_exit_2(tmp_path, capsys):
    for args, needle in ([["no_such_study"], "no_such_study"], [[BUILT[0], "--profile", "nope"], "nope"],
                         [[BUILT[0], "--resume", str(tmp_path / "none")], "none"]):
        assert cli.main(["reproduce", *args, "--out", str(tmp_path / "o"), "--quiet"]) in (2,), args
        err = capsys.readouterr().err.strip().splitlines()
        assert needle in err[-1]


def test_list_prints_every_study(capsys):
    assert cli.main(["reproduce", "--list"]) == 0
    out = capsys.readouterr().out
    for name, study in STUDIES.items():
        assert name in out
        for claim in study.claims:
            assert claim.id in out


def _committed():
    from pathlib import Path

    results = Path(__file__).resolve().parent.parent / "benchmarks" / "results"
    return sorted(p.parent for p in results.rglob("fidelity.jsonl"))


@pytest.mark.parametrize("run_dir", _committed(), ids=lambda p: p.name if p.name != "paper" else f"{p.parent.name}/paper")
def test_committed_runs_still_load_and_measure_the_same(run_dir):
    """Every committed study run is measured again from its files (nothing simulated):
    the earlier result files still load, and the numbers in FIDELITY.md come from them."""
    rows = [json.loads(x) for x in (run_dir / "fidelity.jsonl").read_text().splitlines() if x.strip()]
    study = STUDIES[rows[0]["study"]]
    samples = study.measure(run_dir)
    for row in rows:
        if row["ours"] is None:
            assert row["claim"] not in samples or not any(math.isfinite(v) for v in samples[row["claim"]].values)
        else:
            values = [v for v in samples[row["claim"]].values]
            assert len(values) == len(row["ours"]["values"]), row["claim"]
            for a, b in zip(values, row["ours"]["values"]):
                assert (a is None and b is None) or math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12) or \
                    (math.isnan(a) and b is None), (row["claim"], a, b)
