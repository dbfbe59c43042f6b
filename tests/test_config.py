"""Scenario files: extends, profiles, --set, and every shipped scenario (driven by the folder)."""

import pytest

from evojax_swarm import cli, config, experiment
from evojax_swarm.config import ConfigError


def _write(path, text):
    path.write_text(text)
    return path


def test_extends_merges_tables_and_replaces_values(tmp_path):
    _write(tmp_path / "parent.toml", 'description = "p"\nseed = 1\ngenerations = 5\n'
           '[task]\nname = "sphere"\ndim = 4\n[strategy]\nname = "pso"\npop_size = 8\nlo = -1.0\n'
           '[profile.quick]\ngenerations = 2\n[profile.quick.strategy]\npop_size = 4\n')
    child = _write(tmp_path / "child.toml", 'extends = "parent"\n[task]\ndim = 6\n'
                   '[profile.quick.task]\ndim = 2\n[profile.big]\ngenerations = 50\n')
    raw = config.load(str(child))
    assert raw["task"] == {"name": "sphere", "dim": 6}  # merged key by key
    assert raw["strategy"] == {"name": "pso", "pop_size": 8, "lo": -1.0}
    assert raw["seed"] == 1 and raw["name"] == "child" and "description" not in raw
    assert "extends" not in raw and "profile" not in raw
    quick = config.load(str(child), profile="quick")
    assert quick["generations"] == 2 and quick["strategy"]["pop_size"] == 4 and quick["task"]["dim"] == 2
    assert quick["profile"] == "quick"
    assert config.load(str(child), profile="big")["generations"] == 50
    assert config.profile_names(str(child)) == ["big", "quick"]
    # the resolved scenario builds, and --set comes last
    exp = experiment.build(config.load(str(child), profile="quick", overrides=["task.dim=3"]))
    assert exp.task.dim == 3 and exp.config["generations"] == 2


def test_extends_cycle_unknown_parent_unknown_profile_are_config_errors(tmp_path):
    a = _write(tmp_path / "a.toml", 'extends = "b"\n')
    _write(tmp_path / "b.toml", 'extends = "a.toml"\n')
    with pytest.raises(ConfigError, match="cycle"):
        config.load(str(a))
    orphan = _write(tmp_path / "orphan.toml", 'extends = "no_such_parent"\n')
    with pytest.raises(ConfigError, match="no_such_parent"):
        config.load(str(orphan))
    with pytest.raises(ConfigError, match="no profile 'nope'"):
        config.load("noisy_rosenbrock", profile="nope")
    bad = _write(tmp_path / "bad.toml", "extends = 3\n")
    with pytest.raises(ConfigError, match="extends"):
        config.load(str(bad))
    latin = tmp_path / "latin.toml"
    latin.write_bytes('description = "caf\xe9"\n'.encode("latin-1"))
    with pytest.raises(ConfigError, match="UTF-8"):
        config.load(str(latin))


