"""Physics of the simplified valve models (paper Eq. 1-8; theory §3-§4) and the model registry.

Every identity is checked against an independent oracle: a literal transcription of the paper's
equations written inside this file, not the library's affine-with-saturation kernels.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from servovalve.params import ParameterError, SimplifiedGains
from servovalve.valves import Valve, get_model, model_names, parse_models
from servovalve.valves import c5q as c5q_mod
from servovalve.valves.registry import MODELS

#: from the registry: a model added there is checked too
PRESSURE_MODELS = tuple(m.name for m in MODELS.values() if m.formulation == "pressure")
SETTINGS = settings(max_examples=40, deadline=None)
N = 256  # points per hypothesis example


def hf_available() -> bool:
    try:
        import servovalve.valves.hf  # noqa: F401
    except ImportError:
        return False
    return True


# --------------------------------------------------------------------------------------------
# The oracle: paper Eqs. 2-8 as printed, with min() for the max() typo of Eqs. 4-6
# --------------------------------------------------------------------------------------------


def paper_p12(name, xs, qj, psr, gp, gq, xss, clk, pvap):
    """P12 of a pressure-formulation model, transcribed from the paper (numpy, broadcasting)."""
    gpq = gp / gq
    u = xs / xss * psr - qj * gpq  # the bracket of Eqs. 3-6
    if name == "linear":  # Eq. 2
        return gp * (xs - qj / gq)
    if name == "A":  # Eq. 3
        return u * (1.0 / (1.0 + gpq * clk))
    if name == "C1":  # Eq. 4 (min, not the printed max)
        return 1.0 / (1.0 + gpq * clk) * (np.sign(u) * np.minimum(psr, np.abs(u)))
    if name == "C2":  # Eq. 5 (min, not the printed max)
        v = 1.0 / (1.0 + gpq * clk) * u
        return np.sign(v) * np.minimum(psr, np.abs(v))
    if name == "C3":  # Eq. 6 (min, not the printed max)
        return (1.0 / (1.0 + gpq * clk * xss / np.maximum(np.abs(xs), xss))
                * (np.sign(u) * np.minimum(psr, np.abs(u))))
    if name == "C5":  # Eqs. 7-8
        xst = xs - qj * (gpq * xss) / np.maximum(psr, pvap)
        return xst * psr * (1.0 / (np.maximum(np.abs(xs), xss) + gpq * clk * xss))
    raise KeyError(name)


# --------------------------------------------------------------------------------------------
# Random valves and operating points
# --------------------------------------------------------------------------------------------

gains_st = st.builds(
    dict,
    gp=st.floats(1e11, 1e13),
    gq=st.floats(0.05, 5.0),
    clk=st.one_of(st.just(0.0), st.floats(1e-15, 1e-11)),
    psr_nom=st.floats(1e6, 4e7),
    pvap=st.floats(1e3, 1e5),
)


def make_gains(g: dict) -> SimplifiedGains:
    return SimplifiedGains(**g)


def operating_points(seed: int, gains: SimplifiedGains, psr_lo: float = 1e2, psr_hi: float = 5e7):
    """N random (xs, qj, psr) spanning the null region, saturation and reversed flow.

    Includes the exact edges xS = 0, ±xSS and QJ = 0.
    """
    rng = np.random.default_rng(seed)
    xss = gains.xss
    xs = rng.choice([-1, 1], N) * xss * 10 ** rng.uniform(-2, 1.7, N)
    xs[:4] = [0.0, xss, -xss, 3 * xss]
    qmax = gains.gq * 50 * xss
    qj = rng.uniform(-qmax, qmax, N)
    qj[rng.random(N) < 0.2] = 0.0
    psr = 10 ** rng.uniform(np.log10(psr_lo), np.log10(psr_hi), N)
    return xs, qj, psr


def lib_p12(name, xs, qj, psr, gains: SimplifiedGains):
    p12, flag = get_model(name).steady_p12(xs, qj, psr, Valve(gains=gains))
    assert p12.shape == np.broadcast(xs, qj, psr).shape
    assert not flag.any()
    return p12


def assert_close_rel(actual, expected, scale, rtol):
    """|actual - expected| <= rtol * scale, elementwise (scale: the natural size of the terms)."""
    err = np.abs(np.asarray(actual) - np.asarray(expected))
    bad = ~(err <= rtol * np.asarray(scale))  # a zero scale demands an exact zero
    assert not np.any(bad), (
        f"{bad.sum()} points off; worst relative error "
        f"{np.max(err[bad] / np.maximum(np.broadcast_to(scale, err.shape)[bad], 1e-300)):.3g}"
        f" > {rtol:g}")


# --------------------------------------------------------------------------------------------
# §2 Pressure formulation
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", PRESSURE_MODELS)
@SETTINGS
@given(g=gains_st, seed=st.integers(0, 2**32 - 1))
def test_pressure_models_reproduce_the_paper_equations(name, g, seed):
    gains = make_gains(g)
    xs, qj, psr = operating_points(seed, gains)
    expected = paper_p12(name, xs, qj, psr, *gains.kernel_args())
    got = lib_p12(name, xs, qj, psr, gains)
    # scale: the largest term of the equation, so cancellation near P12 = 0 is not penalised
    scale = np.abs(xs) / gains.xss * psr + np.abs(qj) * gains.gpq + psr + np.abs(gains.gp * xs)
    assert_close_rel(got, expected, scale, 1e-12)


@SETTINGS
@given(g=gains_st, seed=st.integers(0, 2**32 - 1))
def test_saturating_models_use_min_not_the_papers_max_typo(g, seed):
    """With the printed max(PSR, |u|), |P12| could never fall below PSR (paper Eqs. 4-6 typo)."""
    gains = make_gains(g.copy() | {"clk": 0.0})
    xs, qj, psr = operating_points(seed, gains)
    xs, qj = xs * 1e-3, np.zeros_like(qj)  # deep inside the null region: |u| << PSR
    for name in ("C1", "C2", "C3"):
        p12 = lib_p12(name, xs, qj, psr, gains)
        assert np.all(np.abs(p12) < psr), name
        np.testing.assert_allclose(p12, xs / gains.xss * psr, rtol=1e-12, atol=0)


@SETTINGS
@given(g=gains_st, seed=st.integers(0, 2**32 - 1))
def test_c5_equals_model_a_inside_linear_region(g, seed):
    gains = make_gains(g)
    xs, qj, psr = operating_points(seed, gains, psr_lo=gains.pvap)  # PSR >= Pvap
    xs = np.clip(xs, -gains.xss, gains.xss)  # |xS| <= xSS
    c5 = lib_p12("C5", xs, qj, psr, gains)
    a = lib_p12("A", xs, qj, psr, gains)
    scale = np.abs(xs) / gains.xss * psr + np.abs(qj) * gains.gpq + psr
    assert_close_rel(c5, a, scale, 1e-12)


@SETTINGS
@given(g=gains_st, seed=st.integers(0, 2**32 - 1))
def test_c5_saturates_exactly_at_psr_without_flow_or_leakage(g, seed):
    gains = make_gains(g.copy() | {"clk": 0.0})
    xs, _, psr = operating_points(seed, gains)
    xs = np.sign(xs + 1e-300) * np.maximum(np.abs(xs), gains.xss)  # |xS| >= xSS
    p12 = lib_p12("C5", xs, 0.0, psr, gains)
    np.testing.assert_allclose(p12, np.sign(xs) * psr, rtol=4e-16, atol=0)


@pytest.mark.parametrize("name", model_names())
@settings(max_examples=10, deadline=None)
@given(g=gains_st, seed=st.integers(0, 2**32 - 1))
def test_every_model_is_odd_in_spool_position_and_flow(name, g, seed):
    """f(-xS, -QJ) = -f(xS, QJ): a symmetric valve reversed is the same valve."""
    if get_model(name).strategy.has_ports:  # HF, SQ: port pressures, cavitation flags
        if name == "HF" and not hf_available():
            pytest.skip("valves/hf.py not available")
        valve = Valve()  # the default geometry (critical centre, all laps 0)
        xs, qj, psr = operating_points(seed, valve.gains, psr_lo=1e6, psr_hi=3e7)
        xs, qj, psr = xs[:64], qj[:64], psr[:64]
        m = get_model(name)
        p, fp = m.steady_p12(xs, qj, psr, valve)
        q, fq = m.steady_p12(-xs, -qj, psr, valve)
        np.testing.assert_array_equal(fp, fq)
        assert not np.any(fp == 2), f"{name} static solver did not converge"
        np.testing.assert_allclose(q, -p, rtol=1e-9, atol=1e-9 * psr.max())
        return
    gains = make_gains(g)
    xs, qj, psr = operating_points(seed, gains)
    p = lib_p12(name, xs, qj, psr, gains)
    q = lib_p12(name, -xs, -qj, psr, gains)
    np.testing.assert_array_equal(q, -p)


@SETTINGS
@given(g=gains_st, seed=st.integers(0, 2**32 - 1))
def test_c5_water_hammer_exceeds_psr_when_flow_opposes_the_opening(g, seed):
    gains = make_gains(g.copy() | {"clk": 0.0})
    xs, qj, psr = operating_points(seed, gains)
    keep = np.abs(xs) > gains.xss * (1 + 1e-9)
    xs, qj, psr = xs[keep], qj[keep], psr[keep]
    qj = -np.sign(xs) * np.maximum(np.abs(qj), 1e-9 * gains.gq * gains.xss)  # opposing, != 0
    p12 = lib_p12("C5", xs, qj, psr, gains)
    assert np.all(np.abs(p12) > psr)
    assert np.all(np.sign(p12) == np.sign(xs))


@SETTINGS
@given(g=gains_st, seed=st.integers(0, 2**32 - 1))
def test_c5_water_hammer_with_leakage_needs_flow_above_leakage_at_psr(g, seed):
    """With leakage, |P12| > PSR iff |QJ| > CLk·max(PSR, Pvap) (the opposing flow beats leakage)."""
    gains = make_gains(g.copy() | {"clk": 1e-12})
    xs, qj, psr = operating_points(seed, gains, psr_lo=gains.pvap)
    keep = np.abs(xs) > gains.xss * (1 + 1e-9)
    xs, qj, psr = xs[keep], -np.sign(xs[keep]) * np.abs(qj[keep]), psr[keep]
    p12 = lib_p12("C5", xs, qj, psr, gains)
    margin = np.abs(qj) - gains.clk * psr
    clear = np.abs(margin) > 1e-9 * np.abs(qj).max()
    np.testing.assert_array_equal((np.abs(p12) > psr)[clear], (margin > 0)[clear])


@pytest.mark.parametrize("name", ("C1", "C2", "C3"))
@SETTINGS
@given(g=gains_st, seed=st.integers(0, 2**32 - 1))
def test_c1_c2_c3_never_exceed_psr(name, g, seed):
    gains = make_gains(g)
    xs, qj, psr = operating_points(seed, gains)
    qj = qj * 10  # far beyond any opening: would be water hammer for C5
    p12 = lib_p12(name, xs, qj, psr, gains)
    assert np.all(np.abs(p12) <= psr)


def test_model_a_and_linear_are_unbounded():
    gains = SimplifiedGains()
    xs = np.array([10.0, 30.0]) * gains.xss
    for name in ("linear", "A"):
        p12 = lib_p12(name, xs, 0.0, gains.psr_nom, gains)
        np.testing.assert_allclose(p12, xs / gains.xss * gains.psr_nom, rtol=1e-12)


# --------------------------------------------------------------------------------------------
# §3 C5q: flow formulation and capacity dynamics
# --------------------------------------------------------------------------------------------


def c5q_oracle_gains(xs, psr, gp, gq, xss, clk, pvap):
    """Kq = P*/(GPQ xSS), Kc = max(|xS|, xSS)/(GPQ xSS) + CLk (docs/theory.md §4.2)."""
    gpq = gp / gq
    return np.maximum(psr, pvap) / (gpq * xss), np.maximum(np.abs(xs), xss) / (gpq * xss) + clk


@SETTINGS
@given(g=gains_st, seed=st.integers(0, 2**32 - 1))
def test_c5q_static_inverse_round_trips_c5(g, seed):
    gains = make_gains(g)
    args = gains.kernel_args()
    xs, qj, psr = operating_points(seed, gains, psr_lo=gains.pvap)  # PSR >= Pvap
    p12 = paper_p12("C5", xs, qj, psr, *args)
    q_back = c5q_mod.c5q_flow_ufunc(xs, p12, psr, *args)
    kq, kc = c5q_oracle_gains(xs, psr, *args)
    scale = np.abs(qj) + kq * np.abs(xs) + kc * np.abs(p12)
    assert_close_rel(q_back, qj, scale, 1e-10)
    # and the scalar kernel agrees with the ufunc
    i = 7
    assert c5q_mod.c5q_flow(xs[i], p12[i], psr[i], *args) == pytest.approx(q_back[i], rel=1e-14,
                                                                           abs=1e-14 * scale[i])


@SETTINGS
@given(g=gains_st, seed=st.integers(0, 2**32 - 1))
def test_c5q_steady_map_equals_c5_map_above_pvap(g, seed):
    gains = make_gains(g)
    xs, qj, psr = operating_points(seed, gains, psr_lo=gains.pvap)
    c5q = lib_p12("C5q", xs, qj, psr, gains)
    c5 = paper_p12("C5", xs, qj, psr, *gains.kernel_args())
    scale = np.abs(xs) / gains.xss * psr + np.abs(qj) * gains.gpq + psr
    assert_close_rel(c5q, c5, scale, 1e-10)


@SETTINGS
@given(g=gains_st, seed=st.integers(0, 2**32 - 1))
def test_c5q_steady_map_is_c5_scaled_by_pvap_over_psr_below_pvap(g, seed):
    gains = make_gains(g)
    xs, qj, _ = operating_points(seed, gains)
    psr = gains.pvap * np.random.default_rng(seed).uniform(0.01, 0.999, xs.size)  # PSR < Pvap
    c5q = lib_p12("C5q", xs, qj, psr, gains)
    c5 = paper_p12("C5", xs, qj, psr, *gains.kernel_args())
    scaled = c5 * gains.pvap / psr
    scale = np.abs(xs) / gains.xss * gains.pvap + np.abs(qj) * gains.gpq + gains.pvap
    assert_close_rel(c5q, scaled, scale, 1e-10)


def test_c5q_gains_are_the_operating_point_coefficients():
    gains = SimplifiedGains(clk=3e-13)
    args = gains.kernel_args()
    for xs in (0.0, 0.5 * gains.xss, -gains.xss, 7 * gains.xss):
        for psr in (1e3, 2e7):
            kq, kc = c5q_mod.c5q_gains(xs, psr, *args)
            ekq, ekc = c5q_oracle_gains(xs, psr, *args)
            assert kq == pytest.approx(ekq, rel=1e-14)
            assert kc == pytest.approx(ekc, rel=1e-14)


ch_st = st.floats(1e-15, 1e-10)  # hydraulic capacity [m^3/Pa]; default valve ~2.3e-14


@SETTINGS
@given(g=gains_st, seed=st.integers(0, 2**32 - 1), ch=ch_st)
def test_c5q_pressure_is_stationary_at_its_steady_state(g, seed, ch):
    gains = make_gains(g)
    args = gains.kernel_args()
    xs, qj, psr = operating_points(seed, gains)
    for i in range(0, N, 16):
        p_ss = c5q_mod.c5q_steady_p12(xs[i], qj[i], psr[i], *args)
        dp = c5q_mod.c5q_dp12dt(xs[i], p_ss, psr[i], qj[i], ch, *args)
        kq, kc = c5q_oracle_gains(xs[i], psr[i], *args)
        flow_scale = abs(qj[i]) + kq * abs(xs[i])
        assert abs(dp) <= 1e-12 * flow_scale / ch


@SETTINGS
@given(g=gains_st, seed=st.integers(0, 2**32 - 1), ch=ch_st)
def test_c5q_is_a_first_order_lag_with_time_constant_capacity_over_kc(g, seed, ch):
    """tau dP12/dt + P12 = P12_C5(xS, QJ = q_load), tau = C_h/Kc: the paper's first-order lag."""
    gains = make_gains(g)
    args = gains.kernel_args()
    xs, qj, psr = operating_points(seed, gains, psr_lo=gains.pvap)
    rng = np.random.default_rng(seed + 1)
    for i in range(0, N, 16):
        _, kc = c5q_oracle_gains(xs[i], psr[i], *args)
        tau = ch / kc
        p12 = rng.uniform(-2, 2) * psr[i]
        dp = c5q_mod.c5q_dp12dt(xs[i], p12, psr[i], qj[i], ch, *args)
        c5 = paper_p12("C5", xs[i], qj[i], psr[i], *args)
        scale = abs(p12) + abs(c5) + psr[i] + abs(xs[i]) / gains.xss * psr[i]
        assert abs(tau * dp + p12 - c5) <= 1e-10 * scale
        # the decay rate -d(dP/dt)/dP is exactly 1/tau (linear in P12)
        dp2 = c5q_mod.c5q_dp12dt(xs[i], p12 + psr[i], psr[i], qj[i], ch, *args)
        assert (dp - dp2) / psr[i] == pytest.approx(1.0 / tau, rel=1e-8)


