"""The random probe (benchmarks/probe.py) runs in its tiny mode and writes a complete report.

Only the structure of the report is checked (every model, every class, counts that add up,
reproducers that are valid scenario files), never the probe's findings: those are the probe's
output for the lead to read. Its building blocks are checked directly: draws stay inside the
declared ranges, a reproducer reads back as the same scenario, and the plausibility checker
flags records that break the physics it encodes.
"""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from servovalve.bench import default_scenario, load_scenario
from servovalve.params import Bounds, parameter_rows
from servovalve.valves.registry import model_names

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "probe.py"


@pytest.fixture(scope="module")
def probe():
    spec = importlib.util.spec_from_file_location("servovalve_probe", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("probe") / "probe.json"
    cp = subprocess.run([sys.executable, str(SCRIPT), "--tiny", "--json", str(out)],
                        capture_output=True, text=True, timeout=600)
    assert cp.returncode == 0, cp.stderr[-3000:]
    assert "Traceback" not in cp.stderr
    assert "| model |" in cp.stdout  # the markdown summary
    return json.loads(out.read_text())


def test_report_schema(report, probe):
    assert report["schema"] == probe.SCHEMA
    cfg = report["config"]
    assert cfg["tiny"] is True and cfg["models"] == model_names()
    rnd = report["random"]
    assert set(rnd["counts"]) == set(model_names())
    for m, c in rnd["counts"].items():
        assert set(c) == set(probe.CLASSES), m
        assert all(isinstance(v, int) and v >= 0 for v in c.values())
        assert sum(c.values()) == cfg["sets"], m  # every parameter set classified once per model
    # drawn = every model of every set; valid = accepted and run (whatever its outcome)
    assert rnd["sets"] == cfg["sets"] and rnd["drawn"] == cfg["sets"] * len(model_names())
    ran = ("failed", "ok", "warned", "silently_wrong")
    assert rnd["valid"] == sum(c[k] for c in rnd["counts"].values() for k in ran)
    by_draw = rnd["counts_by_draw"]
    assert set(by_draw) == {"wide", "accepted", "near"}
    assert sum(sum(c.values()) for c in by_draw.values()) == cfg["sets"] * len(model_names())
    for key in ("compiled_seconds", "cpu_seconds", "sample_steps"):
        assert math.isfinite(rnd[key]) and rnd[key] >= 0
    d = rnd["dt4"]
    assert d["gross"] <= d["compared"]
    se = rnd["simulation_error"]
    assert se["named"] + len(se["bad"]) == se["checked"]
    assert 0 <= se["spurious"] <= se["checked"]
    assert set(rnd["notes"]) == {"supply_above_beta", "step_warned"}
    assert 0 <= rnd["notes"]["step_warned"] <= rnd["valid"]
    # the step check's tally on the runs compared at dt/4: every one counted once
    assert sum(v for k, v in d["step_check"].items() if not k.startswith("estimate")) \
        == d["compared"]
    for f in rnd["findings"]:
        assert {"kind", "model", "case", "toml"} <= set(f)
        assert f["model"] in model_names()
        tomllib.loads(f["toml"])  # every reproducer is a valid TOML file


def test_report_documents_bounds(report):
    b = report["bounds"]
    for key in ("finite", "stroke", "pressure", "compressibility (C5q, HF)", "speed (flow)",
                "speed (energy)", "load", "dt/4"):
        assert key in b and len(b[key]) > 10, key


def test_invalid_inputs_section(report):
    inv = report["invalid"]
    for key in ("api_parameters", "api_profiles", "api_calls", "toml_api"):
        assert set(inv[key]) == {"named", "unnamed", "other", "accepted"}, key
    assert set(inv["cli"]) == {"clean_error", "traceback", "exit_0"}
    assert set(inv["process"]) == {"clean_error", "traceback", "exit_0"}
    total = sum(sum(inv[k].values()) for k in ("api_parameters", "api_profiles", "api_calls",
                                                 "toml_api", "cli", "process"))
    assert inv["total"] == total > 0
    for b in inv["bad"]:
        assert {"where", "input", "outcome"} <= set(b)


def test_draws_inside_declared_ranges(probe):
    rng = np.random.default_rng(1)
    for r in parameter_rows():
        for _ in range(200):
            x = probe.draw_value(rng, r["bounds"])
            if r["bounds"] == "true/false":
                assert isinstance(x, bool)
            else:
                assert Bounds.parse(r["bounds"]).contains(x), (r["name"], x)
    for _ in range(200):
        num = probe.draw_numerics(rng)
        assert probe.DT_RANGE[0] <= num["dt"] <= probe.DT_RANGE[1]
        assert num["t_end"] / num["dt"] <= probe.MAX_STEPS * (1 + 1e-9) or \
            num["t_end"] == probe.T_END_RANGE[0]


def test_reproducer_reads_back_as_the_same_scenario(probe, tmp_path):
    rng = np.random.default_rng(3)
    base = default_scenario()
    n = 0
    while n < 5:
        c = probe._draw_case(rng, base, 0, "near")
        if c.error is not None:
            continue
        p = tmp_path / f"r{n}.toml"
        p.write_text(probe.to_toml(c.overrides))
        back = load_scenario(p)
        assert back.to_dict()["profiles"] == c.scenario.to_dict()["profiles"]
        for sec in ("fluid", "supply", "hf", "ehsv", "controller", "jack", "numerics"):
            assert getattr(back, sec) == getattr(c.scenario, sec), sec
        assert back.gains_overrides == c.scenario.gains_overrides
        n += 1


def _record(sc, n=200):
    z = np.zeros(n + 1)
    return {"XJ": z.copy(), "DXJ": z.copy(), "P12": z.copy(), "P1": z.copy(), "P2": z.copy(),
            "FR": z.copy(), "PSR": np.full(n + 1, sc.psr.max()), "XS": z.copy()}


def test_checker_flags_broken_physics(probe):
    sc = default_scenario().updated(numerics={"dt": 1e-5, "t_end": 0.002, "record_dt": 1e-5})
    gains = sc.valve().gains
    rec = _record(sc)
    assert probe.check_run("C5q", sc, gains, rec) == []  # at rest: plausible
    bad = {k: v.copy() for k, v in rec.items()}
    bad["XJ"][50] = 1.5 * sc.jack.xj_max
    assert any("stroke" in m for m in probe.check_run("C5q", sc, gains, bad))
    bad = {k: v.copy() for k, v in rec.items()}
    bad["P12"][50:60] = 50 * sc.psr.max()  # a sustained pressure no force explains
    assert any("P12" in m for m in probe.check_run("C2", sc, gains, bad))
    bad = {k: v.copy() for k, v in rec.items()}
    bad["P1"][10] = math.nan
    assert any("non-finite" in m for m in probe.check_run("HF", sc, None, bad))
    bad = {k: v.copy() for k, v in rec.items()}
    bad["P2"][10:20] = sc.fluid.p_cav - 1e5  # below the cavitation floor
    assert any("cavitation" in m for m in probe.check_run("HF", sc, None, bad))
    bad = {k: v.copy() for k, v in rec.items()}
    bad["P12"][20:30] = 2.0 * sc.fluid.beta  # a chamber would have lost its whole volume
    assert any("bulk modulus" in m for m in probe.check_run("C5q", sc, gains, bad))
    bad = {k: v.copy() for k, v in rec.items()}
    bad["DXJ"][:] = 100.0  # far beyond the valve's largest flow / area (and constant: a = 0)
    bad["DXJ"][0] = 0.0
    assert any("valve-flow" in m for m in probe.check_run("C5", sc, gains, bad))


def test_valid_mode_draws_until_enough_runs_ran(probe):
    rep = probe.probe(0, 5, ["C5q"], 0.0, log=lambda *a: None, valid=6)
    assert rep["valid"] >= 6 and rep["drawn"] == rep["sets"]
    c = rep["counts"]["C5q"]
    assert sum(c.values()) == rep["sets"]
    assert c["failed"] + c["ok"] + c["warned"] + c["silently_wrong"] == rep["valid"]
    # the last set drawn is the one that reached the target: one fewer would not have
    fewer = probe.probe(rep["sets"] - 1, 5, ["C5q"], 0.0, log=lambda *a: None)
    assert fewer["valid"] < 6
