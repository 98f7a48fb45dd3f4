"""Documentation generated from the parameter tables stays in sync with them."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner

from servovalve.cli import main

DOC = Path(__file__).resolve().parents[1] / "docs" / "parameters.md"


def test_parameter_doc_matches_the_parameter_tables():
    table = CliRunner().invoke(main, ["params", "--format", "md"]).output.strip()
    assert table in DOC.read_text(), (
        "docs/parameters.md is stale: regenerate it with `servovalve params --format md`")
