"""The benchmark harness runs and writes a complete JSON report (no timing is asserted here).

``benchmarks/benchmark.py --quick`` is run once in a subprocess; the tests check the structure of
what it writes (every section, one entry per registry model, every figure finite and positive),
never the speed: timings belong to the benchmark, and this machine is shared.
"""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from servovalve.valves.registry import model_names

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "benchmark.py"


def _load_harness():
    spec = importlib.util.spec_from_file_location("servovalve_benchmark", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def harness():
    return _load_harness()


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    d = tmp_path_factory.mktemp("bench")
    out, md = d / "bench.json", d / "goals.md"
    p = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--json", str(out),
                        "--markdown", str(md)], capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(out.read_text()), p.stdout, md.read_text(), d


def _positive(x, where: str) -> None:
    assert isinstance(x, (int, float)) and not isinstance(x, bool), f"{where}: {x!r}"
    assert math.isfinite(x) and x > 0, f"{where} = {x!r} must be finite and positive"


def _stat(s: dict, where: str) -> None:
    for k in ("best", "median", "worst"):
        _positive(s[k], f"{where}.{k}")
    assert s["n"] == len(s["samples"]) >= 1, where
    assert min(s["samples"]) <= s["median"] <= max(s["samples"]), where
    assert s["spread_pct"] >= 0, where


def test_report_has_machine_info(report):
    r, *_ = report
    assert r["schema"] == "servovalve-benchmarks/1" and r["quick"] is True
    m = r["machine"]
    for k in ("cpu_model", "python", "numpy", "numba", "servovalve", "date_utc"):
        assert isinstance(m[k], str) and m[k], k
    _positive(m["logical_cores"], "logical_cores")
    assert m["git_commit"] is None or len(m["git_commit"]) == 40


def test_bench_and_maps_have_one_entry_per_registry_model(report):
    r, *_ = report
    names = list(model_names())
    assert r["models"] == names
    assert list(r["bench"]["models"]) == names
    assert list(r["maps"]["models"]) == names
    assert r["bench"]["record_dt_none"] == r["bench"]["t_end"]
    for n, b in r["bench"]["models"].items():
        _stat(b["record_default"], f"bench.{n}.record_default")
        _stat(b["record_none"], f"bench.{n}.record_none")
        # a percentage of throughput lost: below 100 % by construction, of either sign
        assert math.isfinite(b["record_cost_pct"]) and b["record_cost_pct"] < 100
        _positive(b["run_1s_ms"], f"bench.{n}.run_1s_ms")
        _stat(b["fast_record_none"], f"bench.{n}.fast_record_none")  # numerics.fast_math
        _positive(b["fast_speedup"], f"bench.{n}.fast_speedup")
    for n, mp in r["maps"]["models"].items():
        _positive(mp["points"], f"maps.{n}.points")
        _stat(mp["points_per_s"], f"maps.{n}.points_per_s")


def test_startup_and_batch_figures_are_positive(report):
    r, *_ = report
    s = r["startup"]
    _stat(s["python_pass_s"], "python_pass_s")
    _stat(s["import_raw_s"], "import_raw_s")
    _stat(s["cli_simulate_s"], "cli_simulate_s")
    assert s["import_s"] == pytest.approx(s["import_raw_s"]["best"] - s["python_pass_s"]["best"])
    b = r["batch"]
    assert b["threads"] >= 1
    for key in ("c5q_lanes", "hf_lanes"):
        # the lane-kernel figure uses kernel internals: n/a is allowed, but then says why
        if b[key]["sample_steps_per_s"] is None:
            assert b[key]["error"]
        else:
            _positive(b[key]["sample_steps_per_s"], key)
            _positive(b[key]["seconds"], key)
    e = b["c5q_end_to_end"]
    for k in ("runs", "prepare_s", "kernel_s", "total_s", "total_s_per_10000",
              "sample_steps_per_s"):
        _positive(e[k], f"c5q_end_to_end.{k}")
    assert e["total_s"] >= e["kernel_s"]
    _positive(b["hf_batch"]["sample_steps_per_s"], "hf_batch")
    assert "compile" not in r  # off unless --compile


