"""Lines between valve and jack (formulations/line.py): resonance, mass balance, step limits.

The resonance and stability checks run the kernel's own line code (``line.linearize`` /
``line.finish``, with the port update they share with the bench) on a line alone: ports with no
valve flow (a closed valve) or held at a supply through a very large conductance (an open one),
the jack at rest and no chamber volume, so that the chain's ends are the textbook ones.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit
from numba.np.unsafe.ndarray import to_fixed_tuple

from servovalve.bench import default_scenario, simulate
from servovalve.bench import layout as LY
from servovalve.bench.run import initial_state, pack, profile_arrays, run_valve
from servovalve.formulations import line as LN
from servovalve.params import Line, ParameterError
from servovalve.valves.registry import get_model

NL = len(LY.LINE_STATES)
N = LY.LINE_SEGMENTS
L2 = {"l1": 2.0, "l2": 2.0}


@njit(cache=False)
def _ring(prm_vec, zl0, p0, g, ps, n_steps):
    """Step a line pair alone ``n_steps`` times; the valve-end and chamber pressures of line 1
    per step. ``g`` > 0: each port held at ``ps`` (one value per step) through the conductance
    ``g`` [m^3/(s Pa)] (an open valve); 0: no valve flow (a closed one)."""
    c = LY.consts(prm_vec)
    zl = to_fixed_tuple(zl0, NL)
    z = (p0[0], p0[1], 0.0, 0.0)
    out = np.empty((n_steps, 2))
    for n in range(n_steps):
        f1 = g * (ps[n] - z[0])
        f2 = g * (ps[n] - z[1])
        _a, _b, _d, _lo, _hi, aux = LN.linearize(c, 0.0, f1, g, 1.0, f2, g, 1.0, 0.0, z, z, 0.0,
                                                 zl)
        zn, _p12, _p1, _p2, _qj, _r, zln, pj1, _pj2 = LN.finish(c, aux, 0.0, 0.0, z, zl)
        z, zl = zn, zln
        out[n, 0] = z[0]
        out[n, 1] = pj1
    return out


def _packed(dt: float, length: float = 2.0, wall: float = 0.0):
    """Packed parameters of the paper's HF run with lines of ``length`` [m], no chamber volume
    at the lines' ends, no cavitation floor (the line alone)."""
    sc = default_scenario().updated(line={"l1": length, "l2": length, "wall": wall},
                                    numerics={"dt": min(dt, 1e-5), "t_end": 0.01,
                                              "record_dt": 1e-3})
    m = get_model("HF")
    prm = pack(m, sc, run_valve(m, sc))
    # a step coarser than a run accepts: the line's constants at that step, packed by hand
    prm[LY.I.dt] = dt
    for k, v in LN.packed_values(sc.line, sc.fluid, dt).items():
        prm[getattr(LY.I, k)] = v
    prm[LY.I.v0] = 0.0
    prm[LY.I.varcap] = 0.0
    prm[LY.I.cavitation] = 0.0
    return sc, prm


def _frequency(x: np.ndarray, dt: float) -> float:
    """Mean frequency [Hz] of an oscillation from its zero crossings (linear interpolation)."""
    y = x - np.mean(x)
    s = np.nonzero(np.diff(np.sign(y)) != 0)[0]
    t = (s + y[s] / (y[s] - y[s + 1])) * dt
    return (len(t) - 1) / (2.0 * (t[-1] - t[0]))


def _mode(shape: str, p: float, dp: float) -> np.ndarray:
    """Line states holding one mode shape around ``p`` [Pa] (flows 0); node 0 at index 0."""
    k = np.arange(N + 1)
    if shape == "closed":  # cos(k pi/N): the half-wave mode of a chain closed at both ends
        nodes = p + dp * np.cos(k * math.pi / N)
    else:  # sin(k pi/(2N)): the quarter-wave mode, held at node 0, closed at node N
        nodes = p + dp * np.sin(k * math.pi / (2 * N))
    zl = np.zeros(NL)
    for j in (1, 2):
        for kk in range(1, N + 1):
            zl[LY.LINE_STATES.index(f"l{j}p{kk}")] = nodes[kk]
    return nodes[0], zl