@settings(max_examples=60, deadline=None)
@given(v0=st.floats(1e-6, 1e-2), beta=st.floats(1e8, 1e10), a1=st.floats(1e-5, 1e-2),
       a2=st.floats(1e-5, 1e-2), frac=st.floats(-0.95, 0.95))
def test_capacity_is_two_chambers_in_series(v0, beta, a1, a2, frac):
    xj_max = v0 / max(a1, a2)  # keep both chamber volumes positive
    xj = frac * xj_max
    v1, v2 = v0 + a1 * xj, v0 - a2 * xj
    expected = 1.0 / (beta * (1.0 / v1 + 1.0 / v2))
    assert c5q_mod.capacity(xj, a1, a2, v0, beta, True) == pytest.approx(expected, rel=1e-12)
    # constant-capacity option: mid-stroke value V0/(2 beta) wherever the jack is
    assert c5q_mod.capacity(xj, a1, a2, v0, beta, False) == pytest.approx(v0 / (2 * beta),
                                                                          rel=1e-14)


def test_capacity_at_mid_stroke_is_v0_over_two_beta():
    assert c5q_mod.capacity(0.0, 1e-3, 1e-3, 7e-5, 1.5e9, True) == pytest.approx(7e-5 / 3e9,
                                                                                 rel=1e-15)


