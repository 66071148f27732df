"""The CVXPY reference of the three-phase coordination model (reference_lindist3flow.py)
checked against the exact unbalanced power flow, so that it can serve as the reference of the
C++ model.

- At fixed injections the linear model's voltages are within the linearisation's error of the
  exact power flow (dercoord's, itself checked against OpenDSS and power-grid-model to 1e-6 pu
  in test_power_flow_3ph.py). The tolerances are the measured errors rounded up: 1.4e-4 pu on
  the three-bus case, 1.3e-3 pu on the IEEE European LV feeder (the published LinDist3Flow
  errors on IEEE feeders are of that order), 4.0e-3 pu on the PV-heavy rural3 summer noon.
  Measured with the model broken on purpose: M_P / M_Q without the 120-degree rotation gives
  2.3e-2 pu on the three-bus case and 6.1e-2 pu on the IEEE feeder (the SimBench lines have no
  zero-sequence data, so no coupling); the Dyn handled as a YNyn (its source impedance's zero
  sequence left in) 1.05 pu on the IEEE feeder.
- Solved, the model meets its limits with zero slacks on the feasible cases, its voltages at
  its own set-points are within the same linearisation error of the exact power flow, and on
  the infeasible case exactly phase a's current limit is unmet.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import coordination_cases as cc
import dercoord
from reference_lindist3flow import ReferenceLinDist3Flow, linear_voltages, with_setpoints

ROOT = Path(__file__).resolve().parents[2]
UNMET_TOL = 1e-7


def _three_bus() -> dict:
    return json.loads((ROOT / "tests/data/cases/three_bus_unbalanced/case.json").read_text())


def _ieee_565() -> dict:
    return dercoord.from_opendss(str(ROOT / "examples/ieee_eu_lv_opendss/Master.dss"),
                                 time_step=565)


def _summer_phased() -> dict:
    from dercoord.phasing import assign_phases
    return assign_phases(cc.summer_noon())


@pytest.mark.parametrize("make, tol_pu", [(_three_bus, 3e-4), (_ieee_565, 2e-3),
                                           (_summer_phased, 5e-3)],
                         ids=["three_bus_unbalanced", "ieee_eu_lv_565", "rural3_summer_phased"])
def test_linear_voltages_are_within_the_linearisation_error(make, tol_pu):
    case = make()
    exact = np.asarray(dercoord.power_flow(case).vm_pu)
    err = np.abs(linear_voltages(case) - exact).max()
    assert err <= tol_pu, f"linear model off the exact power flow by {err:.3e} pu"


def _unmet(res: dict) -> set:
    out = set()
    for kind in ("s_lo", "s_hi", "s_l"):
        for key, s in res[kind].items():
            out |= {(kind, key, "abc"[p]) for p in range(3) if s[p] > UNMET_TOL}
    out |= {("s_vuf", key, None) for key, s in res["s_vuf"].items() if s > UNMET_TOL}
    return out


@pytest.mark.parametrize("make, tol_pu", [(cc.winter_one_phase, 5e-3),
                                           (cc.summer_one_phase_pv, 5e-3),
                                           (cc.reactive_only_3ph, 1.5e-2)],
                         ids=["winter_one_phase", "summer_one_phase_pv", "reactive_only_3ph"])
def test_feasible_cases_meet_every_limit_in_the_model(make, tol_pu):
    case = make()
    res = ReferenceLinDist3Flow(case).solve()
    assert res["status"] == "optimal"
    assert _unmet(res) == set()
    lim = {"v_min_pu": 0.9, "v_max_pu": 1.1, **case.get("limits", {})}
    slack = case["slack"]["node"]
    vm = np.array([v for n, v in res["vm_pu"].items() if n != slack])
    assert vm.min() >= lim["v_min_pu"] - 1e-8 and vm.max() <= lim["v_max_pu"] + 1e-8
    # the model's voltages at its own set-points are the exact ones up to the linearisation
    exact = np.asarray(dercoord.power_flow(with_setpoints(case, res["households"])).vm_pu)
    model = np.array([res["vm_pu"][n["id"]] for n in case["nodes"]])
    assert np.abs(model - exact).max() <= tol_pu


def test_reactive_only_keeps_the_charging_power():
    case = cc.reactive_only_3ph()
    res = ReferenceLinDist3Flow(case).solve()
    for k in (1, 2, 3):
        assert res["households"][k]["p_ev_kw"] == pytest.approx(3.0, abs=1e-6)
        assert res["households"][k]["q_ev_kvar"] > 0.1


def test_infeasible_case_names_phase_a_of_the_line_only():
    case = cc.infeasible_one_phase()
    res = ReferenceLinDist3Flow(case).solve()
    assert res["status"] == "optimal"
    assert _unmet(res) == {("s_l", ("line", 10), "a")}
    # every flexible kW on phase a is used before the penalty is paid (to 1e-2 kW: at the
    # penalty's scale, an objective of 1.3e7 EUR/h, Clarabel leaves 5e-4 kW)
    assert res["households"][1]["p_ev_kw"] == pytest.approx(0.0, abs=1e-2)
    assert res["households"][1]["p_hp_kw"] == pytest.approx(0.0, abs=1e-2)
