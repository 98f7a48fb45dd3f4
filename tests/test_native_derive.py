"""The native export's derivation (``servovalve.native.derive``): scenario parameters -> the
packed parameters and the state at rest, compiled from the functions ``pack_values`` calls.

Compared with ``pack`` / ``initial_state`` bit for bit, except the EHSV's discrete update when
the EHSV or dt changes: Python's is scipy's matrix exponential, the export's a balanced Taylor
series (measured against 60-digit arithmetic: the export's entries within 6e-16 relative,
scipy's up to 3e-10 on the spool's input column), so those twelve values agree to scipy's
rounding (2e-9 relative bounds it here).
"""

from __future__ import annotations

import ctypes
import dataclasses

import numpy as np
import pytest

from servovalve.bench import default_scenario
from servovalve.bench import layout as LY
from servovalve.bench.run import initial_state, pack, run_valve
from servovalve.native import derive as D
from servovalve.params import ParameterError
from servovalve.valves.registry import get_model, model_names

MODELS = model_names()
EHSV_UPDATE = {f"phi{r}{c}" for r in range(3) for c in range(3)} | {"gam0", "gam1", "gam2"}


def _compiled(kind):
    from numba import cfunc

    return cfunc(D._signature(), error_model="numpy", nopython=True)(D.derive_function(kind))


def _ptr(a):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def _derive(cf, model, sc0, sc):
    m = get_model(model)
    v0 = run_valve(m, sc0)
    base = np.concatenate([pack(m, sc0, v0), initial_state(m, sc0, v0)])
    u0 = np.array(D.input_values(m, sc0, v0))
    k = np.array(D.constant_values(m, sc0, v0))
    u = np.array(D.input_values(m, sc, run_valve(m, sc)))
    prm, st, w = np.zeros(LY.N_PRM), np.zeros(LY.N_STATE), np.zeros(68)
    status = cf.ctypes(_ptr(u), _ptr(u0), _ptr(k), _ptr(base), _ptr(prm), _ptr(st), _ptr(w))
    return status, prm, st


def _derive_u(cf, m, sc0, u):
    """derive's status for the input values ``u`` (:data:`~servovalve.native.derive.INPUTS`
    order) of an export of ``sc0`` (a change Python refuses has no scenario to read them
    from)."""
    v0 = run_valve(m, sc0)
    base = np.concatenate([pack(m, sc0, v0), initial_state(m, sc0, v0)])
    u0 = np.array(D.input_values(m, sc0, v0))
    k = np.array(D.constant_values(m, sc0, v0))
    u = np.array(u, dtype=float)
    prm, st, w = np.zeros(LY.N_PRM), np.zeros(LY.N_STATE), np.zeros(68)
    return cf.ctypes(_ptr(u), _ptr(u0), _ptr(k), _ptr(base), _ptr(prm), _ptr(st), _ptr(w))


def _check(model, sc, prm, st):
    m = get_model(model)
    v = run_valve(m, sc)
    ref, rst = pack(m, sc, v), initial_state(m, sc, v)
    for i, n in enumerate(LY.PARAM_NAMES):
        if n in EHSV_UPDATE:
            assert prm[i] == pytest.approx(ref[i], rel=2e-9, abs=0.0), (model, n)
        else:
            assert prm[i] == ref[i], (model, n, prm[i], ref[i])
    assert np.array_equal(st, rst), (model, [n for n, a, b in zip(LY.STATES, st, rst,
                                                                  strict=True) if a != b])


