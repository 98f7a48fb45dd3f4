"""The Hopsan peer benchmark: its model file is generated from the scenario, and it skips
cleanly without a hopsancli (running Hopsan itself is the benchmark's job, not a test's)."""

from __future__ import annotations

import importlib.util
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from servovalve.bench import default_scenario

_PATH = Path(__file__).resolve().parent.parent / "benchmarks" / "peer_hopsan.py"


@pytest.fixture(scope="module")
def peer():
    spec = importlib.util.spec_from_file_location("peer_hopsan", _PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_skipped_without_hopsancli(peer, monkeypatch, capsys, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.delenv("SERVOVALVE_HOPSANCLI", raising=False)
    assert peer.main([]) == 0
    assert "skipped (no hopsancli on PATH" in capsys.readouterr().out
    monkeypatch.setenv("SERVOVALVE_HOPSANCLI", str(tmp_path / "none"))
    assert peer.main([]) == 0
    assert "is not an executable file" in capsys.readouterr().out


def test_the_model_file_is_the_scenario(peer):
    sc = default_scenario()
    root = ET.fromstring(peer.model_xml(sc, 1e-5, 1.0))
    comps = {c.get("name"): c for c in root.iter("component")}
    prm = {n: {q.get("name"): float(q.get("value")) for q in c.iter("parameter")}
           for n, c in comps.items()}
    j = sc.jack
    assert prm["mass"]["m"] == j.mass and prm["mass"]["f_s#Value"] == j.fsj
    assert prm["mass"]["x_max#Value"] == j.xj_max and prm["mass"]["x_min#Value"] == -j.xj_max
    # the bench's chamber volumes V0 +- A XJ, from the cylinder's V_1 + A1 x, V_2 + A2 (sl - x)
    cyl = prm["jack"]
    assert cyl["V_1#Value"] == j.v0
    assert cyl["V_2#Value"] + j.a2 * cyl["s_l#Value"] == pytest.approx(j.v0, rel=1e-12)
    assert prm["valve"]["x_vmax#Value"] == sc.ehsv.xs_max
    assert prm["ga"]["k#Value"] == pytest.approx(sc.controller.ga * sc.ehsv.xs_max
                                                 / sc.ehsv.imax, rel=1e-12)
    # the command's steps sum to the profile's final value
    com = [p for n, p in prm.items() if n.startswith("com_step")]
    final = float(sc.com.v[-1])
    assert sum(p["y_0#Value"] + p["y_A#Value"] for p in com) == pytest.approx(final, abs=1e-15)
    ends = {(c.get("startcomponent"), c.get("endcomponent")) for c in root.iter("connect")}
    assert ("valve", "jack") in ends and ("jack", "mass") in ends
    assert ("imax", "valve") in ends  # the saturated controller output drives the spool
