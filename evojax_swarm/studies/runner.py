"""Running a study: its scenarios through the one run loop, its claims into fidelity files,
and the fidelity table of every committed run.

``reproduce(study, ctx)`` runs ``study.run(ctx)`` (which calls :func:`run_scenario` for
every training scenario it needs: :func:`evojax_swarm.experiment.run`, the one run
loop), then ``study.measure(ctx.out_dir)``, and writes ``fidelity.jsonl`` and
``fidelity.md`` into the run directory. ``fidelity_table(results_dir)`` reads every
``fidelity.jsonl`` under ``results_dir`` and writes one row per claim of every
registered study (``not run`` where nothing was run): ``benchmarks/results/FIDELITY.md``.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from pathlib import Path

from evojax_swarm import config, experiment
from evojax_swarm.config import ConfigError
from evojax_swarm.io import checkpoint
from evojax_swarm.io.report import device_label
from evojax_swarm.studies.base import (
    STUDIES,
    VERDICTS,
    Study,
    cell,
    StudyContext,
    command_line,
    fidelity_rows,
    ours_text,
    write_fidelity,
)

__all__ = ["run_scenario", "load_study_scenario", "reproduce", "measured_costs", "fidelity_table", "latest_rows"]

PROFILE_RANK = {"quick": 0, "default": 2, "paper": 3}  # which committed run speaks for a claim


def load_study_scenario(ctx: StudyContext, scenario: str, extra: tuple[str, ...] = ()) -> dict:
    """A scenario under the study's profile, plus the study's and the user's overrides.

    A scenario that does not define the profile runs as it is for "default" and
    "paper" (the files hold the paper's settings); any other profile must exist.
    """
    names = config.profile_names(scenario)
    if ctx.profile in names:
        profile = ctx.profile
    elif ctx.profile in ("default", "paper"):
        profile = None
    else:
        raise ConfigError(f"scenario {scenario!r} has no profile {ctx.profile!r} (known: {', '.join(names) or 'none'})")
    raw = config.load(scenario, profile=profile)
    overrides = list(extra) + list(ctx.overrides)
    if ctx.replications is not None:
        overrides.append(f"replications={ctx.replications}")
    return config.apply_overrides(raw, overrides)


def run_scenario(ctx: StudyContext, scenario: str, sub: str | None = None, extra: tuple[str, ...] = (),
                 post_only: bool = False) -> Path:
    """Run one training scenario of a study into ``ctx.out_dir / sub`` (the one run loop).

    With ``ctx.resume`` a run directory that has checkpoints goes on from the latest;
    a complete one is left as it is (and post-evaluated again only with ``post_only``),
    unless more generations are asked for than it ran: then it goes on to them.
    """
    raw = load_study_scenario(ctx, scenario, extra)
    exp = experiment.build(raw)
    run_dir = ctx.out_dir / (sub or Path(scenario).name)
    resume_from, summary = None, {}
    if ctx.resume and (run_dir / "summary.json").exists() and not post_only:
        summary = json.loads((run_dir / "summary.json").read_text())
        if summary.get("complete") and summary["generations"] >= exp.config["generations"]:
            ctx.progress(f"{run_dir}: complete ({summary['generations']} generations), kept")
            return run_dir
    if ctx.resume:
        resume_from = checkpoint.latest(run_dir / "checkpoints")
    if summary.get("complete") and resume_from is None:
        raise ConfigError(f"{run_dir}: complete at {summary['generations']} generations with no checkpoint to go on "
                          f"to {exp.config['generations']} from")  # fmt: skip
    if summary.get("complete"):  # more generations asked for (--set generations=...)
        ctx.progress(f"{run_dir}: complete at {summary['generations']} generations, extended to "
                     f"{exp.config['generations']} from {resume_from.name}")  # fmt: skip
    t0 = time.perf_counter()
    last = [t0]

    def progress(row):
        now = time.perf_counter()
        if now - last[0] >= 5 or row["generation"] >= exp.config["generations"]:
            last[0] = now
            ctx.progress(f"{run_dir.name}: generation {int(row['generation'])}/{exp.config['generations']} "
                         f"best {row['fitness_best']:.4g} mean {row['fitness_mean']:.4g} "
                         f"({now - t0:.0f} s)")  # fmt: skip

    summary = experiment.run(exp, run_dir, resume_from=resume_from, progress=progress, post_only=post_only,
                             draw=ctx.draw)  # fmt: skip
    if summary["stopped_by"]:
        ctx.progress(f"{run_dir.name}: stopped by the {summary['stopped_by']} after "
                     f"{summary['generations']} generations (--resume goes on)")  # fmt: skip
    return run_dir


def reproduce(study: Study, ctx: StudyContext) -> list[dict]:
    """Run ``study`` into ``ctx.out_dir``, measure its claims, write the fidelity files."""
    if study.run is None:
        raise ConfigError(f"study {study.name!r} is not built yet: {study.not_built}")
    if ctx.profile not in study.profiles:
        known = ", ".join(study.profiles)
        raise ConfigError(f"study {study.name!r} has no profile {ctx.profile!r} (known: {known})")
    ctx.out_dir.mkdir(parents=True, exist_ok=True)
    profile = study.profiles[ctx.profile]
    if ctx.replications is None:
        ctx.replications = profile.replications
    record = ctx.out_dir / "study.json"
    before = json.loads(record.read_text()) if ctx.resume and record.exists() else {}
    if before and before.get("profile") != ctx.profile:
        raise ConfigError(f"--resume {ctx.out_dir}: it was run with profile {before.get('profile')!r}, "
                          f"not {ctx.profile!r}")  # fmt: skip
    t0 = time.perf_counter()
    study.run(ctx)
    piece = {"device": device_label(), "command": command_line(), "wall_s": time.perf_counter() - t0,
             "date": time.strftime("%Y-%m-%d")}  # fmt: skip
    record.write_text(json.dumps(study_record(study.name, ctx.profile, before, piece), indent=1) + "\n")
    return measure(study, ctx.out_dir)


def study_record(name: str, profile: str, before: dict, piece: dict) -> dict:
    """``study.json`` after one more piece of a study (``before``: the record it resumed, or ``{}``).

    Every piece keeps its own device, command, wall time and date under ``pieces``; ``wall_s`` is their
    sum (the study's compute time, which a resumed study spreads over several runs, perhaps on several
    devices) and ``device`` names every device that ran a piece, in order, joined by `` + ``.
    """
    pieces = list(before.get("pieces") or [])
    if before and not pieces:  # a record written before pieces were kept: it was one piece
        pieces = [{k: before.get(k) for k in ("device", "command", "wall_s")}]
    pieces.append(piece)
    devices = list(dict.fromkeys(p["device"] for p in pieces if p.get("device")))
    return {"study": name, "profile": profile, "device": " + ".join(devices), "command": piece["command"],
            "wall_s": sum(float(p.get("wall_s") or 0.0) for p in pieces), "pieces": pieces}  # fmt: skip


def measure(study: Study, out_dir: Path, *, profile: str | None = None, device: str | None = None,
            command: str | None = None) -> list[dict]:
    """Measure a study's claims from what its run wrote; write fidelity.{jsonl,md}.

    Profile, device, command and wall time come from the run's ``study.json`` (written by
    :func:`reproduce`); for a directory written otherwise (an earlier committed run) they
    must be given, and the device given must be the one the run used.
    """
    out_dir = Path(out_dir)
    record = out_dir / "study.json"
    info = json.loads(record.read_text()) if record.exists() else {}
    profile = profile or info.get("profile")
    device = device or info.get("device")
    if profile is None or device is None:
        raise ConfigError(f"{out_dir}: no study.json; say the run's --profile and --device (e.g. gpu:NVIDIA_H100_80GB_HBM3)")
    samples = study.measure(out_dir)
    rows = fidelity_rows(study, samples, profile=profile, command=command or info.get("command") or command_line(),
                         device=device, run_dir=str(out_dir), wall_s=info.get("wall_s"))  # fmt: skip
    write_fidelity(out_dir, rows)
    return rows


# -- the table of every committed run ---------------------------------------------------
def _rows_under(results_dir: Path) -> list[dict]:
    rows = []
    for path in sorted(Path(results_dir).rglob("fidelity.jsonl")):
        for line in path.read_text().splitlines():
            if line.strip():
                row = json.loads(line)
                row["_file"] = str(path.relative_to(results_dir))
                rows.append(row)
    return rows


def is_variant(row: dict) -> bool:
    """A run made with ``--set`` overrides: a variant of the study's protocol (a sensitivity
    sweep's cell), which speaks for a claim only where no run of the protocol itself exists."""
    return " --set " in f" {row.get('command') or ''} "