def random_change(model, seed):
    """A seeded random change of the tunable parameters (jack, controller, EHSV, dt, oil, and
    the formulation's own) within their tables' ranges, keeping the spool's rest position."""
    rng = np.random.default_rng(seed)
    sc = default_scenario()
    fsj = float(rng.uniform(0.0, 600.0))
    a = float(rng.uniform(5e-4, 1.3e-3))  # a·xj_max stays below v0
    ports = get_model(model).strategy.has_ports
    changes = {
        "jack": {"mass": float(rng.uniform(1.0, 50.0)), "fsj": fsj,
                 "fdj": float(rng.uniform(0.0, fsj)), "cj": float(rng.uniform(0.0, 5000.0)),
                 "a1": a, "a2": float(rng.uniform(5e-4, 1.3e-3)) if ports else a,
                 "eta_opp": float(rng.uniform(0.5, 1.0)), "eta_aid": float(rng.uniform(0.5, 1.0))},
        "controller": {"ga": float(rng.uniform(0.5, 5.0))},
        "ehsv": {"w_tm": float(rng.uniform(1500.0, 6000.0)),
                 "hysteresis": float(rng.uniform(0.0, 3.0)),
                 "threshold": float(rng.uniform(0.0, 1.0))},
        "numerics": {"dt": float(rng.choice([5e-6, 1e-5, 2e-5]))},
        "fluid": {"beta": float(rng.uniform(8e8, 1.6e9))},
    }
    if "gains.gp" in D.tunable(get_model(model), sc):
        g = sc.valve().gains
        changes["gains"] = {"gp": g.gp * float(rng.uniform(0.5, 2.0)),
                            "gq": g.gq * float(rng.uniform(0.5, 2.0))}
    if "gains.ql" in D.tunable(get_model(model), sc):  # SQ's null band and its rest
        changes["gains"]["ql"] = sc.valve().gains.ql * float(rng.uniform(0.5, 2.0))
        changes["ehsv"]["xs_bias"] = float(rng.uniform(-5e-6, 5e-6))
    if "supply.pr" in D.tunable(get_model(model), sc):
        changes["supply"] = {"pr": float(rng.uniform(0.0, 5e5))}
    if "fluid.p_cav" in D.tunable(get_model(model), sc):
        changes["fluid"]["p_cav"] = float(rng.uniform(-1e5, -5e4))
    if "supply.psr_nom" in D.tunable(get_model(model), sc):
        changes.setdefault("supply", {})["psr_nom"] = float(rng.uniform(1e7, 3e7))
    if "hf.c_r" in D.tunable(get_model(model), sc) and D.gains_derived(get_model(model), sc):
        # the gains from the HF geometry, the oil and the nominal supply
        changes.pop("gains", None)
        changes["hf"] = {"c_r": float(rng.uniform(1e-6, 5e-6)), "w": float(rng.uniform(3e-3, 9e-3)),
                         "cd": float(rng.uniform(0.6, 0.7)), "clk": float(rng.uniform(0.0, 1e-12))}
        changes["fluid"].update(rho=float(rng.uniform(800.0, 900.0)),
                                mu=float(rng.uniform(0.01, 0.04)),
                                pvap=float(rng.uniform(1e3, 5e4)))
    elif "hf.c_r" in D.tunable(get_model(model), sc):  # the geometry and the oil of the edges
        changes["hf"] = {"c_r": float(rng.uniform(1e-6, 5e-6)), "w": float(rng.uniform(3e-3, 9e-3)),
                         "lap_s1": float(rng.uniform(-2e-6, 2e-6)),
                         "lap_2r": float(rng.uniform(-2e-6, 2e-6)),
                         "clk": float(rng.uniform(0.0, 1e-12))}
        changes["fluid"].update(rho=float(rng.uniform(800.0, 900.0)),
                                mu=float(rng.uniform(0.01, 0.04)))
        changes["ehsv"]["xs_bias"] = float(rng.uniform(-5e-6, 5e-6))
        changes.setdefault("supply", {})["pr"] = float(rng.uniform(0.0, 5e5))
    return sc.updated(**changes)


def test_the_paper_scenario_derives_bit_for_bit_for_c5q():
    sc = default_scenario()
    m = get_model("C5q")
    cf = _compiled(int(pack(m, sc, run_valve(m, sc))[LY.I.kind]))
    status, prm, st = _derive(cf, "C5q", sc, sc)
    assert status == 0
    assert np.array_equal(prm, pack(m, sc, run_valve(m, sc)))
    sc2 = sc.updated(jack={"mass": 12.0}, controller={"ga": 2.0})
    status, prm, st = _derive(cf, "C5q", sc, sc2)
    assert status == 0
    _check("C5q", sc2, prm, st)
    # the EHSV and dt unchanged: the export's discrete update (scipy's) is kept, so every
    # value is bit-identical
    assert np.array_equal(prm, pack(m, sc2, run_valve(m, sc2)))


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_derived_values_equal_pack_values_on_20_random_changes(model):
    sc = default_scenario()
    m = get_model(model)
    cf = _compiled(int(pack(m, sc, run_valve(m, sc))[LY.I.kind]))
    status, prm, st = _derive(cf, model, sc, sc)
    assert status == 0 and np.array_equal(prm, pack(m, sc, run_valve(m, sc)))
    for seed in range(20):
        sc2 = random_change(model, seed)
        status, prm, st = _derive(cf, model, sc, sc2)
        assert status == 0, (model, seed)
        _check(model, sc2, prm, st)