@pytest.mark.parametrize(("shape", "wall"), [("closed", 0.0), ("open", 0.0), ("closed", 1e-3)])
def test_first_resonance_matches_the_closed_form(shape, wall):
    """A 2 m line closed at both ends rings at c/(2L), held at the valve end and closed at the
    jack at c/(4L) (c = sqrt(β_e/ρ), β_e with the wall's compliance d/(E t)): the kernel's
    chain gives its own N-segment frequency to 1e-3 and the continuous line's within the chain's
    dispersion (the factor sin(θ)/θ, θ = π/(2N) or π/(4N))."""
    dt = 1e-6
    sc, prm = _packed(dt, 2.0, wall)
    p, dp = 10e6, 1e5
    p0, zl = _mode(shape, p, dp)
    g = 0.0 if shape == "closed" else 1e-3
    out = _ring(prm, zl, np.array([p0, p0]), g, np.full(20000, p), 20000)
    f_sim = _frequency(out[:, 1], dt)
    c = LN.wave_speed(sc.line, sc.fluid)
    if wall > 0.0:  # the wall's compliance slows the wave: 1/β_e = 1/β + d/(E t)
        be = 1.0 / (1.0 / sc.fluid.beta + sc.line.bore / (sc.line.e_wall * wall))
        assert c == pytest.approx(math.sqrt(be / sc.fluid.rho), rel=1e-12)
        assert c < math.sqrt(sc.fluid.beta / sc.fluid.rho)
    quarter = shape == "open"
    f_cont = c / ((4.0 if quarter else 2.0) * 2.0)
    theta = math.pi / ((4 if quarter else 2) * N)
    f_chain = f_cont * math.sin(theta) / theta
    if not quarter:
        assert f_chain == pytest.approx(LN.lumped_resonance(sc.line, sc.fluid), rel=1e-12)
        assert f_cont == pytest.approx(LN.first_resonance(sc.line, sc.fluid), rel=1e-12)
    assert f_sim == pytest.approx(f_chain, rel=1e-3), (f_sim, f_chain, f_cont)
    assert abs(f_sim / f_cont - 1.0) <= 1.0 - math.sin(theta) / theta + 1e-3
    # the friction damps the ringing, it never grows
    amp = np.abs(out[:, 1] - p)
    assert amp[-2000:].max() < amp[:2000].max()


def test_the_line_is_stable_at_the_coarsest_step():
    """Backward Euler is L-stable: at dt = 1e-3 s (ω1·dt ≈ 2, far beyond what a run accepts) a
    ringing line decays to rest instead of growing."""
    dt = 1e-3
    _sc, prm = _packed(dt)
    p, dp = 10e6, 1e5
    p0, zl = _mode("closed", p, dp)
    out = _ring(prm, zl, np.array([p0, p0]), 0.0, np.full(200, p), 200)
    dev = np.abs(out - p)
    assert np.all(np.isfinite(out)) and dev.max() <= dp * (1 + 1e-12)
    assert dev[-1].max() < 1e-3 * dp


def test_a_step_too_coarse_for_the_line_is_refused_by_name():
    sc = default_scenario().updated(line=L2, numerics={"dt": 1e-4, "t_end": 0.01,
                                                      "record_dt": 1e-4})
    top = LN.max_dt(sc.line, sc.fluid)
    assert 1e-5 < top < 1e-4
    with pytest.raises(ParameterError) as e:
        simulate("HF", sc)
    msg = str(e.value)
    for word in ("numerics.dt = 0.0001", "line.l1 = 2", "line.l2 = 2", "line.bore", "Hz",
                 f"numerics.dt <= {top:.3g}"):
        assert word in msg, msg


def test_models_without_port_pressures_refuse_lines_by_name():
    sc = default_scenario().updated(line=L2, numerics={"t_end": 0.01})
    for name in ("C5", "C5q", "linear"):
        m = get_model(name)
        with pytest.raises(ParameterError) as e:
            simulate(name, sc)
        assert m.refusal("line") in str(e.value) and "line.l1" in str(e.value)
    with pytest.raises(ParameterError, match="one-pass"):
        simulate("HF", sc, scheme="newton")


