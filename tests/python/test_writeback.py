"""dercoord.apply_setpoints: a step's set-points written back into the pandapower net.

pandapower's Newton-Raphson on the written-back net (same shunt treatment as
test_pf_vs_pandapower.py) must reproduce the step's ``vm_pu_after``; set-points within 1 mW of
zero or of their schedule are written as that value.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest

pp = pytest.importorskip("pandapower")
pytest.importorskip("simbench")

import dercoord  # noqa: E402
from dercoord.writeback import SETPOINT_ROUND_KW, round_setpoints  # noqa: E402

import coordination_cases as cases  # noqa: E402
from conftest import run_pandapower  # noqa: E402

GRID = "1-LV-rural2--2-sw"
VM_ATOL_PU = 1e-6


def _vm_difference_pu(net, case: dict, step: dict) -> float:
    """Largest |pandapower - step["vm_pu_after"]| over every bus of the case."""
    position = {node["id"]: k for k, node in enumerate(case["nodes"])}
    node_of_bus = {int(b): n for b, n in case["meta"]["pandapower"]["node_of_bus"].items()}
    buses = sorted(node_of_bus)
    theirs = net.res_bus.vm_pu.loc[buses].to_numpy()
    ours = np.asarray(step["vm_pu_after"])[[position[node_of_bus[b]] for b in buses]]
    return float(np.max(np.abs(theirs - ours)))


@pytest.fixture(scope="module")
def winter_step():
    case = cases.winter_evening(GRID)
    step = dercoord.run_step(case)
    return case, step


def test_written_back_simbench_net_gives_the_steps_voltages(winter_step):
    case, step = winter_step
    assert step["coordinated"] and step["before"]["violations"], "the step must be controlled"
    assert step["after"]["violations"] == []
    original = cases.simbench_net(GRID)
    loads_before = original.load.copy()
    net = dercoord.apply_setpoints(original, case, step)
    assert net is not original
    assert original.load.equals(loads_before), "the given net is left as it was"
    run_pandapower(net)
    assert _vm_difference_pu(net, case, step) <= VM_ATOL_PU
    # The importer folded the storages into the base load: they are off in the written net.
    assert not net.storage.in_service.any()
    # The coordination changed the state: the schedules' voltages are far from these.
    assert step["before"]["vm_min_pu"] < net.res_bus.vm_pu.min() - 0.05


def test_rounding_snaps_values_within_a_milliwatt(winter_step):
    case, step = winter_step
    rounded = round_setpoints(case, step["households"])
    by_id = {h["id"]: h for h in case["households"]}
    n_tiny = 0
    for hid, setpoints in step["households"].items():
        for name, value in setpoints.items():
            if 0.0 < abs(value) <= SETPOINT_ROUND_KW:
                n_tiny += 1
                assert rounded[hid][name] == 0.0, (hid, name, value)
            elif abs(value) > SETPOINT_ROUND_KW and name == "p_hp_kw":
                schedule = by_id[hid]["hp"]["p_set_kw"]
                if abs(value - schedule) <= SETPOINT_ROUND_KW:
                    assert rounded[hid][name] == schedule
                else:
                    assert rounded[hid][name] == value
    assert n_tiny > 0, "the solver leaves tiny values on this step"


def test_rounding_of_one_household():
    case = cases.winter_evening(GRID)
    h = case["households"][0]
    h["ev"]["p_sched_kw"], h["hp"]["p_set_kw"], h["hp"]["pf"] = 3.68, 1.5, 1.0
    setpoints = {h["id"]: {"p_ev_kw": 2.97e-08, "q_ev_kvar": -4e-7, "p_hp_kw": 1.5 + 4e-7,
                           "q_hp_kvar": 0.0, "p_pv_kw": 2e-6, "q_pv_kvar": 0.25,
                           "p_ev_dn_kw": 3.68 - 2.97e-08}}
    got = round_setpoints(case, setpoints)[h["id"]]
    assert got == {"p_ev_kw": 0.0, "q_ev_kvar": 0.0, "p_hp_kw": 1.5, "q_hp_kvar": 0.0,
                   "p_pv_kw": 2e-6, "q_pv_kvar": 0.25, "p_ev_dn_kw": 3.68 - 2.97e-08}
    assert round_setpoints(case, setpoints, round_kw=None)[h["id"]] == setpoints[h["id"]]
    # Written back: the load row carries base load + 0 kW EV + 1.5 kW HP exactly, less the
    # 2e-6 kW PV (this household has no sgen row: its PV goes into the load row).
    others = {g["id"]: {} for g in case["households"][1:]}
    net = dercoord.apply_setpoints(cases.simbench_net(GRID), case, {**setpoints, **others})
    row = h["meta"]["pandapower"]["index"]
    assert net.load.at[row, "p_mw"] == (h["p_load_kw"] + 0.0 + 1.5 - 2e-6) / 1000.0


def _small_net():
    """MV slack, a transformer and three LV buses: a load with a storage at bus 2, an sgen
    alone at bus 3 (the importer creates a household for it)."""
    net = pp.create_empty_network()
    mv = pp.create_bus(net, vn_kv=20.0)
    b1, b2, b3 = (pp.create_bus(net, vn_kv=0.4) for _ in range(3))
    pp.create_ext_grid(net, mv, vm_pu=1.0)
    pp.create_transformer(net, mv, b1, std_type="0.25 MVA 20/0.4 kV")
    pp.create_line(net, b1, b2, length_km=0.3, std_type="NAYY 4x50 SE")
    pp.create_line(net, b2, b3, length_km=0.3, std_type="NAYY 4x50 SE")
    pp.create_load(net, b2, p_mw=0.020, q_mvar=0.005, scaling=0.5)
    pp.create_storage(net, b2, p_mw=0.004, max_e_mwh=0.01)
    pp.create_sgen(net, b3, p_mw=0.010, q_mvar=0.0, sn_mva=0.012)
    return net


def test_created_households_and_inplace():
    net = _small_net()
    case = dercoord.from_pandapower(net)
    assert [h["meta"]["pandapower"]["table"] for h in case["households"]] == ["load", "sgen"]
    for h in case["households"]:
        h["ev"] = {"s_kva": 11.0, "p_sched_kw": 11.0, "soc": 0.2}
    case["limits"] = {"v_min_pu": 0.975}  # the schedules give 0.964 pu
    step = dercoord.run_step(case)
    assert step["coordinated"]
    same = dercoord.apply_setpoints(net, case, step, inplace=True)
    assert same is net
    assert len(net.load) == 2 and net.load.name.iloc[-1] == f"dercoord household {case['households'][1]['id']}"
    assert net.load.at[0, "scaling"] == 1.0 and not net.storage.in_service.any()
    pv_id = case["households"][1]["id"]
    assert net.sgen.at[0, "p_mw"] == pytest.approx(step["households"][pv_id]["p_pv_kw"] / 1000.0)
    run_pandapower(net)
    assert _vm_difference_pu(net, case, step) <= VM_ATOL_PU


def test_household_without_pandapower_origin_is_refused():
    case = copy.deepcopy(cases.winter_evening(GRID))
    del case["households"][0]["meta"]
    with pytest.raises(dercoord.InputError, match="meta.pandapower"):
        dercoord.apply_setpoints(cases.simbench_net(GRID), case,
                                 {h["id"]: {} for h in case["households"]})