@pytest.mark.slow
def test_coil_and_lines_derive_as_pack_does():
    for model, change in (("C5q", {"coil": {"on": True}}), ("HF", {"line": {"l1": 0.5,
                                                                           "l2": 0.7}})):
        sc = default_scenario().updated(**change)
        m = get_model(model)
        cf = _compiled(int(pack(m, sc, run_valve(m, sc))[LY.I.kind]))
        extra = ({"coil": {"r20": 60.0, "temperature": 350.0, "v_max": 10.0}}
                 if "coil" in change else {"line": {"l1": 0.9, "l2": 0.6, "bore": 8e-3}})
        sc2 = sc.updated(jack={"mass": 20.0}, **extra)
        status, prm, st = _derive(cf, model, sc, sc2)
        assert status == 0
        _check(model, sc2, prm, st)
        if "line" in change:  # a line too short for dt: refused as pack refuses it
            bad = {"line": {"l1": 0.9, "l2": 0.3}}
            with pytest.raises(ParameterError, match="too coarse for the lines"):
                pack(m, sc.updated(**bad), run_valve(m, sc))
            status, *_ = _derive(cf, model, sc, sc.updated(**bad))
            assert status == D.LINE_DT


@pytest.mark.slow
def test_sq_derives_its_null_band_and_rest_state():
    """SQ's orifice constants, null band and port pressures at rest follow the gains, the
    spool's rest position and the leak as pack_values and initial_state do; with a cross-port
    leak on the stand (gains.ql_clk > 0) the band's opening is the export's, a gain that moves
    it refused; a pressure gain beyond what the leakage allows refused as the tables refuse it."""
    sc = default_scenario()
    m = get_model("SQ")
    cf = _compiled(int(pack(m, sc, run_valve(m, sc))[LY.I.kind]))
    for change in ({"ehsv": {"xs_bias": 1e-6}},
                   {"gains": {"ql": 0.0, "gp": 2e11}, "ehsv": {"xs_bias": -2e-6}},
                   {"gains": {"clk": 2e-12, "gq": 0.4}, "supply": {"pr": 3e5}}):
        sc2 = sc.updated(**change)
        status, prm, st = _derive(cf, "SQ", sc, sc2)
        assert status == 0, change
        _check("SQ", sc2, prm, st)
    g = sc.valve().gains
    big = {"gains": {"gp": g.gp * 60.0}}  # r = 0.19 at the paper's gains
    with pytest.raises(ParameterError, match="null flow-gain ratio"):
        pack(m, sc.updated(**big), run_valve(m, sc.updated(**big)))
    assert _derive(cf, "SQ", sc, sc.updated(**big))[0] == D.PACKED_REFUSED
    leak = sc.updated(gains={"ql_clk": 2e-14})
    status, prm, st = _derive(cf, "SQ", leak, leak.updated(jack={"mass": 9.0},
                                                           ehsv={"xs_bias": 1e-6}))
    assert status == 0
    _check("SQ", leak.updated(jack={"mass": 9.0}, ehsv={"xs_bias": 1e-6}), prm, st)
    assert _derive(cf, "SQ", leak, leak.updated(gains={"gp": g.gp * 1.1}))[0] == D.PACKED_KEPT


