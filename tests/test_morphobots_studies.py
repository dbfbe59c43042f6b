"""The Morphobot studies (Ben Zion et al. 2023, Figs. 5-7): parameter files, runs, and the
measurement of their claims from run files (new runs and the committed results)."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from evojax_swarm import config
from evojax_swarm.config import ConfigError
from evojax_swarm.studies import STUDIES, runner
from evojax_swarm.studies import morphobots_common as mc
from evojax_swarm.studies import morphobots_scaling, morphobots_social, morphobots_wall
from evojax_swarm.studies.base import StudyContext

RESULTS = Path(__file__).resolve().parent.parent / "benchmarks" / "results"
MORPHOBOT_STUDIES = {
    "morphobots_wall": ("wall", "WallParams"),
    "morphobots_transport": ("transport", "TransportParams"),
    "morphobots_phototaxis": ("phototaxis", "PhototaxisParams"),
    "morphobots_scaling": ("scaling", "ScalingParams"),
    "morphobots_social": ("social", "SocialParams"),
    "morphobots_evolved": ("evolved", "EvolvedParams"),
}


def _ctx(tmp_path, profile="quick", overrides=()):
    return StudyContext(out_dir=Path(tmp_path), profile=profile, overrides=tuple(overrides), progress=lambda s: None)


def _module(study):
    import importlib

    return importlib.import_module(f"evojax_swarm.studies.{study}")


# -- parameter files -----------------------------------------------------------------------


@pytest.mark.parametrize("study", sorted(MORPHOBOT_STUDIES))
def test_parameter_files_load_in_every_profile_of_their_study(study, tmp_path):
    name, cls = MORPHOBOT_STUDIES[study]
    assert study in STUDIES and "quick" in STUDIES[study].profiles
    for profile in STUDIES[study].profiles:
        params, seed, raw = mc.read_experiment(_ctx(tmp_path, profile), name, getattr(_module(study), cls))
        assert isinstance(seed, int) and "paper" not in raw and raw["experiment"]
    assert {"paper", "quick"} <= set(config.profile_names(f"morphobots/{name}"))


def test_an_unknown_or_mistyped_experiment_key_is_a_config_error_naming_it(tmp_path):
    with pytest.raises(ConfigError, match="no_such_key"):
        mc.read_experiment(_ctx(tmp_path, overrides=["experiment.no_such_key=1"]), "wall", morphobots_wall.WallParams)
    with pytest.raises(ConfigError, match="experiment.n_robots"):
        mc.read_experiment(_ctx(tmp_path, overrides=['experiment.n_robots="many"']), "wall", morphobots_wall.WallParams)
    with pytest.raises(ConfigError, match="bogus"):
        mc.read_experiment(_ctx(tmp_path, overrides=["bogus=1"]), "wall", morphobots_wall.WallParams)
    with pytest.raises(ConfigError, match="no profile"):
        mc.read_experiment(_ctx(tmp_path, profile="nonesuch"), "wall", morphobots_wall.WallParams)


def test_files_share_their_keys_through_extends():
    wall, arena = config.load("morphobots/wall"), config.load("morphobots/arena")
    robots = config.load("morphobots/robots")["experiment"]
    assert wall["experiment"]["v0"] == robots["v0"] == arena["experiment"]["v0"]
    for name in ("phototaxis", "scaling", "social", "evolved"):
        exp = config.load(f"morphobots/{name}")["experiment"]
        assert exp["arena_diameter"] == 1.5 and exp["dt"] == 0.02, name
    learning = config.load("morphobots/learning")["experiment"]
    for name in ("social", "evolved"):
        exp = config.load(f"morphobots/{name}")["experiment"]
        assert {k: exp[k] for k in learning} == learning, name


# -- runs ------------------------------------------------------------------------------------


def test_phototaxis_study_writes_table_plot_and_a_fidelity_row_per_claim(tmp_path):
    study = STUDIES["morphobots_phototaxis"]
    ctx = _ctx(tmp_path, overrides=["experiment.duration=20.0", "experiment.chunk=20.0", "experiment.record_dt=5.0",
                                    "experiment.table_minutes=[0.25]", "experiment.seeds=1"])  # fmt: skip
    compiled = mc._advance._cache_size()
    rows = runner.reproduce(study, ctx)
    assert mc._advance._cache_size() - compiled <= 1  # the base and the swept setting: one executable
    assert [r["claim"] for r in rows] == [c.id for c in study.claims]
    table = (tmp_path / "morphobots_phototaxis.md").read_text()
    assert "fronters" in table and "fidelity.md" in table and "| stopmob_0.1 |" in table
    rec = [json.loads(line) for line in open(tmp_path / "morphobots_phototaxis.jsonl")]
    assert rec[0]["t_min"] == 0.25 and 0 <= rec[0]["F"]["fronter"] <= 1
    summaries = [r for r in rec if r.get("summary")]
    assert [r["setting"] for r in summaries] == ["base", "stopmob_0.1"]  # the quick profile's one sweep entry
    assert all(len(v) == 1 for r in summaries for v in r["F_end_seeds"].values())
    assert "tau_P 18.0 s" in summaries[0]["motion"] and summaries[0]["machine"]
    assert (tmp_path / "morphobots_phototaxis.png").read_bytes()[:4] == b"\x89PNG"
    by = {r["claim"]: r for r in rows}
    assert by["003.fig6f_early_equal"]["verdict"] == "not run"  # 10 min not reached
    assert by["003.fig6e_hollow"]["ours"]["n"] == 1


def test_half_spot_fractions_split_the_spot_by_area():
    rng = np.random.default_rng(0)
    r = 0.18 * np.sqrt(rng.uniform(size=20000))
    phi = rng.uniform(0, 2 * np.pi, 20000)
    even = mc.half_spot_fractions(np.stack([r * np.cos(phi), r * np.sin(phi)], -1), 0.18)
    assert even["inner_share"] == pytest.approx(0.5, abs=0.02)
    ring = mc.half_spot_fractions(np.array([[0.17, 0.0], [0.0, -0.16], [1.0, 0.0]]), 0.18)
    assert ring["inner_share"] == 0.0 and ring["outer_share"] == 1.0


def test_the_studies_run_the_calibrated_tumble():
    from evojax_swarm.tasks.morphobots import persistence_time, reversal_rate_for

    robots = config.load("morphobots/robots")["experiment"]
    gamma = reversal_rate_for(18.0, robots["tau_run"], robots["tau_tumble"], rot_diffusion=robots["rot_diffusion"])
    assert (robots["tau_run"], robots["tau_tumble"]) == (2.0, 4.0)  # the paper's
    assert robots["pivot_reversal_rate"] == pytest.approx(gamma, rel=1e-2)  # the calibration's output
    assert persistence_time(reversal_rate=robots["pivot_reversal_rate"]) == pytest.approx(18.0, abs=0.1)
    for name in ("wall", "transport", "phototaxis", "scaling", "social", "evolved", "calibration"):
        exp = config.load(f"morphobots/{name}")["experiment"]
        assert {k: exp[k] for k in mc.MOTION_KEYS} == {k: robots[k] for k in mc.MOTION_KEYS}, name


def test_wall_robots_are_turned_off_discs_that_can_be_pushed(tmp_path):
    study = STUDIES["morphobots_wall"]
    runner.reproduce(study, _ctx(tmp_path, overrides=[
        "experiment.duration=6.0", 'experiment.sweep=[{label = "fixed", stopped_mobility = 0.0}]']))  # fmt: skip
    rec = {(r["setting"], r["design"]): r for r in map(json.loads, open(tmp_path / "morphobots_wall.jsonl"))}
    assert set(rec) == {("base", "aligner"), ("base", "fronter"), ("fixed", "aligner"), ("fixed", "fronter")}
    assert rec["base", "fronter"]["wall_shift_max_m"] > 1e-3  # pushed
    assert rec["fixed", "fronter"]["wall_shift_max_m"] == pytest.approx(0.0, abs=1e-6)  # motors off, immovable
    rows = morphobots_wall.wall_of_robots(0.5, 3)
    gaps = np.linalg.norm(rows[:, None] - rows[None], axis=-1)[np.triu_indices(len(rows), 1)]
    assert gaps.min() == pytest.approx(2 * mc.C.MORPHOBOT_RADIUS, rel=1e-5)  # tight rows, touching


def test_scaling_run_in_pieces_keeps_earlier_sizes_with_the_same_physics(tmp_path):
    small = ["experiment.seeds=1", "experiment.base_duration=8.0", "experiment.chunk=8.0", "experiment.record_dt=1.0"]

    def run(*sets):
        p, seed, _ = mc.read_experiment(_ctx(tmp_path, overrides=[*small, *sets]), "scaling",
                                        morphobots_scaling.ScalingParams)  # fmt: skip
        return morphobots_scaling.run_sizes(p, seed, tmp_path, draw=False, progress=lambda s: None)

    first = run("experiment.sizes=[16]")
    second = run("experiment.sizes=[32]", "experiment.keep=true")
    assert sorted(r["n_agents"] for r in second) == [16, 16, 32, 32]
    kept = [r for r in second if r["n_agents"] == 16]
    for old, new in zip(first, kept):
        assert (old["n_agents"], old["design"]) == (new["n_agents"], new["design"])
        np.testing.assert_allclose(new["curve_F_mean"], old["curve_F_mean"], rtol=1e-6)
    table = (tmp_path / "morphobots_scaling.md").read_text()
    assert "| 16 |" in table and "| 32 |" in table
    # other physics: the earlier size is not mixed in
    third = run("experiment.sizes=[32]", "experiment.keep=true", "experiment.v0=0.04")
    assert sorted(r["n_agents"] for r in third) == [32, 32]


def test_a_phototaxis_run_stopped_by_its_wall_budget_resumes_exactly_from_its_checkpoint(tmp_path):
    batch = mc.phototaxis_batch(3, 16, mc.DESIGNS, 1)
    _, t_all, lit_all, info_all = mc.run_phototaxis(batch, 12.0, 1.0, chunk=4.0)
    ckpt = tmp_path / "state.npz"
    _, t_cut, _, info_cut = mc.run_phototaxis(batch, 12.0, 1.0, chunk=4.0, max_wall_s=0.0, checkpoint=ckpt)
    assert not info_cut["complete"] and t_cut[-1] == pytest.approx(4.0) and ckpt.is_file()
    # the rest in chunks of another length: chunk c still draws from fold_in(key, c)
    run2, t_res, lit_res, info_res = mc.run_phototaxis(batch, 12.0, 1.0, chunk=8.0, checkpoint=ckpt, resume=True)
    assert info_all["complete"] and info_res["complete"]
    np.testing.assert_array_equal(t_res, t_all)
    np.testing.assert_array_equal(lit_res[:, :4], lit_all[:, :4])
    assert lit_res.shape == lit_all.shape
    # the same chunking as the uninterrupted run: bit-identical
    _, _, _, _ = mc.run_phototaxis(batch, 12.0, 1.0, chunk=4.0, max_wall_s=0.0, checkpoint=ckpt)
    _, _, lit_same, _ = mc.run_phototaxis(batch, 12.0, 1.0, chunk=4.0, checkpoint=ckpt, resume=True)
    np.testing.assert_array_equal(lit_same, lit_all)
    # a checkpoint of another run is refused, naming the file
    other = mc.phototaxis_batch(4, 16, mc.DESIGNS, 1)
    with pytest.raises(Exception, match="state.npz is of another run"):
        mc.run_phototaxis(other, 12.0, 1.0, chunk=4.0, checkpoint=ckpt, resume=True)


def test_scaling_resume_continues_a_size_cut_short_instead_of_censoring_it(tmp_path):
    small = ["experiment.seeds=1", "experiment.sizes=[16]", "experiment.base_duration=40.0", "experiment.chunk=10.0",
             "experiment.record_dt=5.0", "experiment.threshold=1.0"]  # threshold 1: nobody stops, F stays < 1/2

    def run(*sets, resume=True):
        p, seed, _ = mc.read_experiment(_ctx(tmp_path, overrides=[*small, *sets]), "scaling",
                                        morphobots_scaling.ScalingParams)  # fmt: skip
        return morphobots_scaling.run_sizes(p, seed, tmp_path, resume=resume, draw=False, progress=lambda s: None)

    partial = morphobots_scaling.partial_path(tmp_path, 16)
    assert run("experiment.max_wall_s_per_size=0.0") == [] and partial.is_file()
    assert not (tmp_path / "morphobots_scaling.jsonl").exists()
    records = run()
    assert not partial.exists() and len(records) == 2
    assert all(r["simulated_s"] >= 40.0 * 16 / 64 and r["censored"] == 1 for r in records)
    whole = run(resume=False)
    for a_, b_ in zip(records, whole):
        assert a_["simulated_s"] == b_["simulated_s"]
        np.testing.assert_array_equal(a_["curve_F_mean"], b_["curve_F_mean"])


def test_sensitivity_profile_sweeps_settings_in_one_compiled_call(tmp_path):
    sweep = '[{label = "kappa_x4", kappa_factor = 4.0}, {label = "soft", k_rep = 6.25, stopped_mobility = 0.1}]'
    ctx = _ctx(tmp_path, profile="sensitivity",
               overrides=["experiment.sizes=[16]", "experiment.seeds=1", "experiment.base_duration=8.0",
                          "experiment.chunk=8.0", "experiment.record_dt=1.0", f"experiment.sweep={sweep}"])  # fmt: skip
    compiled = mc._advance._cache_size()
    STUDIES["morphobots_scaling"].run(ctx)
    assert mc._advance._cache_size() - compiled <= 1  # every setting a traced param of the same call
    rows = [json.loads(line) for line in open(tmp_path / "morphobots_scaling_sensitivity.jsonl")]
    assert [r["label"] for r in rows] == ["base", "kappa_x4", "soft"]
    assert rows[1]["kappa_factor"] == 4.0 and rows[0]["kappa_factor"] == 1.0
    assert rows[2]["physics"]["k_rep"] == 6.25 and rows[2]["physics"]["stopped_mobility"] == 0.1
    assert (tmp_path / "morphobots_scaling_sensitivity.md").read_text().count("| kappa_x4 |") == 1
    with pytest.raises(ConfigError, match="unknown keys"):
        STUDIES["morphobots_scaling"].run(_ctx(tmp_path, "sensitivity", ['experiment.sweep=[{label = "x", kapa = 1}]']))


# a 16-robot learning run of 3 settings (5 s CPU, compile-bound): CI's extended step
@pytest.mark.slow
@pytest.mark.extended
def test_social_sweep_is_one_compiled_call(tmp_path):
    sweep = '[{label = "inherit", inherit_reward = true}, {label = "m4_soft", window = 4, k_rep = 6.25}]'
    ctx = _ctx(tmp_path, overrides=["experiment.sizes=[16]", "experiment.seeds=1", "experiment.duration=20.0",
                                    "experiment.chunk=20.0", "experiment.record_dt=10.0", f"experiment.sweep={sweep}"])  # fmt: skip
    compiled = mc._advance_learning._cache_size()
    STUDIES["morphobots_social"].run(ctx)
    assert mc._advance_learning._cache_size() - compiled <= 1  # every setting a traced leaf of the same call
    rows = [json.loads(line) for line in open(tmp_path / "morphobots_social.jsonl")]
    assert [(r["setting"], r["design"]) for r in rows] == [(s, d) for s in ("base", "inherit", "m4_soft")
                                                            for d in mc.DESIGNS]  # fmt: skip
    assert rows[4]["overrides"] == {"window": 4, "k_rep": 6.25}


def test_a_bad_social_sweep_entry_is_a_config_error_before_a_run(tmp_path):
    for bad, match in (('[{label = "x", windw = 4}]', "unknown keys"), ('[{label = "x", window = 0}]', "window"),
                       ('[{label = "x", sensor_noise = -1.0}]', "sensor_noise")):  # fmt: skip
        with pytest.raises(ConfigError, match=match):
            STUDIES["morphobots_social"].run(_ctx(tmp_path, overrides=[f"experiment.sweep={bad}"]))
    assert not any(tmp_path.iterdir())


def test_half_time_interpolates_and_censors():
    t = np.array([10.0, 20.0, 30.0])
    assert mc.half_time(t, np.array([0.2, 0.4, 0.6])) == pytest.approx(25.0)
    assert math.isnan(mc.half_time(t, np.array([0.1, 0.2, 0.3])))


# -- measuring from files ----------------------------------------------------------------------


def _write(path, records):
    path.write_text("".join(json.dumps(mc.plain(r)) + "\n" for r in records))


def test_wall_measure_takes_ratios_per_seed_of_paired_encounters(tmp_path):
    seeds, per = 4, 4
    along_f = np.full(seeds * per, 0.1)
    recs = []
    for d, along in (("aligner", 2 * along_f), ("fronter", along_f)):
        recs.append({"experiment": "wall", "setting": "base", "design": d, "robots": seeds * per, "seeds": seeds,
                     "censored": 0, "time_s": np.full(seeds * per, 30.0), "path_m": 3 * along, "along_m": along})  # fmt: skip
    recs[0]["along_m"][3] = np.nan  # a robot that never arrived
    _write(tmp_path / "morphobots_wall.jsonl", recs)
    s = morphobots_wall.measure(tmp_path)
    assert len(s["003.fig5c_path_ratio"].values) == seeds
    np.testing.assert_allclose(s["003.fig5c_path_ratio"].values, 2.0)
    np.testing.assert_allclose(s["003.fig5c_speed_ratio"].values, 2.0)
    np.testing.assert_allclose(s["003.fig5c_time_aligners"].values, 30.0)
    assert s["003.fig5c_time_aligners"].unit_of_n.startswith("seeds")


def test_social_measure_reads_the_claims_windows_from_each_swarms_curve(tmp_path):
    t = np.arange(1, 901) * 10.0  # 150 min
    late = t > morphobots_social.LATE_FROM_S
    recs = []
    for d, later in (("fronter", 0.55), ("aligner", 0.4)):
        curve = np.where(late, later, 0.4) + np.array([[0.0], [0.02]])  # two swarms
        recs.append({"experiment": "social", "n_agents": 64, "design": d, "curve_t_s": t, "curve_F_seeds": curve})
    _write(tmp_path / "morphobots_social.jsonl", recs)
    s = morphobots_social.measure(tmp_path)
    np.testing.assert_allclose(s["003.fig7g_learned_fronters"].values, [0.4, 0.42])
    np.testing.assert_allclose(s["003.fig7h_late_fronters"].values, [0.55, 0.57])
    np.testing.assert_allclose(s["003.fig7h_late_gap"].values, [0.15, 0.15])
    # a sensitivity run's other settings are a map: the claims read the base setting only
    swept = [{**r, "setting": "base"} for r in recs] + [
        {**r, "setting": "window_15", "curve_F_seeds": np.zeros((2, len(t)))} for r in recs
    ]
    _write(tmp_path / "morphobots_social.jsonl", swept)
    np.testing.assert_allclose(morphobots_social.measure(tmp_path)["003.fig7h_late_fronters"].values, [0.55, 0.57])
    # a run that ends before the windows measures nothing
    short = [{**r, "curve_t_s": t[:240], "curve_F_seeds": np.asarray(r["curve_F_seeds"])[:, :240]} for r in recs]
    _write(tmp_path / "morphobots_social.jsonl", short)
    assert morphobots_social.measure(tmp_path) == {}


def test_scaling_measure_counts_a_censored_aligner_as_a_lower_bound(tmp_path):
    recs = [
        {"experiment": "scaling", "n_agents": 64, "design": "fronter", "t_half_s": [100.0, 200.0], "simulated_s": 400.0},
        {"experiment": "scaling", "n_agents": 64, "design": "aligner", "t_half_s": [100.0, 200.0], "simulated_s": 400.0},
        {"experiment": "scaling", "n_agents": 256, "design": "fronter", "t_half_s": [300.0, 400.0], "simulated_s": 900.0},
        {"experiment": "scaling", "n_agents": 256, "design": "aligner", "t_half_s": [600.0, None], "simulated_s": 900.0},
    ]  # fmt: skip
    _write(tmp_path / "morphobots_scaling.jsonl", recs)
    s = morphobots_scaling.measure(tmp_path)
    np.testing.assert_allclose(s["003.fig6h_slower_at_scale"].values, [2.0, 2.25])
    np.testing.assert_allclose(s["003.fig6h_growth"].values, [2.0, 2.25])
    assert "1 censored" in s["003.fig6h_slower_at_scale"].note


#: committed results folder -> the claims its files let the study measure
COMMITTED = {
    ("morphobots_wall", "morphobots_wall"): 5,
    ("morphobots_transport", "morphobots_transport"): 3,
    ("morphobots_phototaxis", "morphobots_phototaxis"): 4,
    ("morphobots_scaling", "morphobots_scaling"): 2,
    ("morphobots_social", "morphobots_social"): 5,
    ("morphobots_social", "morphobots_social/sensitivity"): 5,
    ("morphobots_evolved", "morphobots_evolved"): 2,
}


@pytest.mark.parametrize("study,folder", sorted(COMMITTED))
def test_measure_reads_the_committed_results(study, folder):
    samples = STUDIES[study].measure(RESULTS / folder)
    assert len(samples) == COMMITTED[study, folder]
    assert set(samples) <= {c.id for c in STUDIES[study].claims}
    assert all(np.all(np.isfinite(s.values)) and len(s.values) for s in samples.values())


def test_evolved_sends_experiment_keys_to_its_file_and_the_rest_to_the_training_scenarios(tmp_path):
    from evojax_swarm.studies import morphobots_evolved

    ctx = _ctx(tmp_path, overrides=["experiment.seeds=3", "seed=5", "generations=1", "task.n_steps=10"])
    post, train = morphobots_evolved._split_overrides(ctx)
    assert post.overrides == ("experiment.seeds=3", "seed=5")
    assert train.overrides == ("generations=1", "task.n_steps=10")
    p, seed, _ = mc.read_experiment(post, "evolved", morphobots_evolved.EvolvedParams)
    assert (p.seeds, seed) == (3, 5)
    quick = _ctx(tmp_path)
    quick.replications = 2  # a training run's: an experiment's file takes none
    assert mc.read_experiment(quick, "wall", morphobots_wall.WallParams)[0].n_robots == 4