def test_line_parameters_are_validated():
    assert not Line().on
    with pytest.raises(ParameterError, match="line.l2"):
        Line(l1=1.0)
    with pytest.raises(ParameterError, match="line.wall"):
        Line(l1=1.0, l2=1.0, bore=4e-3, wall=2e-3)
    assert Line(l1=1.0, l2=1.0, wall=1e-3).beta_eff(1.5e9) < 1.5e9


@pytest.mark.slow
def test_mass_is_conserved_through_the_lines():
    """Per step and over a run of the paper's first position step with 2 m lines (HF): what the
    valve delivers into port 1 = what its node stores + what enters line 1; what enters the line
    = what leaves it into chamber 1 + what the line stores; what enters the chamber = its
    compression + the piston's displacement."""
    dt = 1e-5
    sc = default_scenario().updated(line=L2, numerics={"dt": dt, "t_end": 0.03,
                                                      "record_dt": dt})
    m = get_model("HF")
    vlv = run_valve(m, sc)
    prm = pack(m, sc, vlv)
    from servovalve.bench.kernel import N_STATS, chunk_entry

    run = chunk_entry(int(prm[LY.I.kind]), prm)
    st = initial_state(m, sc, vlv)
    profs = profile_arrays(sc)
    out = np.empty((1, LY.N_SIG))
    stats = np.zeros(N_STATS)
    ip = [LY.STATES.index(f"l1p{k}") for k in range(1, N + 1)]
    iq = [LY.STATES.index(f"l1q{k}") for k in range(1, N + 1)]
    cap = LN.packed_values(sc.line, sc.fluid, dt)["ln_cdt_1"] * dt
    c0 = dt / prm[LY.I.ln_k0_1]
    beta, a1, v0 = sc.fluid.beta, sc.jack.a1, sc.jack.v0
    clk = sc.hf.clk
    sums = np.zeros(5)  # valve in, line in, line out, stored in the line, chamber node
    errs, flows = [], []
    for n in range(sc.n_steps):
        prev = st.copy()
        run(prm, *profs, st, n, n + 1, 1, out, 0, stats)
        assert stats[0] == 0
        q1, qn = st[iq[0]], st[iq[-1]]
        dpn = st[ip] - prev[ip]
        stored = cap * dpn[:-1].sum()  # the interior nodes; the jack end's half is the chamber's
        node0 = c0 * (st[LY.S.p1] - prev[LY.S.p1]) - (st[LY.S.z2] - prev[LY.S.z2])
        qv = st[LY.S.qj] - clk * (st[LY.S.p1] - st[LY.S.p2])
        vol = v0 + a1 * prev[LY.S.xj]
        chamber = (vol / beta + 0.5 * cap) * dpn[-1] + dt * a1 * st[LY.S.dxj]
        errs.append((dt * qv - node0 - dt * q1, dt * (q1 - qn) - stored, dt * qn - chamber))
        flows.append(dt * max(abs(qv), abs(q1), abs(qn)))
        sums += [dt * qv, dt * q1, dt * qn, stored, chamber]
    scale = max(flows)
    worst = np.max(np.abs(errs), axis=0)
    assert np.all(worst <= 1e-9 * scale), (worst, scale)
    vin, lin, lout, stored, chamber = sums
    assert lin > 1e-6  # the jack moved: a few cm^3 went through
    assert abs(lin - lout - stored) <= 1e-9 * abs(lin)
    assert abs(lout - chamber) <= 1e-9 * abs(lin)
    assert st[LY.S.xj] > 0.003  # 20 ms into the 20 mm step