@pytest.mark.slow
def test_analytic_gains_derive_from_the_hf_geometry_as_pack_does():
    """The analytic gains follow hf.*, the oil and supply.psr_nom as analytic_gains gives them;
    a gain the scenario sets stays its own; gains beyond their range are refused as the
    Python side refuses them."""
    sc = default_scenario()
    m = get_model("C5")
    cf = _compiled(int(pack(m, sc, run_valve(m, sc))[LY.I.kind]))
    geo = {"hf": {"w": 7e-3, "c_r": 3.3e-6, "cd": 0.65, "clk": 4e-13},
           "fluid": {"rho": 870.0, "mu": 0.02, "pvap": 3e4}, "supply": {"psr_nom": 1.6e7}}
    for sc0 in (sc, sc.updated(gains={"gp": 1e12})):
        status, prm, st = _derive(cf, "C5", sc0, sc0.updated(**geo))
        assert status == 0
        _check("C5", sc0.updated(**geo), prm, st)
    assert prm[LY.I.gp] == 1e12  # the scenario's own gain
    bad = sc.updated(hf={"c_r": 1e-8})
    with pytest.raises(ParameterError, match="derived pressure gain"):
        run_valve(m, bad)
    v0 = run_valve(m, sc)
    base = np.concatenate([pack(m, sc, v0), initial_state(m, sc, v0)])
    u0 = np.array(D.input_values(m, sc, v0))
    u = u0.copy()
    u[D.INPUT_NAMES.index("hf.c_r")] = 1e-8
    k = np.array(D.constant_values(m, sc, v0))
    prm, st, w = np.zeros(LY.N_PRM), np.zeros(LY.N_STATE), np.zeros(68)
    assert cf.ctypes(_ptr(u), _ptr(u0), _ptr(k), _ptr(base), _ptr(prm), _ptr(st),
                     _ptr(w)) == D.GAINS_RANGE


#: equal under-laps of the four edges [m] (land wear)
_LAPS = {"lap_s1": -0.3e-6, "lap_1r": -0.3e-6, "lap_s2": -0.3e-6, "lap_2r": -0.3e-6}


def _random_oil_sq(model, sc, t, rng):
    """A seeded random change of what an export of ``sc`` lets tune among the oil, the supply,
    the HF geometry and SQ's stated leakage (``t``: its tunable list), with the jack and the
    spool's rest position."""
    ch = {"jack": {"mass": float(rng.uniform(1.0, 50.0))},
          "ehsv": {"xs_bias": float(rng.uniform(-3e-6, 3e-6))}}
    if "oil.air" in t:
        ch["oil"] = {"air": float(rng.uniform(0.0, 0.05)), "n_air": float(rng.uniform(1.0, 1.4))}
    if "oil.temperature" in t:
        ch["oil"]["temperature"] = float(rng.uniform(250.0, 370.0))
    if "hf.lap_s1" in t:
        laps = [float(rng.uniform(-0.8e-6, 0.5e-6)) for _ in range(4)]
        ch["hf"] = dict(zip(("lap_s1", "lap_1r", "lap_s2", "lap_2r"), laps, strict=True))
    if "hf.c_r" in t:
        ch.setdefault("hf", {}).update(c_r=float(rng.uniform(1.5e-6, 5e-6)),
                                       w=float(rng.uniform(3e-3, 9e-3)),
                                       cd=float(rng.uniform(0.6, 0.7)),
                                       clk=float(rng.uniform(0.0, 1e-12)))
    if "fluid.rho" in t:
        ch["fluid"] = {"rho": float(rng.uniform(800.0, 900.0)),
                       "mu": float(rng.uniform(0.01, 0.04))}
    if "fluid.re_cr" in t:
        ch.setdefault("fluid", {})["re_cr"] = float(rng.uniform(5.0, 30.0))
    if "gains.ql" in t:
        ch["gains"] = {"ql": 2.4e-6 * float(rng.uniform(0.5, 2.0))}
    if "supply.pr" in t:
        ch["supply"] = {"pr": float(rng.uniform(0.0, 5e5))}
    if "supply.psr_nom" in t:
        ch.setdefault("supply", {})["psr_nom"] = float(rng.uniform(1e7, 3e7))
    return sc.updated(**ch)


#: exports whose oil, supply or HF geometry the derivation takes: a named fluid (its ρ, μ, β
#: compiled), and SQ with its null leakage stated (its lap ratio, under-lap and analytic gains
#: compiled), healthy and worn
OIL_SQ_CASES = [("C5q", {"oil": {"fluid": 1}}), ("HF", {"oil": {"fluid": 3}}),
                ("linear", {"oil": {"fluid": 2, "temperature": 330.0}}),
                ("SQ", {"oil": {"fluid": 1}}), ("SQ", {"gains": {"ql": 2.4e-6}}),
                ("SQ", {"gains": {"ql": 2.4e-6}, "hf": _LAPS}),
                ("SQ", {"gains": {"ql": 2.4e-6}, "oil": {"fluid": 1}})]


