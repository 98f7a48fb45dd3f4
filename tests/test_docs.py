"""Documentation generated from the parameter tables stays in sync with them."""

from __future__ import annotations

import re
from pathlib import Path

from click.testing import CliRunner

from servovalve.cli import main

DOC = Path(__file__).resolve().parents[1] / "docs" / "parameters.md"


def test_parameter_doc_matches_the_parameter_tables():
    table = CliRunner().invoke(main, ["params", "--format", "md"]).output.strip()
    assert table in DOC.read_text(), (
        "docs/parameters.md is stale: regenerate it with `servovalve params --format md`")


# ---- documentation stands alone ----------------------------------------------------------------
# The project ships no internal brief, so nothing a user reads may cite one. Scope for now: the
# README, docs/, the shipped TOML files and the CLI help texts. Docstrings and comments in the .py
# sources are not covered yet (their owners are removing the citations); nor is the output of
# `servovalve models`, whose equation column comes from valves/registry.py.

ROOT = Path(__file__).resolve().parents[1]
PAPER_TITLE = ("A new servovalve simplified fluid dynamic model sensitive to system hydraulic "
               "capacities")


def _user_docs() -> list[Path]:
    files = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")),
             *sorted((ROOT / "src" / "servovalve").rglob("*.toml"))]
    assert len(files) >= 8, files  # README, 7 docs pages, the shipped scenario and study
    return files


def _all_sources() -> list[Path]:
    """The prose documents plus every source, test and benchmark file."""
    return [*_user_docs(), *sorted((ROOT / "src" / "servovalve").rglob("*.py")),
            *sorted((ROOT / "tests").glob("*.py")), *sorted((ROOT / "benchmarks").glob("*.py"))]


# The word is spelled in two parts so that a search of the repository for it finds only real
# citations, never this test.
_BRIEF = "SP" + "EC"


def _spec_citations(text: str) -> list[str]:
    """Lines of ``text`` that cite the internal brief (the upper-case word; 'spec' is fine)."""
    return [line.strip() for line in text.splitlines() if re.search(rf"\b{_BRIEF}\b", line)]


def test_docs_and_shipped_files_cite_no_internal_brief():
    bad = {str(p.relative_to(ROOT)): hits for p in _all_sources()
           if (hits := _spec_citations(p.read_text()))}
    assert not bad, f"citing {_BRIEF!r} (state it, or cite docs/theory.md): {bad}"


def test_cli_help_cites_no_internal_brief():
    runner = CliRunner()
    texts = {"servovalve": runner.invoke(main, ["--help"]).output,
             "models": runner.invoke(main, ["models"]).output}
    for name in main.commands:
        texts[name] = runner.invoke(main, [name, "--help"]).output
    assert all(len(t) > 50 for t in texts.values()), texts  # the help was really produced
    bad = {k: h for k, t in texts.items() if (h := _spec_citations(t))}
    assert not bad, f"CLI help citing {_BRIEF!r}: {bad}"


def test_the_spec_citation_check_catches_a_citation():
    cited = f"gains ({_BRIEF} §4)"
    assert _spec_citations(f"{cited}\nno citation here\nspecification, spec.py") == [cited]


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces to '-'."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_slug_follows_github():
    assert _slug("3.2 The paper's typo in Eqs. 4–6") == "32-the-papers-typo-in-eqs-46"
    assert _slug("5.4 Null pressure gain and its dependence on Re_cr") == (
        "54-null-pressure-gain-and-its-dependence-on-re_cr")


def test_links_between_docs_resolve():
    """Every relative link to a Markdown file exists, and its #anchor names a heading there."""
    checked = 0
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for target, anchor in re.findall(r"\]\(([^)#\s]+\.md)(?:#([^)\s]+))?\)", doc.read_text()):
            if "://" in target:
                continue
            path = (doc.parent / target).resolve()
            assert path.is_file(), f"{doc.name}: link to missing {target}"
            if anchor:
                heads = {_slug(h) for h in re.findall(r"^#{1,6} (.+)$", path.read_text(), re.M)}
                assert anchor in heads, f"{doc.name}: {target}#{anchor} names no heading"
            checked += 1
    assert checked >= 20


def test_theory_cites_its_sources_in_full():
    def flat(path):  # line breaks in the Markdown source do not matter
        return " ".join(path.read_text().split())

    text = flat(ROOT / "docs" / "theory.md")
    assert PAPER_TITLE in text
    assert PAPER_TITLE in flat(ROOT / "README.md")
    for source in ("Merritt, *Hydraulic Control Systems*, 1967",
                   "Jelali & Kroll, *Hydraulic Servo-systems*, 2003"):
        assert source in text, source
    assert re.search(r"^## (\d+\. )?Numerical scheme$", (ROOT / "docs" / "theory.md").read_text(),
                     re.M)


# docs/parameters.md is the generated parameter table ("[paper]" is a provenance tag there).
_TITLE_PENDING = {"docs/parameters.md"}  # generated table; its header names the paper's tags


def test_every_document_that_names_the_paper_gives_its_title():
    missing = []
    for p in _user_docs():
        rel = str(p.relative_to(ROOT))
        text = " ".join(p.read_text().replace("#", " ").split())
        if rel in _TITLE_PENDING or not re.search(r"\bthe paper\b", text, re.I):
            continue
        if PAPER_TITLE not in text:
            missing.append(rel)
    assert not missing, f"name the paper by its full title ({PAPER_TITLE!r}) in: {missing}"
    assert len(_user_docs()) - len(_TITLE_PENDING) >= 8
