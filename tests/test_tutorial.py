"""docs/TUTORIAL.md runs: every ``python`` block, section by section, in an empty directory.

A section's blocks share one namespace, in order. A block right under ``<!-- not run: why -->``
is shown only (a GPU); a section with ``<!-- needs: PACKAGE -->`` is skipped without PACKAGE.
The registries get back their entries afterwards, so the tutorial's task and strategy do not
leak into registry-driven tests.
"""

from __future__ import annotations

import re
import sys
import types
from pathlib import Path

import pytest

TUTORIAL = Path(__file__).resolve().parent.parent / "docs" / "TUTORIAL.md"
FENCE = re.compile(r"(?:<!--\s*not run:(?P<why>[^>]*)-->\s*\n)?```(?P<lang>\w*)[^\n]*\n(?P<code>.*?)^```", re.S | re.M)


def sections() -> list[tuple[str, str]]:
    text = TUTORIAL.read_text()
    parts = re.split(r"^## ", text, flags=re.M)
    return [(part.splitlines()[0].strip(), part) for part in parts[1:]]


def blocks(section: str) -> list[tuple[str, str, str | None]]:
    """(language, code, why it is not run or None) of every fenced block."""
    return [(m["lang"], m["code"], m["why"]) for m in FENCE.finditer(section)]


def test_the_tutorial_has_its_sections():
    titles = [title for title, _ in sections()]
    assert len(titles) == 5, titles
    run = [sum(lang == "python" and why is None for lang, _, why in blocks(s)) for _, s in sections()]
    assert run[0] >= 3 and run[1] >= 3 and run[3] >= 1 and run[4] >= 1, run  # executed, not only shown
    shown = [why for _, s in sections() for _, _, why in blocks(s) if why is not None]
    assert len(shown) == 2 and all("GPU" in why for why in shown)


@pytest.fixture
def clean_registries():
    from evojax_swarm import POLICIES, STRATEGIES, TASKS

    saved = [(r, dict(r)) for r in (TASKS, STRATEGIES, POLICIES)]
    yield
    for registry, entries in saved:
        for name in set(registry) - set(entries):
            del registry[name]


RUNNABLE = [(t, s) for t, s in sections() if any(lang == "python" and why is None for lang, _, why in blocks(s))]


@pytest.mark.parametrize("title, section", RUNNABLE, ids=[t.split(".")[0] for t, _ in RUNNABLE])
def test_tutorial_section_runs(title, section, tmp_path, monkeypatch, clean_registries, capsys):
    for package in re.findall(r"<!--\s*needs:\s*(\S+)\s*-->", section):
        pytest.importorskip(package)
    code = [c for lang, c, why in blocks(section) if lang == "python" and why is None]
    monkeypatch.chdir(tmp_path)
    module = types.ModuleType(f"tutorial_section_{title.split('.')[0]}")  # dataclasses look their module up
    monkeypatch.setitem(sys.modules, module.__name__, module)
    for i, block in enumerate(code):
        exec(compile(block, f"{TUTORIAL.name}, '{title}', python block {i + 1}", "exec"), module.__dict__)