@pytest.mark.slow
@pytest.mark.parametrize("model, base", OIL_SQ_CASES)
def test_the_oil_and_sqs_hf_geometry_derive_as_pack_does(model, base):
    """With a named fluid the oil's ρ, μ and β follow oil.temperature, oil.air, oil.n_air and
    the supply as ``Scenario.fluid_at`` gives them; SQ with gains.ql stated takes hf.* (the
    laps: its lap ratio and under-lap) and the oil: 20 seeded random changes each, bit for bit
    with pack and initial_state; a change Python refuses is refused (counted)."""
    m = get_model(model)
    sc = default_scenario().updated(**base)
    cf = _compiled(int(pack(m, sc, run_valve(m, sc))[LY.I.kind]))
    t = D.tunable(m, sc)
    status, prm, st = _derive(cf, model, sc, sc)
    assert status == 0
    _check(model, sc, prm, st)
    rng = np.random.default_rng(22)
    agreed = refused = 0
    for _ in range(20):
        sc2 = _random_oil_sq(model, sc, t, rng)
        try:
            v2 = run_valve(m, sc2)
        except ParameterError:  # the valve itself refused: no values to derive from
            refused += 1
            continue
        try:
            pack(m, sc2, v2)
            initial_state(m, sc2, v2)
        except ParameterError:
            refused += 1
            assert _derive(cf, model, sc, sc2)[0] != 0
            continue
        status, prm, st = _derive(cf, model, sc, sc2)
        assert status == 0
        _check(model, sc2, prm, st)
        agreed += 1
    assert agreed >= 15, (agreed, refused)


def test_the_oil_and_fitted_gains_in_the_tunable_list():
    """A named fluid puts oil.temperature, air, n_air in place of fluid.rho, mu, beta (the
    temperature and the supply only where everything ρ and μ enter is derived); fitted gains
    are fixed (an identification run), a gain the scenario sets stays its own; SQ's hf.* are
    tunable where gains.ql is stated."""
    sc = default_scenario()
    oil = sc.updated(oil={"fluid": 1})
    for model in ("C5q", "HF", "SQ"):
        t = D.tunable(get_model(model), oil)
        assert {"oil.air", "oil.n_air"} <= set(t)
        assert not {"fluid.rho", "fluid.mu", "fluid.beta", "oil.fluid", "oil.t_ref"} & set(t)
        assert ("oil.temperature" in t) == (model != "SQ")  # SQ's gains.ql reads μ and ρ
        assert ("supply.pr" in t) == (model != "SQ")
    fit = dataclasses.replace(sc, gains_mode="fit")
    t = D.tunable(get_model("C5"), fit)
    assert not any(n.startswith(("gains.", "hf.")) for n in t)
    assert "supply.psr_nom" not in t and "fluid.mu" not in t
    t = D.tunable(get_model("C5"), fit.updated(gains={"gp": 1e12}))
    assert "gains.gp" in t and "gains.gq" not in t
    sq = D.tunable(get_model("SQ"), sc.updated(gains={"ql": 2.4e-6}))
    assert {"hf.lap_s1", "hf.c_r", "fluid.mu", "fluid.re_cr", "supply.psr_nom"} <= set(sq)
    assert "gains.gp" not in sq  # derived from hf.c_r, as analytic_gains gives it
    assert not any(n.startswith("hf.") for n in D.tunable(get_model("SQ"), sc))