def test_capacity_is_largest_at_mid_stroke():
    xj = np.linspace(-0.05, 0.05, 101)
    ch = np.array([c5q_mod.capacity(x, 1e-3, 1e-3, 7e-5, 1.5e9, True) for x in xj])
    assert np.argmax(ch) == 50
    np.testing.assert_allclose(ch, ch[::-1], rtol=1e-14)


# --------------------------------------------------------------------------------------------
# Registry
# --------------------------------------------------------------------------------------------


def test_registry_lists_the_papers_models_in_order():
    # the paper's models in its order, this library's SQ, the reference last
    assert model_names() == ["linear", "A", "C1", "C2", "C3", "C5", "C5q", "SQ", "HF"]
    assert [m.name for m in parse_models("all")] == model_names()
    assert [m.name for m in parse_models(None)] == model_names()


@pytest.mark.parametrize("text", ["c5q", "C5Q", " C5q ", "c5Q"])
def test_registry_lookup_is_case_insensitive(text):
    assert get_model(text).name == "C5q"
    assert get_model(get_model(text)) is get_model("C5q")


def test_parse_models_accepts_comma_separated_names():
    assert [m.name for m in parse_models("a, c2,C5q")] == ["A", "C2", "C5q"]


@pytest.mark.parametrize("text", ["C4", "", "hf2", "all,C5"])
def test_unknown_model_name_raises_parameter_error_listing_the_choices(text):
    with pytest.raises(ParameterError, match="unknown valve model") as exc:
        get_model(text)
    for name in model_names():
        assert name in str(exc.value)


def test_parse_models_rejects_unknown_names():
    with pytest.raises(ParameterError, match="C4"):
        parse_models("C5,C4")


def test_only_flow_and_port_models_have_capacity():
    assert {m.name for m in parse_models("all") if m.has_capacity} == {"C5q", "SQ", "HF"}