@pytest.mark.slow
def test_a_2m_line_slows_the_step_response_and_drops_pressure_along_it():
    """The paper's first command step (20 mm at 0.01 s), HF, with 2 m lines against none: the
    line's oil (2 x 56.5 cm^3 beside 70 cm^3 chambers) softens the hydraulic spring and its
    friction drops pressure, so the jack reaches half the step later; while the jack extends the
    valve's port 1 is on average above chamber 1 (flow into it) and chamber 2 above port 2 (flow
    out of it); at rest both ends of a line agree."""
    sc = default_scenario().updated(numerics={"t_end": 0.2})
    base = simulate("HF", sc)
    lined = simulate("HF", sc.updated(line=L2))
    assert lined.status.ok and set(lined.signals) >= {"PJ1", "PJ2"}
    assert "PJ1" not in base.signals

    def t_half(r):
        return float(r.t[np.argmax(r.XJ >= 0.01)])

    assert t_half(lined) > t_half(base)
    moving = (lined.t > 0.012) & (lined.t < t_half(lined)) & (lined.DXJ > 0.0)
    assert moving.sum() > 10
    # the waves in the lines swing the ends' difference both ways; its mean is the friction's
    # drop along the flow
    assert np.mean(lined.P1[moving] - lined.PJ1[moving]) > 1e5
    assert np.mean(lined.PJ2[moving] - lined.P2[moving]) > 1e5
    end = lined.t > 0.18
    assert np.max(np.abs(lined.P1[end] - lined.PJ1[end])) < 1e-3 * 20e6
    assert abs(lined.XJ[-1] - 0.02) < 1e-3


def _hopsan():
    """Hopsan's far-end pressure of the case in benchmarks/hopsan_line.py (t [s], p [Pa]) and
    the case's parameters (the file's first line)."""
    import ast
    from pathlib import Path

    path = Path(__file__).parent / "data" / "hopsan_line.csv"
    head = path.read_text().splitlines()[0]
    case = ast.literal_eval(head.split("case ", 1)[1])
    d = np.loadtxt(path, delimiter=",", comments="#", skiprows=3)
    return d[:, 0], d[:, 1], case


def _fundamental(y, t, f0):
    """(frequency [Hz] of the largest Fourier component near ``f0``, its amplitude)."""
    fs = np.linspace(0.9 * f0, 1.1 * f0, 2001)
    yy = y - y.mean()
    a = np.array([abs(np.mean(yy * np.exp(-2j * np.pi * f * t))) for f in fs])
    k = int(np.argmax(a))
    return fs[k], 2.0 * a[k]


def test_a_long_line_against_hopsans_line_component():
    """The 2 m line of benchmarks/hopsan_line.py (held at 10 MPa, a 1 MPa step at the near end
    at 1 ms, the far end blocked) against Hopsan's HydraulicHose (tests/data/hopsan_line.csv,
    produced once; its commit and date in the file). Hopsan's transmission line gives a delayed
    square wave; the N-segment chain gives its fundamental: the same frequency and amplitude
    and the same friction decay over a period, the same mean level, and the wave's arrival at
    half the step within a tenth of the delay L/c. (The chain's higher modes are compressed
    in frequency, so its wave front is no square one: its peak-to-peak swing is larger.)"""
    th, ph, case = _hopsan()
    dt = case["dt"]
    sc, prm = _packed(dt, case["l"])
    assert (sc.line.bore, sc.fluid.rho, sc.fluid.mu, sc.fluid.beta, sc.line.wall) == (
        case["d"], case["rho"], case["eta"], case["beta_e"], 0.0)
    n = int(round(case["t_end"] / dt))
    t = (np.arange(n) + 1) * dt
    ps = np.where(t >= case["t_step"] - 0.5 * dt, case["p0"] + case["dp"], case["p0"])
    p0, zl = _mode("open", case["p0"], 0.0)
    ours = np.interp(th, t, _ring(prm, zl, np.array([p0, p0]), 1e-3, ps, n)[:, 1])
    c = LN.wave_speed(sc.line, sc.fluid)
    delay = case["l"] / c
    # Hopsan's square wave has the continuous line's period 4 L/c
    after = th > case["t_step"]
    assert _frequency(ph[after], th[1] - th[0]) == pytest.approx(c / (4 * case["l"]), rel=2e-3)
    period = 4 * delay
    w = (th > case["t_step"] + delay) & (th < case["t_step"] + delay + 3 * period)
    fh, ah = _fundamental(ph[w], th[w], 1 / period)
    fo, ao = _fundamental(ours[w], th[w], 1 / period)
    assert fo == pytest.approx(fh, rel=1e-2)
    assert ao == pytest.approx(ah, rel=3e-2)
    assert np.mean(ours[w]) == pytest.approx(np.mean(ph[w]), rel=1e-3)

    def amp(y, k):  # the fundamental's amplitude in period k after the wave's arrival
        a0 = case["t_step"] + delay + k * period
        m = (th >= a0) & (th < a0 + period)
        return _fundamental(y[m], th[m], 1 / period)[1]

    decay_h, decay_o = amp(ph, 1) / amp(ph, 0), amp(ours, 1) / amp(ours, 0)
    assert decay_h < 1.0 and decay_o < 1.0
    assert decay_o == pytest.approx(decay_h, abs=2e-2)
    half = case["p0"] + 0.5 * case["dp"]
    t_h, t_o = th[np.argmax(ph > half)], th[np.argmax(ours > half)]
    assert t_h == pytest.approx(case["t_step"] + delay, abs=2 * (th[1] - th[0]))
    assert abs(t_o - t_h) < 0.1 * delay