@pytest.mark.slow
def test_oil_and_sq_refusals_name_their_cause():
    """The named fluid's β too low for the supply (OIL_BETA), SQ's under-lap beyond its null
    band (PACKED_REFUSED): refused where Python refuses."""
    m = get_model("C5q")
    sc = default_scenario().updated(oil={"fluid": 1})
    cf = _compiled(int(pack(m, sc, run_valve(m, sc))[LY.I.kind]))
    # the load on a small jack beyond half the bulk modulus of the oil with 30 % air
    with pytest.raises(ParameterError, match="linear compressibility"):
        sc.updated(oil={"air": 0.3}, jack={"a1": 8e-6, "a2": 8e-6})
    u0 = D.input_values(m, sc, run_valve(m, sc))
    vals = dict(zip(D.INPUT_NAMES, u0, strict=True))
    vals.update({"oil.air": 0.3, "jack.a1": 8e-6, "jack.a2": 8e-6})
    assert _derive_u(cf, m, sc, [vals[n] for n in D.INPUT_NAMES]) == D.OIL_BETA
    vals["jack.a1"] = vals["jack.a2"] = 1e-5  # 4 kN on 1e-5 m^2: within it
    assert _derive_u(cf, m, sc, [vals[n] for n in D.INPUT_NAMES]) == 0
    m = get_model("SQ")
    sq = default_scenario().updated(gains={"ql": 2.4e-6})
    cf = _compiled(int(pack(m, sq, run_valve(m, sq))[LY.I.kind]))
    lap = -4e-6  # r = GP·a/PSR_nom − u/q <= 0 with gains.ql = 2.4e-6 m^3/s
    worn = sq.updated(hf={"lap_s1": lap, "lap_1r": lap, "lap_s2": lap, "lap_2r": lap})
    with pytest.raises(ParameterError, match="under-lap"):
        pack(m, worn, run_valve(m, worn))
    assert _derive(cf, "SQ", sq, worn)[0] == D.PACKED_REFUSED


def test_the_tunable_list_names_table_parameters_only():
    rows = {n for n, *_ in D.input_rows(D.INPUT_NAMES)}
    assert rows == set(D.INPUT_NAMES)
    for model in MODELS:
        t = D.tunable(get_model(model), default_scenario())
        assert "jack.mass" in t and "controller.ga" in t and "numerics.dt" in t
        assert not any(n.startswith("oil.") for n in t)
        # the HF geometry is tunable where the model's own law reads it (HF) or its gains are
        # derived from it in the export (the analytic gains of a law that reads no gains.ql)
        derived = D.gains_derived(get_model(model), default_scenario())
        assert any(n.startswith("hf.") for n in t) == (model == "HF" or bool(derived))
        assert bool(derived) == (model not in ("HF", "SQ"))
        assert not any(f"gains.{g}" in t for g in derived)  # a derived gain is not set itself
        # given gains are tunable themselves and take the HF geometry out of them
        over = default_scenario().updated(gains={"gp": 1e12})
        if derived:
            t2 = D.tunable(get_model(model), over)
            assert "gains.gp" in t2 and "hf.c_r" not in t2 and "hf.w" in t2
        # a data sheet's valve is derived again at a new nominal supply: that stays fixed
        sheet = default_scenario().with_datasheet({"rated_flow": "38 L/min",
                                                   "rated_dp": "70 bar"})
        assert "supply.psr_nom" not in D.tunable(get_model(model), sheet)


def _py(cond: str) -> str:
    """A generated C condition as Python (hex literals, !, &&, ||)."""
    import re

    cond = re.sub(r"\(([-+]?0x[0-9a-f.]+p[-+]\d+)\)", lambda m: repr(float.fromhex(m.group(1))),
                  cond)
    cond = cond.replace("sc->", "").replace("||", " or ").replace("&&", " and ")
    return re.sub(r"!(?!=)", " not ", cond)


@pytest.mark.parametrize("model, name, change", [
    ("C5q", "jack.fdj", {"jack": {"fdj": 400.0}}),
    ("C5q", "jack.v0", {"jack": {"v0": 1e-5}}),
    ("C5q", "ehsv.xs_stop", {"ehsv": {"xs_stop": 4e-4}}),
    ("C5q", "ehsv.w_sp", {"ehsv": {"w_sp": 2 * 0.6 * 2 * np.pi * 500 * 1.01}}),
    ("C5q", "jack.xj_max", {"jack": {"xj_max": 1e-3, "v0": 7e-5}}),
    ("HF", "fluid.p_cav", {"fluid": {"p_cav": 1e4}}),
    ("C5q", "supply.pr", {"supply": {"pr": -2e5}}),
    ("C5q", "jack.a2", {"jack": {"a2": 1.1e-3}}),
])
def test_consistency_rules_refuse_what_the_python_side_refuses(model, name, change):
    """Each C rule's condition holds exactly where the Python tables, the scenario or
    pack_values refuse (the rule named by the parameter it reports)."""
    m = get_model(model)
    sc = default_scenario()
    v = run_valve(m, sc)
    with pytest.raises(ParameterError):
        sc2 = sc.updated(**change)
        pack(m, sc2, run_valve(m, sc2))
    rules = [c for c, n, _w in D.consistency_rules(m, D.tunable(m, sc),
                                                  D.fixed_values(m, sc, v)) if n == name]
    assert len(rules) == 1, (name, rules)
    ok = {n.replace(".", "_"): x for n, x in zip(D.INPUT_NAMES, D.input_values(m, sc, v),
                                                 strict=True)}
    bad = dict(ok)
    for sec, kv in change.items():
        for k, x in kv.items():
            bad[f"{sec}_{k}"] = x
    cond = _py(rules[0])
    assert eval(cond, {}, bad), (name, cond)  # noqa: S307 - our own generated condition
    assert not eval(cond, {}, ok), (name, cond)  # noqa: S307