@pytest.mark.parametrize("args, needle", [
    (["--profile", "nope"], "nope"),
    (["--set", "a.b=1\nc=2"], "spans lines"),
    (["--set", "replications=0"], "replications"),
    (["--set", "budget_s=nan"], "budget_s"),
    (["--set", "post.genome=worst"], "post.genome"),
    (["--set", "post.genome=center"], "centre"),  # PSO has no centre
    (["--set", "stages=[{until = 0}]"], "stages[0].until"),
    (["--set", "stages=[{until = 2, bogus = 1}]"], "stages[0].bogus"),
])
def test_bad_scenario_input_is_one_line_exit_2(tmp_path, capsys, args, needle):
    code = cli.main(["run", "noisy_rosenbrock", "--out", str(tmp_path / "x"), "--quiet", *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and needle in err[0], err


def test_cycle_through_the_cli_is_one_line_exit_2(tmp_path, capsys):
    _write(tmp_path / "a.toml", 'extends = "b"\n')
    _write(tmp_path / "b.toml", 'extends = "a"\n')
    assert cli.main(["run", str(tmp_path / "a.toml"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cycle" in err[0]


@pytest.mark.parametrize("name", config.scenario_names())
def test_every_scenario_and_profile_loads_resolves_and_builds(name):
    """Every shipped scenario file, under every profile it defines, resolves; training
    scenarios build their task, policy, strategy and trainer; study parameter files hold
    an [experiment] table."""
    for profile in [None, *config.profile_names(name)]:
        raw = config.load(name, profile=profile)
        if "task" in raw:
            exp = experiment.build(raw)
            assert exp.task.dim == exp.strategy.dim
            # the resolved config is itself a scenario that builds to the same config
            assert experiment.build(experiment.apply_overrides(exp.config, [])).config == exp.config
        else:
            assert isinstance(raw.get("experiment"), dict), f"{name}: neither [task] nor [experiment]"


# -- declared ranges (evojax_swarm.ranges) -------------------------------------------
def _declaring():
    from evojax_swarm import STRATEGIES, TASKS

    import dataclasses

    yield from ((f"strategy {n}", c, [c, c.Params]) for n, c in sorted(STRATEGIES.items())
                if dataclasses.is_dataclass(c) and dataclasses.is_dataclass(c.Params))
    yield from ((f"task {n}", c, [c]) for n, c in sorted(TASKS.items()) if dataclasses.is_dataclass(c))


@pytest.mark.parametrize("label, owner, classes", list(_declaring()), ids=lambda x: x if isinstance(x, str) else "")
def test_declared_ranges_name_real_fields_and_hold_the_defaults(label, owner, classes):
    """A range or rule on a misspelt field would check nothing; every default must be allowed."""
    import dataclasses

    from evojax_swarm import ranges

    fields = {f.name: f for cls in classes for f in dataclasses.fields(cls)}
    declared = ranges.declared(owner)
    assert set(declared) <= set(fields), (label, set(declared) - set(fields))
    for rule in ranges.declared_rules(owner):
        assert set(rule.keys) <= set(fields), (label, rule.text)
    defaults = {n: f.default for n, f in fields.items() if f.default is not dataclasses.MISSING}
    ranges.check(label, defaults, declared)  # raises RangeError on a default outside its range


def test_range_checker_messages_name_key_value_and_range():
    from evojax_swarm.ranges import Range, RangeError, Rule, check, check_rules

    cases = [
        ({"sigma": float("nan")}, {"sigma": Range(lo=0, lo_open=True)}, "'s.sigma' = nan: must be a finite number in (0, inf)"),
        ({"rate": 1.5}, {"rate": Range(lo=0, hi=1)}, "'s.rate' = 1.5: must be a finite number in [0, 1]"),
        ({"b1": 1.0}, {"b1": Range(lo=0, hi=1, hi_open=True)}, "[0, 1)"),
        ({"x": float("inf")}, {}, "'s.x' = inf: must be a finite number"),
        ({"x": 1e300}, {}, "finite"),  # finite in f64, inf in f32
        ({"n": 2**40}, {}, "an integer in [-2147483648, 2147483647]"),
        ({"n": 0}, {"n": Range(lo=1)}, "an integer in [1, 2147483647]"),
        ({"t": [1.0, float("nan")]}, {}, "element nan"),
    ]
    for values, declared, needle in cases:
        with pytest.raises(RangeError) as e:
            check("s", values, declared)
        assert needle in str(e.value) and "\n" not in str(e.value), str(e.value)
    check("s", {"gate": float("inf")}, {"gate": Range(lo=1, finite=False)})  # inf allowed where declared
    check("s", {"name": "x", "flag": True, "n": None}, {})  # not numbers: the type check's business
    with pytest.raises(RangeError, match="'s.lo' = 2, 's.hi' = 1: must satisfy lo < hi"):
        check_rules("s", {"lo": 2, "hi": 1}, [Rule(("lo", "hi"), lambda lo, hi: lo < hi, "lo < hi")])


def test_a_new_strategy_is_checked_by_declaring():
    """A subclass declares ranges and inherits its bases'; the checker is the shared one."""
    import dataclasses

    from evojax_swarm.ranges import Range, declared as declared_ranges
    from evojax_swarm.strategies.pso import PSO

    @dataclasses.dataclass(frozen=True)
    class MyPSO(PSO):
        ranges = {"inertia": Range(lo=0, hi=1)}

    declared = declared_ranges(MyPSO)
    assert declared["inertia"].hi == 1 and "v_max" in declared and "pop_size" in declared
    with pytest.raises(ValueError, match="'strategy.inertia' = 1.5"):
        MyPSO(dim=2).check_params(MyPSO(dim=2).default_params().__class__(inertia=1.5))
