"""Studies: a paper experiment as data (its claims, scenarios, replications, post-evaluation,
outputs) plus the code that runs it through the one run loop and measures its claims.

A :class:`Claim` is one statement of a paper that a study tests: the paper's value and
spread (or a qualitative statement turned into a test against a threshold), where it
stands in the paper, and the quantity we measure. A study's ``measure`` returns one
:class:`Sample` per claim (values over replications, trials or encounters, as the
study says); :func:`fidelity_rows` turns them into ``fidelity.jsonl`` rows with a
verdict by the rule of the README ("Fidelity verdicts"), implemented in :func:`verdict`:

- ``interval`` claims: *reproduced* when our 95% interval of the mean overlaps the
  paper's reported spread; *partial* when it overlaps that spread widened by its own
  width on each side (by 10% of the paper's value when the paper gives no spread);
  *not reproduced* otherwise;
- ``greater`` / ``less`` claims (a qualitative statement, e.g. "aligners slower than
  fronters" as a ratio > 1): *reproduced* when the whole 95% interval lies beyond the
  threshold; *partial* when the mean does but the interval does not; *not reproduced*
  when the mean does not;
- fewer than two values give at most *partial* (one run shows no spread);
- a claim without a measurement is *not run*.

The 95% interval of the mean is ``mean +- t(0.975, n - 1) std / sqrt(n)`` (Student's t).
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import platform
import sys
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

__all__ = [
    "Claim",
    "Sample",
    "Profile",
    "Study",
    "StudyContext",
    "STUDIES",
    "register_study",
    "verdict",
    "interval95",
    "fidelity_rows",
    "write_fidelity",
    "VERDICTS",
]

VERDICTS = ("reproduced", "partial", "not reproduced", "not run")
TESTS = ("interval", "greater", "less")


@dataclasses.dataclass(frozen=True)
class Claim:
    """One statement of a paper that a study tests."""

    id: str  # unique across studies: "<seed>.<short-name>", e.g. "001.posteval"
    statement: str  # the paper's words, short
    source: str  # where it stands: "Table I", "Fig. 6F", "§III-A"
    quantity: str  # what we measure, with its unit
    paper: float | None = None  # the paper's value (None: a qualitative statement)
    paper_range: tuple[float, float] | None = None  # the paper's reported spread (lo, hi)
    test: str = "interval"  # "interval", or "greater"/"less" than ``threshold``
    threshold: float | None = None

    def __post_init__(self):
        if self.test not in TESTS:
            raise ValueError(f"claim {self.id}: test must be one of {TESTS}, got {self.test!r}")
        if self.test == "interval" and self.paper is None and self.paper_range is None:
            raise ValueError(f"claim {self.id}: an interval claim needs the paper's value or range")
        if self.test != "interval" and self.threshold is None:
            raise ValueError(f"claim {self.id}: a {self.test!r} claim needs a threshold")

    @property
    def seed(self) -> str:
        return self.id.split(".", 1)[0]

    @property
    def spread(self) -> tuple[float, float] | None:
        if self.paper_range is not None:
            return (float(min(self.paper_range)), float(max(self.paper_range)))
        if self.paper is not None:
            return (float(self.paper), float(self.paper))
        return None

    def paper_text(self) -> str:
        if self.test != "interval":
            sign = ">" if self.test == "greater" else "<"
            return f"{sign} {self.threshold:g}"
        lo, hi = self.spread
        if self.paper is not None and self.paper_range is not None:
            return f"{self.paper:g} ({lo:g}–{hi:g})"
        if lo == hi:
            return f"{lo:g}"
        return f"{lo:g}–{hi:g}"


@dataclasses.dataclass(frozen=True)
class Sample:
    """What a study measured for one claim: one value per replication (or trial, encounter)."""

    values: tuple[float, ...]
    unit_of_n: str = "replications"
    note: str = ""

    def __init__(self, values: Sequence[float], unit_of_n: str = "replications", note: str = ""):
        vals = tuple(float(v) for v in np.asarray(values, np.float64).reshape(-1))
        object.__setattr__(self, "values", vals)
        object.__setattr__(self, "unit_of_n", unit_of_n)
        object.__setattr__(self, "note", note)


@dataclasses.dataclass(frozen=True)
class Profile:
    """A named size of a study: ``quick`` (CI), ``default`` (a CPU in minutes), ``paper``."""

    description: str
    replications: int | None = None  # None: each scenario's own


@dataclasses.dataclass
class StudyContext:
    """What a study's ``run`` gets: where to write, which profile, overrides, progress."""

    out_dir: Path
    profile: str
    overrides: tuple[str, ...] = ()
    resume: bool = False
    replications: int | None = None  # the profile's, or --replications
    progress: Callable[[str], None] = print
    draw: bool = True