def _mutated_derivation(out, model, base, change):
    """Save pack_values and the compiled derivation of the ``model`` export of the paper
    scenario updated with ``base`` (JSON) with ``change`` (JSON) applied (run in the package
    under test)."""
    import ctypes
    import json

    import numpy as np
    from numba import cfunc

    from servovalve.bench import default_scenario
    from servovalve.bench import layout as LY
    from servovalve.bench.run import initial_state, pack, run_valve
    from servovalve.native import derive as D
    from servovalve.valves.registry import get_model

    m = get_model(model)
    sc = default_scenario().updated(json.loads(base))
    sc2 = sc.updated(json.loads(change))
    v = run_valve(m, sc)
    base = np.concatenate([pack(m, sc, v), initial_state(m, sc, v)])
    cf = cfunc(D._signature(), error_model="numpy", nopython=True)(
        D.derive_function(int(base[LY.I.kind])))
    u0 = np.array(D.input_values(m, sc, v))
    k = np.array(D.constant_values(m, sc, v))
    u = np.array(D.input_values(m, sc2, run_valve(m, sc2)))
    prm, st, w = np.zeros(LY.N_PRM), np.zeros(LY.N_STATE), np.zeros(68)

    def p(a):
        return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    assert cf.ctypes(p(u), p(u0), p(k), p(base), p(prm), p(st), p(w)) == 0
    v2 = run_valve(m, sc2)
    np.savez(out, pack=pack(m, sc2, v2), derived=prm, rest=initial_state(m, sc2, v2),
             derived_rest=st)


#: (module file, text, its mutation, model, scenario, change, packed values that must move):
#: a coefficient of the jack's derivation (the viscous friction in ``bench.run.jack_packed``),
#: of the named fluid's density (``fluids.density_of``: the thermal expansion) and of SQ's
#: under-lap (``formulations.sq.underlap_of``) scaled by 1.01
MUTATIONS = [
    ("bench/run.py", "mass / dt + cj, 1.0 / (mass / dt + cj)",
     "mass / dt + 1.01 * cj, 1.0 / (mass / dt + 1.01 * cj)", "C5q", {},
     {"jack": {"mass": 12.0, "cj": 1500.0}}, ("den", "inv_den")),
    ("fluids.py", "rho0 = rho_ref / (1.0 + alpha * (t - t_rho))",
     "rho0 = rho_ref / (1.0 + 1.01 * alpha * (t - t_rho))", "C5q", {"oil": {"fluid": 1}},
     {"oil": {"temperature": 350.0}, "jack": {"mass": 12.0}}, ("gp", "gq", "k_t")),
    ("formulations/sq.py", "u = -(lap_s1 + lap_1r + lap_s2 + lap_2r) / 4.0",
     "u = -1.01 * (lap_s1 + lap_1r + lap_s2 + lap_2r) / 4.0", "SQ",
     {"gains": {"ql": 2.4e-6}, "hf": _LAPS},
     {"hf": {"lap_s1": -0.4e-6, "lap_2r": -0.2e-6}, "jack": {"mass": 12.0}}, ("sq_u", "sq_r")),
]


@pytest.mark.slow
@pytest.mark.parametrize("path, old, new, model, base, change, moved", MUTATIONS,
                         ids=["jack", "oil", "sq-underlap"])
