"""Scenario files: the shipped default, overrides, and clear errors naming the key."""

from __future__ import annotations

import csv
import io

import pytest
from click.testing import CliRunner

from servovalve.bench import Scenario, default_scenario, load_scenario
from servovalve.params import ParameterError


def test_default_scenario_is_the_papers():
    sc = default_scenario()
    assert sc.jack.mass == 10.0
    assert sc.fr(0.1) == 0.0 and sc.fr(0.2) == 4000.0 and sc.fr(0.9) == 4000.0
    assert sc.psr(0.3) == 20e6 and sc.psr(0.4) == 2e6 and sc.psr(0.46) == 20e6
    assert sc.com(0.005) == 0 and sc.com(0.1) == 0.02 and sc.com(0.5) == 0.04
    assert sc.com(0.8) == -0.02
    assert sc.n_steps == 100_000
    # the scenario's back-drive condition (docs/theory.md §8): PSR_low·AJ < FR − FSJ
    assert sc.psr.min() * sc.jack.area < 4000.0 - sc.jack.fsj


def test_scenario_round_trips_through_its_dict():
    sc = default_scenario().updated(jack={"mass": 20.0})
    back = Scenario.from_dict(sc.to_dict())
    assert back.jack.mass == 20.0
    assert back.to_dict() == sc.to_dict()


def test_file_overrides_only_what_it_names(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[scenario]\nname = "heavy"\n[jack]\nmass = 50.0\n[profiles.fr]\n'
                 't = [0.0, 0.5]\nv = [0.0, 1000.0]\n')
    sc = load_scenario(p)
    assert sc.name == "heavy" and sc.jack.mass == 50.0 and sc.jack.cj == 1000.0
    assert sc.fr(0.25) == pytest.approx(500.0)


@pytest.mark.parametrize(
    "text, match",
    [
        ("[jack]\nmas = 3.0\n", r"unknown parameter\(s\) jack\.mas"),
        ("[jak]\nmass = 3.0\n", r"unknown scenario section\(s\) jak"),
        ("[jack]\nmass = -3.0\n", r"jack\.mass = -3 kg is out of range \(0, 1e\+06\] kg"),
        ("[jack]\nmass = 'ten'\n", r"jack\.mass = 'ten' must be a number"),
        ("[numerics]\ndt = 0.0\n", r"numerics\.dt = 0 s is out of range"),
        ("[profiles.psr]\ninitial = -1.0\n", r"profiles\.psr: supply pressure must be >= 0"),
        ("[profiles.fr]\nt = [0.0, 1.0]\n", r"profiles\.fr: t given without v; give either"),
        ("[profiles.zz]\ninitial = 1.0\n", r"unknown profile\(s\) profiles\.zz"),
        ("[scenario]\ngains = 'guess'\n", r"scenario\.gains = 'guess'"),
        ("[scenario]\nnam = 'x'\n", r"scenario\.nam"),
        ("[gains]\ngpp = 1.0\n", r"gains\.gpp"),
        ("[jack\n", r"not valid TOML"),
        ("[jack]\ndt = 1e-5\n", r"jack\.dt.*\(dt belongs to \[numerics\]\)"),
        ("[jack]\nmas = 3.0\n", r"did you mean jack\.mass\?"),
        ("mass = 20.0\n", r"mass = 20.0 is not a table.*mass belongs to \[jack\]"),
        ("name = 'x'\n", r"name belongs to \[scenario\]"),
        ("[com]\ninitial = 0.0\n", r"profiles go under \[profiles\.com\]"),
        ("[numerics]\ntend = 2.0\n", r"did you mean numerics\.t_end\?"),
    ],
)
def test_bad_scenario_files_fail_naming_the_key(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ParameterError, match=match):
        load_scenario(p)


def test_missing_scenario_file_is_a_clear_error(tmp_path):
    with pytest.raises(ParameterError, match="does not exist"):
        load_scenario(tmp_path / "nope.toml")


def test_gains_table_overrides_the_derived_gains():
    sc = default_scenario().updated(gains={"clk": 1e-12})
    v = sc.valve()
    assert v.gains.clk == 1e-12
    assert v.gains.gp == pytest.approx(default_scenario().valve().gains.gp)


def test_values_a_scenario_writes_carry_its_provenance_the_papers_keep_their_tags(tmp_path):
    from servovalve.cli import main

    paper = {r["name"]: r["tag"] for r in default_scenario().parameter_rows()}
    assert paper["jack.mass"] == "[paper]" and paper["jack.cj"] != "[scenario]"
    sc = default_scenario().updated(jack={"mass": 20.0})
    rows = {r["name"]: r for r in sc.parameter_rows()}
    assert rows["jack.mass"]["tag"] == "[scenario]" and rows["jack.mass"]["value"] == 20.0
    assert rows["jack.cj"]["tag"] == paper["jack.cj"]  # not written: the table's tag
    f = tmp_path / "s.toml"
    f.write_text("[jack]\nmass = 20.0\n")
    r = CliRunner().invoke(main, ["params", "--format", "csv", "--scenario", str(f),
                                  "--set", "jack.cj=1600"])
    assert r.exit_code == 0, r.output
    tab = {row["name"]: row for row in csv.DictReader(io.StringIO(r.output))}
    assert tab["jack.mass"]["value"] == "20" and tab["jack.mass"]["tag"] == "[scenario]"
    assert tab["jack.cj"]["value"] == "1600" and tab["jack.cj"]["tag"] == "[scenario]"
    assert tab["jack.fsj"]["tag"] == paper["jack.fsj"]


def test_base_is_read_from_a_file_and_refused_as_an_override(tmp_path):
    from servovalve.cli import main

    f = tmp_path / "s.toml"
    f.write_text('[scenario]\nbase = "none"\n[jack]\nmass = 20.0\n')
    sc = load_scenario(f)
    assert sc.jack.mass == 20.0 and sc.com.max() == 0.0  # nothing of the paper's profiles
    with pytest.raises(ParameterError, match=r"scenario\.base = 'none' cannot change"):
        default_scenario().updated(scenario={"base": "none"})
    r = CliRunner().invoke(main, ["params", "--set", "scenario.base=none"])
    assert r.exit_code == 1 and "scenario.base" in r.output and "Traceback" not in r.output