@dataclasses.dataclass(frozen=True)
class Study:
    """A paper experiment: claims, scenarios, replications, post-evaluation and outputs, as data,
    and ``run(ctx)`` (simulate into ``ctx.out_dir``, resumable) / ``measure(out_dir)`` (the
    claims' samples from what ``run`` wrote: a committed run is measured again without
    rerunning)."""

    name: str
    seed: str  # "000" .. "004": the seed paper (shared/seeds/)
    title: str
    paper: str  # short citation
    claims: tuple[Claim, ...]
    scenarios: tuple[str, ...]
    replications: str  # how many, in words, per profile
    post_evaluation: str  # which genome, how many episodes
    outputs: tuple[str, ...]  # the tables and figures it writes (beside fidelity.{jsonl,md})
    profiles: dict[str, Profile]
    run: Callable[[StudyContext], Any] | None
    measure: Callable[[Path], dict[str, Sample]] | None
    #: why a study has no ``run`` yet (its claims are listed, as "not run", and the issue that builds it)
    not_built: str = ""

    def __post_init__(self):
        if (self.run is None or self.measure is None) and not self.not_built:
            raise ValueError(f"study {self.name}: without run/measure it must say why (not_built)")
        ids = [c.id for c in self.claims]
        if len(set(ids)) != len(ids):
            raise ValueError(f"study {self.name}: claim ids repeat: {ids}")
        for c in self.claims:
            if c.seed != self.seed:
                raise ValueError(f"study {self.name}: claim {c.id} is not of seed {self.seed}")
        if "quick" not in self.profiles and not self.not_built:
            raise ValueError(f"study {self.name}: needs a 'quick' profile (the tests run it)")


STUDIES: dict[str, Study] = {}


def register_study(study: Study) -> Study:
    if study.name in STUDIES:
        raise ValueError(f"study {study.name!r} registered twice")
    for other in STUDIES.values():
        clash = {c.id for c in other.claims} & {c.id for c in study.claims}
        if clash:
            raise ValueError(f"study {study.name}: claim ids {sorted(clash)} already in study {other.name}")
    STUDIES[study.name] = study
    return study


# -- verdicts ------------------------------------------------------------------------
def _t975(dof: int) -> float:
    """Student's t quantile 0.975 (two-sided 95%), dof >= 1."""
    table = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262,
             10: 2.228, 12: 2.179, 15: 2.131, 20: 2.086, 25: 2.060, 30: 2.042, 40: 2.021, 60: 2.000,
             120: 1.980}  # fmt: skip
    if dof in table:
        return table[dof]
    keys = sorted(table)
    if dof > keys[-1]:
        return 1.960
    lo = max(k for k in keys if k < dof)
    hi = min(k for k in keys if k > dof)
    # interpolate in 1/dof, where t is nearly linear
    w = (1 / lo - 1 / dof) / (1 / lo - 1 / hi)
    return table[lo] + w * (table[hi] - table[lo])


def interval95(values: Sequence[float]) -> tuple[float, float, float, float]:
    """(mean, std, lo, hi): the mean, the sample std (ddof 1) and the 95% interval of the mean."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return (math.nan,) * 4
    mean = float(np.mean(v))
    if v.size == 1:
        return mean, 0.0, mean, mean
    std = float(np.std(v, ddof=1))
    half = _t975(v.size - 1) * std / math.sqrt(v.size)
    return mean, std, mean - half, mean + half


def verdict(claim: Claim, sample: Sample | None) -> str:
    """The README's rule (module docstring)."""
    if sample is None or not any(math.isfinite(v) for v in sample.values):
        return "not run"
    n = sum(math.isfinite(v) for v in sample.values)
    mean, _, lo, hi = interval95(sample.values)
    if claim.test == "interval":
        p_lo, p_hi = claim.spread
        width = p_hi - p_lo if p_hi > p_lo else 0.1 * abs(claim.paper if claim.paper is not None else p_lo)
        if hi >= p_lo and lo <= p_hi:
            best = "reproduced"
        elif hi >= p_lo - width and lo <= p_hi + width:
            best = "partial"
        else:
            return "not reproduced"
    else:
        beyond = (lambda x: x > claim.threshold) if claim.test == "greater" else (lambda x: x < claim.threshold)
        if not beyond(mean):
            return "not reproduced"
        best = "reproduced" if beyond(lo) and beyond(hi) else "partial"
    if n < 2 and best == "reproduced":
        return "partial"
    return best


