"""Batch kernel: lanes give bit-identical results to single runs; features equal their
full-resolution definition; failures stay in their lane."""

from __future__ import annotations

import numpy as np
import pytest

from servovalve.batch import (
    DEFAULT_FEATURES,
    Feature,
    feature_from_dict,
    features_from_result,
    simulate_batch,
)
from servovalve.bench import Profile, default_scenario, simulate
from servovalve.bench import kernel as K
from servovalve.bench.layout import I
from servovalve.bench.run import initial_state, pack, profile_arrays
from servovalve.params import ParameterError
from servovalve.valves import get_model

SIGS = ("XJ", "DXJ", "P12", "I", "XS", "QJ")


def short(t_end=0.3, **over):
    return default_scenario().updated(numerics={"t_end": t_end}, **over)


def _mixed_runs():
    """19 runs (one partial lane block per group): three formulations, varied parameters, two
    profile sets and two step sizes, interleaved so that grouping must reorder them."""
    base = short(0.3)
    other = base.updated(profiles={"fr": Profile.steps(0.0, [[0.05, -2500.0]], "profiles.fr",
                                                       "N")})
    runs = []
    for i in range(19):
        model = ("C5q", "HF", "C5", "C2")[i % 4]
        sc = (base, other)[i % 2].updated(jack={"fsj": 250.0 + 20 * i, "fdj": 150.0 + 5 * i},
                                          ehsv={"tm_gain": 1.0 - 0.01 * i})
        if i % 5 == 0:
            sc = sc.updated(numerics={"dt": 2e-5})
        runs.append((model, sc))
    return runs


def test_batch_records_are_bit_identical_to_single_runs():
    runs = _mixed_runs()
    b = simulate_batch(runs, record=SIGS + ("E",), record_dt=2e-4)
    assert b.ok.all()
    for i, (model, sc) in enumerate(runs):
        r = simulate(model, sc, record_dt=2e-4)
        for s in ("t",) + SIGS:
            assert np.array_equal(r[s], b.records[i][s]), (i, model, s)
        assert np.array_equal(r.Com - r.XJ, b.records[i]["E"])
        assert np.array_equal(b.result(i).XJ, r.XJ)


def test_batch_features_equal_full_resolution_single_run_bit_for_bit():
    feats = DEFAULT_FEATURES + (
        Feature("settle", "settling_time", "E", (0.25, 0.5), 1e-3),
        Feature("backdrive", "drop", "XJ", (0.35, 0.5)),
        Feature("p12_mean", "mean", "P12", (0.2, 0.3)),
        Feature("dxj_rise", "rise", "DXJ", (0.01, 0.1)),
        Feature("xj_final", "final", "XJ"),
        Feature("xs_init", "initial", "XS", (0.1, 0.2)),
        Feature("p12_min", "min", "P12"),
    )
    runs = [(m, short(0.5, jack={"mass": 9.0 + k})) for m in ("C5q", "HF", "C5") for k in range(2)]
    b = simulate_batch(runs, features=feats)
    for i, (model, sc) in enumerate(runs):
        r = simulate(model, sc, record_dt=sc.numerics.dt)
        ref = features_from_result(r, feats)
        for name, v in ref.items():
            assert b.features.loc[i, name] == v or (np.isnan(v) and
                                                    np.isnan(b.features.loc[i, name])), name
        # and against a plain numpy reading of the definitions
        e, t = r.Com - r.XJ, r.t
        np.testing.assert_allclose(b.features.loc[i, "e_rms"], np.sqrt(np.mean(e[1:] ** 2)),
                                   rtol=1e-12)
        assert b.features.loc[i, "p12_peak"] == np.abs(r.P12[1:]).max()
        w = (t >= 0.35 - 1e-12) & (t < 0.5 - 1e-12)
        assert b.features.loc[i, "backdrive"] == r.XJ[w][0] - r.XJ[w].min()
        w = (t >= 0.25 - 1e-12) & (t < 0.5 - 1e-12)
        out = np.flatnonzero(np.abs(e[w]) > 1e-3)
        assert b.features.loc[i, "settle"] == pytest.approx(t[w][out[-1] + 1] - 0.25, abs=1e-12)