def test_without_lines_the_paper_run_is_bit_identical_to_the_one_before_them():
    """tests/data/no_line_reference.npz: the paper's scenario (0.3 s, recorded every 1 ms) run
    by the code before lines existed (commit 0f9af78) for HF, SQ, C5q and C5; with lines off
    every signal is the same, bit for bit, and there are no others."""
    from pathlib import Path

    ref = np.load(Path(__file__).parent / "data" / "no_line_reference.npz")
    sc = default_scenario().updated(numerics={"t_end": 0.3, "record_dt": 1e-3})
    assert not sc.line.on
    for m in ("HF", "SQ", "C5q", "C5"):
        r = simulate(m, sc)
        assert set(r.signals) == {k.split(":")[1] for k in ref.files if k.startswith(m + ":")}
        for k, v in r.signals.items():
            assert np.array_equal(v, ref[f"{m}:{k}"]), (m, k)


@pytest.mark.slow
@pytest.mark.parametrize("mu", [0.5, 0.012])
def test_a_slewing_jack_drops_the_lines_steady_friction_along_it(mu):
    """The paper's HF bench with 2 m lines of 6 mm bore: during the steady slew of the first
    step the drop along line 1 is the steady pipe-flow law at the flow A1·DXJ that reaches the
    chamber (the inertance and the compliance carry nothing at a steady flow):
    Hagen–Poiseuille 128·μ·L·Q/(π·d⁴) for a viscous oil (0.5 Pa s, Re far below line.re_cr),
    Blasius 0.3164·Re^-0.25·(L/d)·ρ·u²/2 for the paper's oil (Re ≈ 4000). In the window the
    speed changes by less than 0.1 % per ms: the inertance ρ·L/A_line then adds at most
    ρ·L/A_line·A1·dDXJ/dt ≈ 0.1 bar to drops of 50-150 bar, and 0.3 % covers it."""
    d, length = 6e-3, 2.0
    sc = default_scenario().updated(fluid={"mu": mu}, line={"l1": length, "l2": length,
                                                            "bore": d},
                                    numerics={"t_end": 0.2})
    r = simulate("HF", sc)
    t, v = np.asarray(r["t"]), np.asarray(r["DXJ"])
    drop = np.asarray(r["P1"]) - np.asarray(r["PJ1"])
    # the steady slew: the longest stretch of fast samples whose speed changes by less than
    # 0.1 % and the drop by less than 1 % per millisecond (a stretch, so that the turning points
    # of a ringing do not count; the drop too, since the line's pressure rings while the heavy
    # jack hardly does, a ringing whose mean over the stretch is the steady value)
    dv = np.abs(np.gradient(v, t)) * 1e-3
    dd = np.abs(np.gradient(drop, t)) * 1e-3
    steady = (v > 0.5 * v.max()) & (dv < 1e-3 * v.max()) & (dd < 1e-2 * np.abs(drop))
    ok = np.concatenate([[0], steady.astype(int), [0]])
    edges = np.flatnonzero(np.diff(ok))
    k0, k1 = max(zip(edges[::2], edges[1::2], strict=True), key=lambda e: e[1] - e[0])
    w = slice(k0, k1)
    assert (k1 - k0) * (t[1] - t[0]) > 0.01  # 10 ms of it
    q = sc.jack.a1 * v[w]
    rho = sc.fluid.rho
    area = math.pi * d * d / 4.0
    re = q * d * rho / (area * mu)
    if mu > 0.1:
        assert re.max() < 0.1 * sc.line.re_cr
        law = 128.0 * mu * length * q / (math.pi * d ** 4)
    else:
        assert re.min() > sc.line.re_cr and re.max() < 1e5  # turbulent, Blasius' range
        u = q / area
        law = 0.3164 * re ** -0.25 * (length / d) * rho * u * u / 2.0
    assert np.mean(drop[w]) == pytest.approx(np.mean(law), rel=3e-3)


