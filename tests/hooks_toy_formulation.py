"""A formulation outside the package, for tests/test_hooks.py: the pressure formulation's every
hook under a kernel code of its own (registered at run time)."""

from __future__ import annotations

from servovalve.formulations import pressure as _p

KIND = 90
STATES: tuple[str, ...] = ()
MAXIT = _p.MAXIT
SATURATES = _p.SATURATES
linearize, finish, initial_slots = _p.linearize, _p.finish, _p.initial_slots
steady_p12, zero_flow_force, operating_p12 = _p.steady_p12, _p.zero_flow_force, _p.operating_p12
valve_coefficients, LINEAR_OUTPUTS, linear_rows = (_p.valve_coefficients, _p.LINEAR_OUTPUTS,
                                                   _p.linear_rows)
no_load_kq, guard_pressure, flow_at_p12 = _p.no_load_kq, _p.guard_pressure, _p.flow_at_p12
rig_caveat, gain_fit_law = _p.rig_caveat, _p.gain_fit_law
VALVE_FMU_INPUTS, VALVE_FMU_OUTPUTS, valve_fmu_law = (_p.VALVE_FMU_INPUTS, _p.VALVE_FMU_OUTPUTS,
                                                      _p.valve_fmu_law)
valve_law, valve_law_args = _p.valve_law, _p.valve_law_args
PROGPY_SLOTS, PROGPY_OUTPUTS, REFUSALS = _p.PROGPY_SLOTS, _p.PROGPY_OUTPUTS, _p.REFUSALS