def latest_rows(results_dir: Path) -> dict[str, dict]:
    """Per claim, the row that speaks for it: a measured one, of the study's own protocol (no
    ``--set``), of the largest profile, with the most values (replications, trials), then the latest."""
    best: dict[str, dict] = {}
    for row in _rows_under(results_dir):
        n = row["ours"]["n"] if row["ours"] else 0
        rank = (row["verdict"] != "not run", not is_variant(row), PROFILE_RANK.get(row["profile"], 1), n, row["date"])
        cur = best.get(row["claim"])
        if cur is None or rank > cur[0]:
            best[row["claim"]] = (rank, row)
    return {k: v[1] for k, v in best.items()}


def measured_costs(results_dir: Path) -> dict[tuple[str, str], dict[str, float]]:
    """(study, profile) -> {device: wall seconds} from committed fidelity files."""
    costs: dict[tuple[str, str], dict[str, float]] = {}
    for row in _rows_under(results_dir):
        if row.get("wall_s") is not None:
            costs.setdefault((row["study"], row["profile"]), {})[row["device"]] = row["wall_s"]
    return costs


def fidelity_table(results_dir: Path) -> tuple[str, Counter]:
    """``FIDELITY.md``: one row per claim of every registered study, from committed runs."""
    results_dir = Path(results_dir)
    rows = latest_rows(results_dir)
    counts: Counter = Counter()
    body = []
    for study in sorted(STUDIES.values(), key=lambda s: (s.seed, s.name)):
        for claim in study.claims:
            row = rows.get(claim.id)
            if row is None:
                why = f"not built: {study.not_built}" if study.not_built else "no committed run"
                v, ours, where = "not run", f"– ({why})", "–"
            else:
                v, ours = row["verdict"], ours_text(row["ours"])
                where = f"[{row['profile']}, {row['device']}]({row['_file']})"
            counts[v] += 1
            body.append(f"| {claim.seed} | {study.name} | {claim.id} | {cell(claim.source)} | {cell(claim.statement)} | "
                        f"{cell(claim.quantity)} | {cell(claim.paper_text())} | {cell(ours)} | **{v}** | {cell(where)} |")  # fmt: skip
    summary = ", ".join(f"{counts[v]} {v}" for v in VERDICTS)
    text = "\n".join([
        "# Fidelity: every claim of the five seed papers",
        "",
        "Generated by `evojax-swarm reproduce --table` from the committed runs' `fidelity.jsonl` under",
        "`benchmarks/results/`; do not edit by hand. Verdicts by the rule in the README (\"Fidelity verdicts\").",
        "",
        f"{sum(counts.values())} claims: {summary}.",
        "",
        "| seed | study | claim | source | statement | quantity | paper | ours (mean ± std, n) | verdict | run |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *body,
        "",
    ])  # fmt: skip
    return text, counts