# ---- the small-signal model (servovalve.linear) ----------------------------------------------


def test_linearized_line_rings_at_the_lumped_closed_form():
    """The lines' rows of the plant (formulations.line.linear_rows) on a closed valve (no port
    flow), a piston of no area and no chamber volume: each chain has half a segment's capacity at
    both ends, and its modes are those of the lumped line, s² + (R/L)·s + ω_k² = 0 with
    ω_1 = (2/sqrt(L C))·sin(π/(2N)) — the line resonance of the bench's chain, below the
    continuous line's c/(2ℓ) by its dispersion sin(θ)/θ, θ = π/(2N)."""
    from types import SimpleNamespace

    sc = default_scenario().updated(line=L2)
    jack = SimpleNamespace(v0=1e-15, a1=0.0, a2=0.0, mass=1.0)
    scn = SimpleNamespace(jack=jack, line=sc.line, numerics=sc.numerics)
    valve = SimpleNamespace(fluid=sc.fluid)
    a, b = np.zeros((7, 7)), np.zeros((7, 3))
    c, d = np.zeros((7, 7)), np.zeros((7, 3))
    a2, _b, _c, _d, states, outs = LN.linear_rows(
        None, valve, scn, SimpleNamespace(xj=0.0), None, 0.0, a, b, c, d, [], [])
    assert a2.shape == (7 + NL, 7 + NL) and outs[-2:] == ["pj1", "pj2"]
    assert list(states) == list(LY.LINE_STATES)
    lam = np.linalg.eigvals(a2)
    osc = lam[lam.imag > 1e-6 * np.abs(lam)]
    f1 = np.min(np.abs(osc)) / (2 * math.pi)
    assert f1 == pytest.approx(LN.lumped_resonance(sc.line, sc.fluid), rel=1e-6)
    theta = math.pi / (2 * N)
    assert f1 == pytest.approx(LN.first_resonance(sc.line, sc.fluid) * math.sin(theta) / theta,
                               rel=1e-6)
    # the laminar friction damps every mode by the same rate R/(2L)
    cap, ind, res = LN.chain_constants(sc.line, sc.fluid, 2.0)
    assert np.allclose(osc.real, -res / (2 * ind), rtol=1e-6)


def test_linearize_with_lines_holds_the_load_on_the_chambers():
    """HF with 2 m lines: the operating point is the one without lines (no flow at rest, every
    node at its chamber's pressure); the closed loop is stable with the static gains of an
    integrating plant; a held load change reaches the chambers as A1·δPJ1 − A2·δPJ2 = δFR and
    the valve's ports see the same pressures; the line states are the bench's."""
    from servovalve.linear import linearize

    sc = default_scenario().updated(line=L2)
    lm = linearize("HF", sc, fr=2000.0, psr=20e6)
    l0 = linearize("HF", default_scenario(), fr=2000.0, psr=20e6)
    assert lm.point == l0.point
    assert lm.plant.nstates == l0.plant.nstates + NL
    assert list(lm.plant.state_labels[-NL:]) == list(LY.LINE_STATES)
    assert np.all(lm.poles("closed_loop").real < 0)
    j = sc.jack

    def dc(out, inp):
        return lm.response("closed_loop", out, inp, [1e-6])[0].real

    assert dc("xj", "com") == pytest.approx(1.0, abs=1e-5)
    assert j.a1 * dc("pj1", "fr") - j.a2 * dc("pj2", "fr") == pytest.approx(1.0, rel=1e-5)
    assert dc("p1", "fr") == pytest.approx(dc("pj1", "fr"), rel=1e-5)
    assert dc("p2", "fr") == pytest.approx(dc("pj2", "fr"), rel=1e-5)
    # the lines bring their resonance near c/(2ℓ) among the hydraulic modes
    f = np.abs(lm.hydraulic_poles()) / (2 * math.pi)
    f_line = LN.lumped_resonance(sc.line, sc.fluid)
    assert np.min(np.abs(f / f_line - 1.0)) < 0.02


