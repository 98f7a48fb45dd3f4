"""Shared fixtures: bench runs of the default scenario are computed once per session."""

from __future__ import annotations

import functools
import os

import numpy as np
import pytest

# the suite runs numba's single-run kernels and builds no shared library of them in the
# background (tests/test_native_warm.py turns servovalve.native.warm on where it tests it)
os.environ.setdefault("SERVOVALVE_NATIVE_KERNEL", "0")


@functools.cache
def _run(model: str, dt: float | None = None, fsj: float | None = None,
         fdj: float | None = None):
    from servovalve.bench import default_scenario, simulate

    sc = default_scenario()
    if fsj is not None:
        sc = sc.updated(jack={"fsj": fsj, "fdj": fdj})
    return simulate(model, sc, dt=dt)


@pytest.fixture(scope="session")
def paper_run():
    """``paper_run(model, dt=None, fsj=None, fdj=None)`` -> cached Result of the paper scenario."""
    return _run


def window(res, t0: float, t1: float) -> slice:
    """Index slice of recorded samples with t0 <= t < t1."""
    i0, i1 = np.searchsorted(res.t, [t0, t1])
    return slice(int(i0), int(i1))


# The heaviest tests. `python -m pytest` (no paths, no -m) skips them; `python -m pytest -m slow`
# runs them (`.ci/run` runs both), and so does naming their files or `tests`. A test is here when
# it is slow in a warm process (subprocesses, a whole FMU, a study killed and resumed, the
# benchmark harness) or when it is the only user of a kernel specialisation every other test can
# do without (the HF Newton scheme). A pattern is a node id, ``*`` standing for anything.
SLOW = (
    # the benchmark and probe harnesses: many kernels in fresh subprocesses
    "tests/test_benchmarks_smoke.py::*",
    "tests/test_probe_smoke.py::*",
    # studies killed, interrupted and resumed in real processes; the Dask cluster
    "tests/test_study_kill.py::*",
    "tests/test_study.py::test_study_killed_by_sigkill_resumes_without_losing_or_repeating_a_run",
    "tests/test_study.py::test_dask_local_cluster_gives_the_same_dataset_as_the_local_path",
    "tests/test_cli_output.py::test_ctrl_c_in_a_study_says_how_to_resume",
    # compiles a model from an empty cache on purpose
    "tests/test_precompile.py::test_workers_fill_the_cache_of_every_cold_kernel",
    "tests/test_cli_output.py::test_a_cold_cache_is_announced_once_and_a_warm_one_is_silent",
    # the README's main job (.ci/run also runs it as a smoke test) and every model in a process
    "tests/test_cli_bench.py::test_demo_writes_index_table_and_every_figure",
    "tests/test_cli.py::test_characteristic_all_models_in_a_real_process",
    # FMUs built, then simulated by FMPy in subprocesses
    "tests/test_fmi.py::*",
    # the progpy adapter and its estimators
    "tests/test_health.py::*",
    # a copy of the package with every layout declaration reversed, compiled in a subprocess
    "tests/test_layout.py::test_reversed_declarations_give_bit_identical_results",
    # the HF Newton scheme (its own kernel code)
    "*newton*",
    "tests/test_physics.py::test_hf_linearly_implicit_is_as_accurate_as_converged_backward_euler",
    # the lane kernels of the pressure and SQ formulations (the quick run keeps the flow and HF
    # ones, see QUICK): the mixed-formulation batches
    "tests/test_physics.py::test_lanes_equal_single_runs_bit_for_bit[*]",
    "tests/test_batch.py::test_batch_records_are_bit_identical_to_single_runs",
    "tests/test_batch.py::test_batch_features_equal_full_resolution_single_run_bit_for_bit",
    "tests/test_batch.py::test_results_do_not_depend_on_threads_or_batch_composition",
    "tests/test_batch.py::test_lane_final_states_and_stats_equal_single_runs[HF]",
    # the conformance matrix's batch cells compile every formulation's lane kernel; the quick
    # run keeps C5q's (see QUICK)
    "tests/test_conformance.py::test_cell[*-lanes]",
    "tests/test_conformance.py::test_cell[*-study]",
    # the toy model's own kernels (a new kernel code): what runs it on the bench is slow (its
    # registration and refusals stay quick)
    "tests/test_toy_model.py::test_the_matrix_runs_on_the_toy[*]",
    "tests/test_toy_model.py::test_the_features_evaluate_the_scaled_law",
    "tests/test_toy_model.py::test_a_declared_refusal_that_is_not_raised_fails_its_cell",
    # the quick run compiles no HF lane kernel: these need one (the reversed-layout test above
    # covers the layout too)
    "tests/test_layout.py::test_first_row_and_records_read_each_signal_from_its_state",
    "tests/test_physics.py::test_a_run_that_diverges_fails_alone_in_a_batch_and_raises_alone",
    # seconds each even with the kernels cached: the whole rig through the CLI, the data-sheet
    # round trips on the stand, SQ's partials by finite differences of its static solver
    "tests/test_rig.py::test_cli_full_rig_writes_every_output",
    "tests/test_rig.py::test_cli_rig_with_a_datasheet",
    "tests/test_rig.py::test_datasheet_round_trip_*",
    "tests/test_mutants_physics.py::test_valve_coefficients_are_the_slopes_of_the_law_with_a_leak[*-SQ]",
    "tests/test_mutants_physics.py::test_port_pressure_rows_of_the_plant_are_the_chamber_balances[*-SQ]",
)
#: Exceptions to SLOW: the flow formulation's lane kernel stays in the quick run (the batch
#: tests of the quick run compile it anyway).
QUICK = ("tests/test_physics.py::test_lanes_equal_single_runs_bit_for_bit[C5q]",
         "tests/test_conformance.py::test_cell[C5q-lanes]",
         "tests/test_conformance.py::test_cell[C5q-study]")


def pytest_collection_modifyitems(config, items):
    import re

    # the site test needs the built site and a browser: only `-m docs` (or an expression naming
    # docs) runs it
    if "docs" not in (config.option.markexpr or ""):
        site = [it for it in items if it.get_closest_marker("docs")]
        if site:
            config.hook.pytest_deselected(items=site)
            items[:] = [it for it in items if not it.get_closest_marker("docs")]

    def matches(item, patterns):
        return any(re.fullmatch(re.escape(p).replace(r"\*", ".*"), item.nodeid) for p in patterns)

    # listed here, or marked @pytest.mark.slow where it is written
    slow = [it for it in items if (matches(it, SLOW) or it.get_closest_marker("slow"))
            and not matches(it, QUICK)]
    for item in slow:
        item.add_marker(pytest.mark.slow)
    default_run = config.args_source == pytest.Config.ArgsSource.TESTPATHS
    if slow and default_run and not config.option.markexpr:
        config.hook.pytest_deselected(items=slow)
        keep = set(map(id, slow))
        items[:] = [it for it in items if id(it) not in keep]