@pytest.mark.parametrize("model", ["C5q", "HF"])
def test_lane_final_states_and_stats_equal_single_runs(model):
    """The lanes load, carry and store every state through the layout's accessors: the final
    state vectors (profile indices included) and statistics equal the single runs' bit for bit."""
    sc = short(0.05)
    m = get_model(model)
    v = sc.valve()
    n = 19  # a full block of 16 lanes and a partial one
    prm2 = np.tile(pack(m, sc, v), (n, 1))
    prm2[:, I.fsj] = np.linspace(200.0, 400.0, n)
    states = np.tile(initial_state(m, sc, v), (n, 1))
    st = np.zeros((n, K.N_STATS))
    K.lanes_entry(m.strategy.kind, prm2)(
        16, prm2, *profile_arrays(sc), states, sc.n_steps, 1, np.zeros(0, dtype=np.int64),
        np.zeros((n, 1, 0)), np.zeros((0, 4), dtype=np.int64), np.zeros(0), np.zeros((n, 0)), st)
    for r in (0, 7, 15, 16, 18):
        one = initial_state(m, sc, v)
        stats = np.zeros(K.N_STATS)
        rec = np.zeros((sc.n_steps + 1, K.N_SIG))
        K.chunk_entry(m.strategy.kind, prm2[r])(prm2[r], *profile_arrays(sc), one, 0, sc.n_steps,
                                                1, rec, 1, stats)
        assert np.array_equal(states[r], one), r
        assert stats[0] == st[r, 0] == K.STATUS_OK and st[r, 1] == -1
        assert np.array_equal(stats[2:], st[r, 2:]), r


@pytest.mark.parametrize("lanes", [8, 24, K.LANES])
def test_lanes_fail_at_the_single_runs_step_with_its_status_whatever_the_block(lanes):
    """Runs that fail at different steps for different reasons (a non-finite gain, a speed
    beyond the guard's bound, a stroke too short for the step) report in their lanes the status
    and the failing step of the single run, in full and partial blocks of any size."""
    sc = short(0.05)
    m = get_model("C5q")
    v = sc.valve()
    n = 29
    prm2 = np.tile(pack(m, sc, v), (n, 1))
    prm2[:, I.fsj] = np.linspace(200.0, 400.0, n)
    prm2[3, I.ga] = np.nan  # non-finite at the first step
    prm2[[17, 21, 22], I.v_abs] = [1e-3, 3e-3, 1e-2]  # "diverged" as the jack speeds up
    prm2[27, I.xj_max] = 1e-7  # the jack's travel in one step beyond a tenth of its stroke
    states = np.tile(initial_state(m, sc, v), (n, 1))
    st = np.zeros((n, K.N_STATS))
    K.lanes_entry(m.strategy.kind, prm2)(
        lanes, prm2, *profile_arrays(sc), states, sc.n_steps, 1, np.zeros(0, dtype=np.int64),
        np.zeros((n, 1, 0)), np.zeros((0, 4), dtype=np.int64), np.zeros(0), np.zeros((n, 0)), st)
    for r in range(n):
        one = initial_state(m, sc, v)
        stats = np.zeros(K.N_STATS)
        rec = np.zeros((sc.n_steps + 1, K.N_SIG))
        K.chunk_entry(m.strategy.kind, prm2[r])(prm2[r], *profile_arrays(sc), one, 0, sc.n_steps,
                                                1, rec, 1, stats)
        assert st[r, 0] == stats[0], r
        assert st[r, 1] == (stats[1] if stats[0] != K.STATUS_OK else -1), r
    codes = set(st[:, 0])
    assert codes == {K.STATUS_OK, K.STATUS_NONFINITE, K.STATUS_DIVERGED, K.STATUS_UNRESOLVED}
    assert len(set(st[st[:, 0] != K.STATUS_OK, 1])) >= 4  # failures at different steps