def test_one_source_a_mutated_derivation_changes_pack_and_the_export_alike(
        tmp_path, path, old, new, model, base, change, moved):
    """A copy of the package with one coefficient changed (:data:`MUTATIONS`): ``pack_values``
    and the export's compiled derivation both change, and still agree bit for bit."""
    import inspect
    import json
    import os
    import shutil
    import subprocess
    import sys
    import textwrap
    from pathlib import Path

    import servovalve

    pkg = Path(servovalve.__file__).resolve().parent
    dst = tmp_path / "src" / "servovalve"
    shutil.copytree(pkg, dst, ignore=shutil.ignore_patterns("__pycache__"))
    f = dst / path
    text = f.read_text()
    assert text.count(old) == 1
    f.write_text(text.replace(old, new))
    args = (model, json.dumps(base), json.dumps(change))
    code = (textwrap.dedent(inspect.getsource(_mutated_derivation))
            + "\nimport sys\n_mutated_derivation(*sys.argv[1:])\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "src"),
           "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    env.pop("NUMBA_DISABLE_JIT", None)
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "mut"), *args], env=env,
                   check=True, timeout=1800, cwd=tmp_path)
    _mutated_derivation(str(tmp_path / "ref"), *args)
    mut, ref = np.load(tmp_path / "mut.npz"), np.load(tmp_path / "ref.npz")
    for r in (ref, mut):
        assert np.array_equal(r["pack"], r["derived"])
        assert np.array_equal(r["rest"], r["derived_rest"])
    i = [LY.PARAM_NAMES.index(n) for n in moved]
    assert np.all(mut["pack"][i] != ref["pack"][i])
    assert np.all(mut["derived"][i] != ref["derived"][i])


_C_DERIVE = r"""#include <stdio.h>
#include <stdlib.h>
#include "{i}.h"
int main(int argc, char **argv)
{{
    FILE *f = fopen(argv[1], "rb"), *g;
    long n, k;
    {i}_scenario sc;
    {i}_params p;
    {i}_state s;
    double status;
    if (argc < 3 || !f || fread(&n, sizeof n, 1, f) != 1 || !(g = fopen(argv[2], "wb")))
        return 2;
    for (k = 0; k < n; ++k) {{
        if (fread(&sc, sizeof sc, 1, f) != 1)
            return 2;
        status = {i}_derive(&sc, &p, &s);
        fwrite(&status, sizeof status, 1, g);
        fwrite(&p, sizeof p, 1, g);
        fwrite(&s, sizeof s, 1, g);
    }}
    fclose(f);
    fclose(g);
    return 0;
}}
"""


@pytest.mark.slow
@pytest.mark.parametrize("model", ["C5q", "HF", "C3", "SQ"])
def test_the_c_derive_of_the_export_equals_pack_values(model, tmp_path):
    """The C export's own ``derive`` (the emitted object, called from C) gives pack_values and
    initial_state for the paper scenario and 20 seeded random changes (as the in-process
    compile above)."""
    import subprocess

    from servovalve.native import NO_COMPILER, find_c_compiler
    from servovalve.native.export import build_program, prepare, write_c

    if find_c_compiler() is None:
        pytest.skip(NO_COMPILER)
    sc = default_scenario()
    ex = prepare(model, sc)
    write_c(ex, tmp_path, ())
    exe = build_program(ex, tmp_path, "derive_harness", _C_DERIVE.format(i=ex.ident))
    m = get_model(model)
    scs = [sc] + [random_change(model, seed) for seed in range(20)]
    rows = []
    for s in scs:
        vals = dict(zip(D.INPUT_NAMES, D.input_values(m, s, run_valve(m, s)), strict=True))
        rows.append([vals[n] for n in ex.tunable])
    with open(tmp_path / "in.bin", "wb") as fh:
        fh.write(np.int64(len(rows)).tobytes())
        fh.write(np.array(rows, dtype=np.float64).tobytes())
    subprocess.run([str(exe), str(tmp_path / "in.bin"), str(tmp_path / "out.bin")], check=True)
    out = np.fromfile(tmp_path / "out.bin").reshape(len(rows), 1 + LY.N_PRM + LY.N_STATE)
    for s, row in zip(scs, out, strict=True):
        assert row[0] == 0
        _check(model, s, row[1:1 + LY.N_PRM], row[1 + LY.N_PRM:])
    assert np.array_equal(out[0, 1:1 + LY.N_PRM], pack(m, sc, run_valve(m, sc)))