def test_goals_table_covers_every_goal(report, harness):
    r, stdout, md, _ = report
    keys = [g.key for g in harness.GOALS]
    assert [g["key"] for g in r["goals"]] == keys
    for g in r["goals"]:
        assert g["status"] in ("pass", "miss", "n/a")
        if g["key"] in ("compile", "demo"):  # measured with --compile only
            assert g["status"] == "n/a" and g["measured"] is None
        else:
            assert g["status"] != "n/a", g
    assert "speed goals:" in stdout
    assert md.count("\n| ") == len(keys) + 1  # header + one row per goal


def test_no_temporary_file_is_left_behind(report):
    *_, d = report
    assert sorted(p.name for p in d.iterdir()) == ["bench.json", "goals.md"]


def _fake_startup(value: float) -> dict:
    return {"startup": {"import_s": value, "cli_simulate_s": {"best": value}}}


def test_goal_status_follows_the_comparison(harness):
    by_key = {g.key: g for g in harness.GOALS}
    limit = by_key["import"].target
    for value, status in ((limit * 0.5, "pass"), (limit, "pass"), (limit * 1.01, "miss")):
        rows = {g["key"]: g for g in harness.evaluate_goals(_fake_startup(value))}
        assert rows["import"]["status"] == status
        assert rows["import"]["measured"] == value
        assert rows["bench_hf"]["status"] == "n/a"  # not in the fake results
    # a higher-is-better goal
    hf = by_key["bench_hf"].target
    for rate, status in ((hf * 2, "pass"), (hf * 0.99, "miss")):
        res = {"bench": {"models": {"HF": {"record_default": {"best": rate},
                                           "record_cost_pct": 1.0}}}}
        rows = {g["key"]: g for g in harness.evaluate_goals(res)}
        assert rows["bench_hf"]["status"] == status
        assert rows["record_cost"]["status"] == "pass"


def test_unknown_section_is_a_usage_error():
    p = subprocess.run([sys.executable, str(SCRIPT), "--only", "bench,nope"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "nope" in p.stderr


def test_lane_kernel_figure_is_na_when_the_kernel_internals_change(harness, monkeypatch):
    from servovalve.bench import kernel as K

    monkeypatch.delattr(K, "lanes_entry")
    lanes = harness.lanes_or_na("C5q", 32, 1, 1)
    assert lanes["sample_steps_per_s"] is None and "lanes_entry" in lanes["error"]
    # the goal then falls back to simulate_batch's compiled-call throughput, and says so
    res = {"batch": {"threads": 2, "c5q_lanes": lanes, "hf_lanes": lanes,
                     "c5q_end_to_end": {"runs": 10_000, "sample_steps_per_s": 6e8,
                                        "total_s_per_10000": 3.0},
                     "hf_batch": {"runs": 640, "sample_steps_per_s": 1e7}}}
    rows = {g["key"]: g for g in harness.evaluate_goals(res)}
    assert rows["batch_c5q_lanes"]["measured"] == 6e8
    assert rows["batch_c5q_lanes"]["status"] == "pass"
    assert "n/a" in rows["batch_c5q_lanes"]["note"]
    assert rows["batch_hf"]["measured"] == 1e7 and rows["batch_hf"]["status"] == "miss"
    assert rows["batch_c5q_10000"]["status"] == "pass"


def test_pin_to_a_cpu_this_process_cannot_use_is_a_usage_error():
    import os

    if not hasattr(os, "sched_getaffinity"):
        pytest.skip("--pin is Linux only")
    bad = max(os.sched_getaffinity(0)) + 1000
    p = subprocess.run([sys.executable, str(SCRIPT), "--only", "bench", "--pin", str(bad)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and f"--pin {bad}" in p.stderr


def test_the_quick_report_records_that_it_was_not_pinned(report):
    r, *_ = report
    assert r["bench"]["pin"] is None


def test_bare_chain_benchmark_runs_and_reports_every_model_against_c5q():
    script = SCRIPT.parent / "chain.py"
    p = subprocess.run([sys.executable, str(script), "--models", "C5q,SQ", "--rounds", "1",
                        "--steps", "2000"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    rows = {ln.split()[0]: ln.split() for ln in p.stdout.splitlines()[2:] if ln.strip()}
    assert set(rows) == {"C5q", "SQ"}, p.stdout
    assert float(rows["C5q"][3]) == 1.0
    for name, (_, rate, ns, ratio) in rows.items():
        assert float(rate) > 0 and float(ns) > 0 and float(ratio) > 0, (name, p.stdout)