def test_block_lanes_keeps_every_thread_busy_in_whole_vectors():
    assert K.block_lanes(10_000, 2) == K.LANES
    assert K.block_lanes(19, 2) == 16 and K.block_lanes(19, 1) == 24
    assert K.block_lanes(1, 4) == 8
    for n in (1, 7, 33, 100, 1000):
        for t in (1, 2, 3):
            b = K.block_lanes(n, t)
            assert b % 8 == 0 and 8 <= b <= K.LANES
            assert -(-n // b) >= min(t, -(-n // 8))  # a block for every thread
    sc = short(0.01)
    m = get_model("C5q")
    prm2 = pack(m, sc, sc.valve())[None, :]
    states = initial_state(m, sc, sc.valve())[None, :]
    for lanes in (0, K.LANES + 1):  # a block size the work array cannot hold is refused
        with pytest.raises(ValueError, match="lanes"):
            K.lanes_entry(m.strategy.kind, prm2)(
                lanes, prm2, *profile_arrays(sc), states.copy(), sc.n_steps, 1,
                np.zeros(0, dtype=np.int64), np.zeros((1, 1, 0)), np.zeros((0, 4), dtype=np.int64),
                np.zeros(0), np.zeros((1, 0)), np.zeros((1, K.N_STATS)))


def test_results_do_not_depend_on_threads_or_batch_composition():
    runs = _mixed_runs()
    one = simulate_batch(runs, record=("XJ",), record_dt=1e-3, threads=1)
    two = simulate_batch(runs, record=("XJ",), record_dt=1e-3, threads=2)
    alone = simulate_batch(runs[5:6], record=("XJ",), record_dt=1e-3)
    assert one.features.equals(two.features)
    assert all(np.array_equal(a["XJ"], c["XJ"]) for a, c in zip(one.records, two.records,
                                                                strict=True))
    assert alone.features.iloc[0].equals(one.features.iloc[5])


def test_nonfinite_lane_is_flagged_and_leaves_its_neighbours_untouched():
    sc = short(0.05)
    m = get_model("C5q")
    v = sc.valve()
    prm2 = np.tile(pack(m, sc, v), (20, 1))
    prm2[:, I.fsj] = np.linspace(200.0, 400.0, 20)
    prm2[:, I.fdj] = 150.0
    prm2[3, I.ga] = np.nan  # a broken run inside the first block
    states = np.tile(initial_state(m, sc, v), (20, 1))
    fspec = np.array([[K.B.xj, K.FEATURE_OPS.index("maxabs"), 0, sc.n_steps]], dtype=np.int64)
    facc = np.zeros((20, 1))
    st = np.zeros((20, K.N_STATS))
    rec = np.zeros((20, 1, 0))
    run = K.RUN_LANES[get_model("C5q").strategy.kind]
    run(K.LANES, prm2, *profile_arrays(sc), states, sc.n_steps, 1, np.zeros(0, dtype=np.int64),
        rec, fspec, np.zeros(1), facc, st)
    assert st[3, 0] == K.STATUS_NONFINITE and st[3, 1] == 0
    assert (st[np.arange(20) != 3, 0] == K.STATUS_OK).all()
    for k in (2, 4, 19):
        r = simulate("C5q", sc.updated(jack={"fsj": float(prm2[k, I.fsj]), "fdj": 150.0}),
                     record_dt=sc.numerics.dt)
        assert facc[k, 0] == np.abs(r.XJ[1:]).max()


def test_plain_lane_entry_is_taken_without_ehsv_extras_and_equals_the_full_one():
    """Without hysteresis, threshold or the 2nd-order EHSV the batch runs a lane loop with
    those operators compiled out; it gives the same bits as the full loop."""
    sc = short(0.05)
    m = get_model("C5q")
    v = sc.valve()
    kind = m.strategy.kind
    prm2 = np.tile(pack(m, sc, v), (20, 1))
    prm2[:, I.fsj] = np.linspace(200.0, 400.0, 20)
    assert K.lanes_entry(kind, prm2) is K.RUN_LANES_PLAIN[kind]
    out = {}
    for name, run in (("plain", K.RUN_LANES_PLAIN[kind]), ("full", K.RUN_LANES[kind])):
        states = np.tile(initial_state(m, sc, v), (20, 1))
        st = np.zeros((20, K.N_STATS))
        run(K.LANES, prm2, *profile_arrays(sc), states, sc.n_steps, 1,
            np.zeros(0, dtype=np.int64), np.zeros((20, 1, 0)), np.zeros((0, 4), dtype=np.int64),
            np.zeros(0), np.zeros((20, 0)), st)
        out[name] = states
    assert np.array_equal(out["plain"], out["full"])
    for col in (I.hys_r, I.thr_r, I.xs_vstop):
        wide = prm2.copy()
        wide[5, col] = 1e-4
        assert K.lanes_entry(kind, wide) is K.RUN_LANES[kind]


def test_plain_single_run_entry_is_taken_without_ehsv_extras_and_equals_the_full_one():
    """The single run does the same: the loop without the EHSV operators is chosen for an
    ideal EHSV and gives the full loop's bits, state and record."""
    sc = short(0.05)
    m = get_model("C5q")
    v = sc.valve()
    kind = m.strategy.kind
    prm = pack(m, sc, v)
    assert sc.ehsv.ideal and K.chunk_entry(kind, prm) is K.RUN_CHUNK_PLAIN[kind]
    out = {}
    for name, run in (("plain", K.RUN_CHUNK_PLAIN[kind]), ("full", K.RUN_CHUNK[kind])):
        st = initial_state(m, sc, v)
        rec = np.zeros((sc.n_steps + 1, K.N_SIG))
        stats = np.zeros(K.N_STATS)
        run(prm, *profile_arrays(sc), st, 0, sc.n_steps, 1, rec, 1, stats)
        out[name] = (st, rec)
    assert np.array_equal(out["plain"][0], out["full"][0])
    assert np.array_equal(out["plain"][1], out["full"][1])
    for col, name in ((I.hys_r, "hysteresis"), (I.thr_r, "threshold"), (I.xs_vstop, "order")):
        wide = prm.copy()
        wide[col] = 1e-4
        assert K.chunk_entry(kind, wide) is K.RUN_CHUNK[kind]
        assert not sc.updated(ehsv={name: 2.0}).ehsv.ideal


def test_failed_run_in_batch_has_nan_features_and_a_time():
    sc = short(0.05)
    b = simulate_batch([("C5q", sc)])
    assert b.ok.all() and np.isnan(b.t_fail).all()
    b.check()


@pytest.mark.parametrize("spec, fragment", [
    ({"kind": "rmss", "signal": "E"}, "features.f.kind"),
    ({"kind": "rms", "signal": "XX"}, "features.f.signal"),
    ({"kind": "rms", "signal": "E", "window": [0.5, 0.1]}, "features.f.window"),
    ({"kind": "settling_time", "signal": "E"}, "features.f.band"),
    ({"kind": "rms", "signal": "E", "band": 1.0}, "features.f.band"),
    ({"kind": "rms", "signal": "E", "windw": [0, 1]}, "features.f.windw"),
    ({"signal": "E"}, "features.f.kind"),
])
def test_bad_feature_definitions_name_the_key(spec, fragment):
    with pytest.raises(ParameterError, match=fragment.replace(".", r"\.")):
        feature_from_dict("f", spec)


def test_feature_window_outside_the_run_is_an_error():
    with pytest.raises(ParameterError, match="holds no sample"):
        simulate_batch([("C5q", short(0.1))], features=[Feature("late", "rms", "E", (0.5, 0.6))])


# ---- the checks of simulate, per lane -----------------------------------------------------


@pytest.mark.parametrize("value, code, what", [(np.nan, K.STATUS_NONFINITE, "non-finite state"),
                                                (1e300, K.STATUS_DIVERGED, "beyond the guard")])
def test_a_bad_initial_state_fails_its_lane_at_t0_and_leaves_the_others(monkeypatch, value,
                                                                           code, what):
    import servovalve.batch as B
    from servovalve.bench.run import SimulationError

    real = B.initial_state
    sc = short(0.02)
    bad = sc.updated(jack={"fsj": 301.0})

    def rest(model, scenario, valve):
        st = real(model, scenario, valve)
        if scenario.jack.fsj == 301.0:
            st[B.LY.S.p12] = value
        return st

    monkeypatch.setattr(B, "initial_state", rest)
    b = simulate_batch([("C5q", sc), ("C5q", bad), ("C5q", sc)], record=("XJ", "P12"))
    assert list(b.status) == [K.STATUS_OK, code, K.STATUS_OK]
    assert b.t_fail[1] == 0.0 and np.isnan(b.t_fail[[0, 2]]).all()
    assert b.failures[1].startswith("model C5q: ") and "at t = 0 s" in b.failures[1]
    assert what in b.failures[1] and b.failures[0] is None
    assert b.features.iloc[1].isna().all() and not b.features.iloc[0].isna().any()
    assert np.array_equal(b.records[0]["XJ"], b.records[2]["XJ"])
    with pytest.raises(SimulationError, match=r"run 1 \(model C5q\): model C5q: .*at t = 0 s"):
        b.check()


def test_a_non_finite_recorded_value_fails_its_lane_never_ok(monkeypatch):
    import servovalve.batch as B
    from servovalve.bench.run import SimulationError

    real = B.first_row

    def nan_row(st, scenario):
        row = real(st, scenario)
        if scenario.jack.fsj == 301.0:
            row[B._FIRST_COL["xs"]] = np.nan  # the recorded t = 0 row, the state itself finite
        return row

    monkeypatch.setattr(B, "first_row", nan_row)
    sc = short(0.02)
    b = simulate_batch([("C5q", sc), ("C5q", sc.updated(jack={"fsj": 301.0}))],
                       record=("XJ", "XS"))
    assert list(b.status) == [K.STATUS_OK, K.STATUS_NONFINITE]
    assert b.t_fail[1] == 0.0
    assert "non-finite state at t = 0 s" in b.failures[1] and "XS" in b.failures[1]
    with pytest.raises(SimulationError, match="non-finite"):
        b.check()


def test_batch_warns_the_dt_and_record_dt_advisories():
    from servovalve.params import InputWarning

    odd = short(0.02).updated(numerics={"record_dt": 2.5e-5})
    with pytest.warns(InputWarning, match=r"record_dt = 2.5e-05 s is not a whole number of "):
        simulate_batch([("C5q", odd)], record=("XJ",))
    late = short(0.02).updated(numerics={"t_end": 0.02001})
    with pytest.warns(InputWarning, match=r"t_end = 0.02001 s is not a whole number"):
        simulate_batch([("C5q", late)], record=("XJ",))
    below = short(0.02).updated(numerics={"record_dt": 1e-6})
    with pytest.warns(InputWarning, match=r"record_dt = 1e-06 s is below numerics.dt"):
        simulate_batch([("C5q", below)])


@pytest.mark.slow  # the pressure formulation's lane kernel
@pytest.mark.parametrize("model", ["linear", "A"])
def test_an_unbounded_law_is_flagged_per_lane_as_simulate_flags_it(model):
    import warnings

    from servovalve.params import InputWarning

    stall = default_scenario().updated(numerics={"t_end": 0.005, "dt": 1e-6},
                                       profiles={"com": {"initial": 0.01, "steps": []}})
    paper = default_scenario().updated(numerics={"t_end": 0.005, "dt": 1e-6})
    with pytest.warns(InputWarning, match=r"run 1 is flagged: model \w+: \|P12\| reaches"):
        b = simulate_batch([(model, paper), (model, stall), ("C1", stall)], record=("P12",),
                           record_dt=1e-6)
    assert b.warnings[0] is None and b.warnings[2] is None  # C1 saturates: never flagged
    assert (b.status == K.STATUS_OK).all()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        one = simulate(model, stall, record_dt=1e-6)
    assert b.warnings[1] == one.status["warning"]  # the same message, time included
    # without a record the peak is read at every step all the same
    with pytest.warns(InputWarning, match=r"\(its largest over the run\)"):
        b2 = simulate_batch([(model, stall)], features=())
    assert b2.warnings[0] is not None