# -- fidelity files ------------------------------------------------------------------
def _versions() -> dict:
    from importlib import metadata

    out = {"python": platform.python_version()}
    for dist in ("evojax_swarm", "jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    return out


def fidelity_rows(study: Study, samples: dict[str, Sample], *, profile: str, command: str, device: str,
                  run_dir: str, wall_s: float | None = None, versions: dict | None = None,
                  date: str | None = None) -> list[dict]:
    """One row per claim of ``study`` (claims without a sample: "not run")."""
    unknown = set(samples) - {c.id for c in study.claims}
    if unknown:
        raise ValueError(f"study {study.name}: samples for unknown claims {sorted(unknown)}")
    versions = _versions() if versions is None else versions
    date = date or datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    rows = []
    for claim in study.claims:
        sample = samples.get(claim.id)
        if sample is not None and not any(math.isfinite(v) for v in sample.values):
            sample = None  # nothing finite was measured: the claim was not run
        row = {"study": study.name, "claim": claim.id, "seed": claim.seed, "source": claim.source,
               "statement": claim.statement, "quantity": claim.quantity, "paper": claim.paper,
               "paper_range": list(claim.spread) if claim.spread else None, "test": claim.test,
               "threshold": claim.threshold, "paper_text": claim.paper_text()}  # fmt: skip
        if sample is not None:
            mean, std, lo, hi = interval95(sample.values)
            row["ours"] = {"mean": mean, "std": std, "ci95": [lo, hi],
                           "n": sum(math.isfinite(v) for v in sample.values), "unit_of_n": sample.unit_of_n,
                           "values": list(sample.values), "note": sample.note}  # fmt: skip
        else:
            row["ours"] = None
        row.update({"verdict": verdict(claim, sample), "profile": profile, "command": command, "device": device,
                    "versions": versions, "run_dir": run_dir, "wall_s": wall_s, "date": date})  # fmt: skip
        rows.append(_finite(row))
    return rows


def _finite(tree):
    if isinstance(tree, float) and not math.isfinite(tree):
        return None
    if isinstance(tree, dict):
        return {k: _finite(v) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_finite(v) for v in tree]
    return tree


def cell(text) -> str:
    """Text safe in a markdown table cell (a ``|`` would split it)."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def ours_text(ours: dict | None) -> str:
    if not ours:
        return "–"
    if ours["n"] == 1:
        return f"{ours['mean']:.4g} (n = 1 {ours['unit_of_n']})"
    return f"{ours['mean']:.4g} ± {ours['std']:.2g} (n = {ours['n']} {ours['unit_of_n']})"


def write_fidelity(out_dir: Path, rows: list[dict]) -> tuple[Path, Path]:
    """``fidelity.jsonl`` (the rows) and ``fidelity.md`` (a table of them) into ``out_dir``."""
    out_dir = Path(out_dir)
    jsonl, md = out_dir / "fidelity.jsonl", out_dir / "fidelity.md"
    with open(jsonl, "w") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")
    head = rows[0] if rows else {}
    lines = [f"# Fidelity: study `{head.get('study', '?')}` (profile `{head.get('profile', '?')}`)", "",
             "| claim | source | statement | quantity | paper | ours (mean ± std, n) | verdict |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        note = f" {r['ours']['note']}" if r["ours"] and r["ours"].get("note") else ""
        lines.append(f"| {r['claim']} | {cell(r['source'])} | {cell(r['statement'])} | {cell(r['quantity'])} | "
                     f"{cell(r['paper_text'])} | {cell(ours_text(r['ours']) + note)} | {r['verdict']} |")  # fmt: skip
    versions = ", ".join(f"{k} {v}" for k, v in head.get("versions", {}).items())
    lines += ["", f"Command: `{head.get('command', '')}`", f"Device: {head.get('device', '')}",
              f"Versions: {versions}", f"Date: {head.get('date', '')}",
              f"Wall time: {head.get('wall_s') or 0:.0f} s" if head.get("wall_s") is not None else "",
              "", "Verdicts by the rule in the README (\"Fidelity verdicts\")."]  # fmt: skip
    md.write_text("\n".join(lines) + "\n")
    return jsonl, md


def command_line() -> str:
    return " ".join(["evojax-swarm", *sys.argv[1:]]) if sys.argv and sys.argv[0].endswith("evojax-swarm") else \
        " ".join(sys.argv)  # fmt: skip
