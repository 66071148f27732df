"""dercoord's Newton-Raphson (KLU) engine: equal to the sweep on every radial SimBench LV grid,
and against pandapower's Newton-Raphson on meshed grids.

Meshed grids: the SimBench LV grids have no normally-open switches, so meshed variants are
built by adding ties — a cable between the far ends of two feeders, a cable closing a loop
inside one feeder, and a cable parallel to the first line of a feeder — and pandapower's CIGRE MV
network with its three normally-open switches closed (three rings). Required: the same
tolerances as the sweep against pandapower (|dvm| <= 1e-6 pu, |dva| <= 1e-4 deg, loading
1e-3 points, losses 1e-6 MW); against the sweep on radial grids |dV| <= 1e-9 pu.

The importer refuses loops (``_check_radial``); until it grows an ``allow_meshed`` option these
tests import meshed nets with that check reduced to its island part (the C++ network build
still rejects islands) and opt in with ``"power_flow": {"allow_meshed": true}``.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest

import dercoord
from dercoord.case import Case
from dercoord.importers import pandapower as dpp
from dercoord.importers import simbench as dsb
from dercoord.importers.pandapower import from_pandapower

from conftest import assert_matches_pandapower, run_pandapower
from test_pf_vs_pandapower import profile_steps

MESHED_SIMBENCH = ["1-LV-rural1--2-sw", "1-LV-rural3--0-sw", "1-LV-semiurb4--1-sw",
                   "1-LV-semiurb5--2-sw", "1-LV-urban6--0-sw"]


def meshed_case(net, *, name: str, method: str = "auto") -> dict:
    """Import a meshed net (loops allowed) and opt the case into meshed power flow."""
    original = dpp._check_radial

    def islands_only(net_, node_of_bus, lines, trafos, slack_node):
        del lines, trafos, slack_node  # loops are allowed; Network::build still finds islands
        return None

    dpp._check_radial = islands_only
    try:
        case = from_pandapower(net, name=name)
    finally:
        dpp._check_radial = original
    case["power_flow"] = {"method": method, "allow_meshed": True}
    return case


def _feeders(net):
    """Lists of buses per LV feeder (the components left when the LV busbars are removed)."""
    import networkx as nx
    import pandapower.topology as top

    graph = top.create_nxgraph(net, respect_switches=True)
    busbars = set(net.trafo.lv_bus.astype(int))
    graph.remove_nodes_from(busbars | set(net.trafo.hv_bus.astype(int)))
    return [sorted(c, key=lambda b: nx.shortest_path_length(
        top.create_nxgraph(net), source=int(net.trafo.lv_bus.iloc[0]), target=b))
        for c in nx.connected_components(graph)]


def add_ties(net) -> int:
    """Ties between feeders, inside a feeder and in parallel; returns the loops added."""
    import pandapower as pp

    feeders = sorted((f for f in _feeders(net) if len(f) >= 3), key=len, reverse=True)
    assert len(feeders) >= 2, "needs two feeders of three buses or more"
    a, b = feeders[0], feeders[1]
    pp.create_line(net, a[-1], b[-1], length_km=0.15, std_type="NAYY 4x150 SE", name="tie_ab")
    pp.create_line(net, a[1], a[-2] if a[-2] != a[1] else a[-1], length_km=0.1,
                   std_type="NAYY 4x150 SE", name="tie_aa")
    first = net.line[(net.line.from_bus == a[0]) | (net.line.to_bus == a[0])].index[0]
    line = net.line.loc[first]
    pp.create_line_from_parameters(
        net, int(line.from_bus), int(line.to_bus), length_km=float(line.length_km),
        r_ohm_per_km=float(line.r_ohm_per_km), x_ohm_per_km=float(line.x_ohm_per_km),
        c_nf_per_km=float(line.c_nf_per_km), max_i_ka=float(line.max_i_ka), name="parallel")
    return 3


@pytest.mark.parametrize("code", dsb.LV_GRID_CODES)
def test_newton_equals_the_sweep_on_radial_simbench_lv_grid(simbench_grid, code):
    grid = simbench_grid(code)
    p_kw, q_kvar = dsb.profile_injections(grid.case, grid.net, grid.profiles)
    steps = np.array(profile_steps(grid))
    handle = Case.from_dict(grid.case).handle
    sweep = handle.power_flow_batch(p_kw[steps], q_kvar[steps], method="sweep")
    newton = handle.power_flow_batch(p_kw[steps], q_kvar[steps], method="newton")
    assert sweep.n_not_converged == 0 and newton.n_not_converged == 0
    assert set(newton.method) == {"newton"} and set(sweep.method) == {"sweep"}
    dv = np.abs(sweep.vm_pu * np.exp(1j * np.deg2rad(sweep.va_deg))
                - newton.vm_pu * np.exp(1j * np.deg2rad(newton.va_deg)))
    assert dv.max() <= 1e-9, f"{code}: max |dV| {dv.max():.2e} pu"
    np.testing.assert_allclose(newton.loading_percent, sweep.loading_percent, rtol=0, atol=1e-7)
    np.testing.assert_allclose(newton.losses_kw, sweep.losses_kw, rtol=0, atol=1e-8)
    # The in-library cross-check reports the same agreement.
    checked = handle.power_flow_batch(p_kw[steps], q_kvar[steps], verify=True)
    assert np.nanmax(checked.verify_max_dv_pu) <= 1e-9
    single = handle.power_flow(p_kw[steps[0]], q_kvar[steps[0]], verify=True)
    assert single.method == "sweep" and single.verify_max_dv_pu <= 1e-9, single.method_reason


@pytest.mark.parametrize("code", MESHED_SIMBENCH)
def test_meshed_simbench_lv_grid_matches_pandapower_nr(simbench_grid, code):
    grid = simbench_grid(code)
    net = grid.fresh_net()
    add_ties(net)
    for step in profile_steps(grid)[:3]:
        dsb.apply_profiles(net, step, grid.profiles)
        run_pandapower(net)
        case = meshed_case(net, name=code)
        result = dercoord.power_flow(case)
        assert result.core.method == "newton", result.core.method_reason
        assert "meshed (3 independent loops)" in result.core.method_reason
        assert_matches_pandapower(result, net, case, label=f"{code}+ties@{step}")


def test_cigre_mv_with_its_rings_closed_matches_pandapower_nr():
    import pandapower.networks as pn

    net = pn.create_cigre_network_mv(with_der=False)
    net.switch["closed"] = True  # S1, S2, S3 are normally open: closing them makes three rings
    run_pandapower(net)
    case = meshed_case(net, name="cigre_mv_closed")
    result = dercoord.power_flow(case)
    assert result.core.method == "newton"
    assert_matches_pandapower(result, net, case, label="cigre_mv_rings_closed")


def test_sweep_on_a_meshed_case_names_a_branch_on_a_loop(simbench_grid):
    grid = simbench_grid("1-LV-rural1--2-sw")
    net = grid.fresh_net()
    add_ties(net)
    case = Case.from_dict(meshed_case(net, name="rural1+ties", method="sweep"))
    with pytest.raises(dercoord.TopologyError, match=r"lines\[\d+\] \(id \d+\): is on a loop; "
                       r"the backward-forward sweep"):
        case.handle.power_flow()


def test_meshed_cases_need_the_opt_in(simbench_grid):
    grid = simbench_grid("1-LV-rural1--2-sw")
    net = grid.fresh_net()
    add_ties(net)
    case = meshed_case(net, name="rural1+ties")
    del case["power_flow"]["allow_meshed"]
    with pytest.raises(dercoord.TopologyError, match="closes a loop"):
        Case.from_dict(copy.deepcopy(case)).handle