def test_linearize_without_lines_does_not_see_their_parameters():
    from servovalve.linear import linearize

    base = linearize("SQ", default_scenario(), fr=1000.0, psr=20e6)
    other = linearize("SQ", default_scenario().updated(
        line={"bore": 0.02, "wall": 1e-3, "re_cr": 500.0}), fr=1000.0, psr=20e6)
    for sys in ("plant", "closed_loop"):
        for k in ("A", "B", "C", "D"):
            assert np.array_equal(getattr(getattr(base, sys), k),
                                  getattr(getattr(other, sys), k)), (sys, k)
    assert "pj1" not in base.plant.output_labels


@pytest.mark.slow
def test_linearize_with_lines_matches_a_small_signal_bench_run():
    """XJ/Com of the HF bench with 2 m lines, measured on the nonlinear bench with a small
    multisine (servovalve.linear.bench_response) from 10 Hz to past the line's resonance, against
    the linear model: the bench converges to it at first order in its step (backward Euler's
    error near the lightly damped 150 Hz and 330 Hz modes halves with dt), within 0.2 dB and 1°
    at dt = 0.5 µs; the lines move the response by tens of dB there."""
    from servovalve.linear import bench_response, linearize

    sc = default_scenario().updated(line=L2)
    f = np.array([10, 50, 100, 150, 200, 250, 300, 350])
    err = {}
    for dt in (1e-6, 5e-7):
        r = bench_response("HF", sc, freqs=f, amplitude=2e-8, fr=2000.0, settle=0.8, dt=dt)
        ratio = r["measured"] / r["linear"]
        err[dt] = (np.abs(20 * np.log10(np.abs(ratio))), np.abs(np.degrees(np.angle(ratio))))
    db, deg = err[5e-7]
    assert np.all(db < 0.2), db
    assert np.all(deg < 1.0), deg
    for k in (0, 1):  # first order: half the step, half the largest error
        assert 0.35 < np.max(err[5e-7][k]) / np.max(err[1e-6][k]) < 0.65, err
    plain = linearize("HF", default_scenario(), fr=2000.0).response("closed_loop", "xj", "com", f)
    assert np.max(np.abs(20 * np.log10(np.abs(r["linear"] / plain)))) > 10.0


def test_hydraulic_mode_with_a_short_line_is_the_jacks_not_the_lines():
    """With lines the held-spool system has many oscillatory modes; the hydraulic resonance
    reported is the jack's (the pair its speed participates in most), not the lines' own
    kHz modes: a short line only adds its oil's compliance to each chamber, so the jack's
    resonance falls as sqrt(C_chamber/(C_chamber + C_line)), to within the line inertance's
    effect, of order (f/f_line)² ≈ 1e-3 for 5 cm."""
    from servovalve.linear import linearize

    sc = default_scenario()
    f0 = linearize("HF", sc).hydraulic_mode()["f_n_hz"]
    ell = 0.05
    s2 = sc.updated(line={"l1": ell, "l2": ell}, numerics={"dt": 5e-7})
    lm = linearize("HF", s2)
    c_ch = s2.jack.v0 / s2.fluid.beta
    c_ln = ell * 0.25 * math.pi * s2.line.bore ** 2 / s2.line.beta_eff(s2.fluid.beta)
    f = lm.hydraulic_mode()["f_n_hz"]
    assert f == pytest.approx(f0 * math.sqrt(c_ch / (c_ch + c_ln)), rel=2e-3)
    # the lines' own modes are far above it: the largest pole is not the one reported
    assert max(abs(z) for z in lm.hydraulic_poles()) / (2 * math.pi) > 10 * f
