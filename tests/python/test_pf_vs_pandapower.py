"""dercoord's sweep against pandapower's Newton-Raphson on every SimBench LV grid and on
pandapower.networks LV feeders.

Both tools model the same branches: lines as pi sections with half the shunt (charging and
conductance) at each end, transformers as a T (leakage split 50/50, magnetising branch from
pfe_kw and i0_percent) turned exactly into a pi, behind an ideal transformer on the HV side —
so the shunts are kept on BOTH sides. Angles follow pandapower: LV angle = HV angle - shift
(Dyn5: -150 deg). Loadings: lines ``max(i_from, i_to) / (max_i_ka df parallel)``, transformers
``max over sides of i / (sn / (sqrt(3) vn))`` (``trafo_loading="current"``).

Per SimBench grid, six profile steps: the first, the heaviest (largest total absolute load),
the largest net generation, and three spread over the year. Required: |dvm| <= 1e-6 pu,
|dva| <= 1e-4 deg, |dloading| <= 1e-3 percentage points, |dlosses| <= 1e-6 MW.
"""
from __future__ import annotations

import numpy as np
import pytest

import dercoord
from dercoord.case import Case
from dercoord.importers import simbench as dsb
from dercoord.importers.pandapower import balanced_equivalent, from_pandapower

from conftest import assert_matches_pandapower, run_pandapower

SPREAD_STEPS = (9_000, 18_000, 27_000)


def profile_steps(grid) -> list[int]:
    """First, heaviest-load, largest-generation and three spread steps (distinct, sorted)."""
    p_kw, _ = dsb.profile_injections(grid.case, grid.net, grid.profiles)
    heaviest = dsb.heaviest_step(grid.net, grid.profiles)
    most_generation = int(np.argmax(p_kw.sum(axis=1)))
    return sorted({0, heaviest, most_generation, *SPREAD_STEPS})


@pytest.mark.parametrize("code", dsb.LV_GRID_CODES)
def test_simbench_lv_grid_matches_pandapower_nr(simbench_grid, code):
    grid = simbench_grid(code)
    for step in profile_steps(grid):
        dsb.apply_profiles(grid.net, step, grid.profiles)
        run_pandapower(grid.net)
        case = from_pandapower(grid.net, name=code)
        result = dercoord.power_flow(case)
        assert_matches_pandapower(result, grid.net, case, label=f"{code}@{step}")


@pytest.mark.parametrize("code", dsb.LV_GRID_CODES)
def test_profile_injections_equal_the_imported_step(simbench_grid, code):
    """The vectorised year of injections equals importing each step and scheduling it."""
    grid = simbench_grid(code)
    p_kw, q_kvar = dsb.profile_injections(grid.case, grid.net, grid.profiles)
    assert p_kw.shape == (len(grid.profiles[("load", "p_mw")]), len(grid.case["nodes"]))
    step = dsb.heaviest_step(grid.net, grid.profiles)
    dsb.apply_profiles(grid.net, step, grid.profiles)
    scheduled_p_kw, scheduled_q_kvar = Case.from_dict(
        from_pandapower(grid.net)).handle.scheduled_injections()
    np.testing.assert_allclose(p_kw[step], scheduled_p_kw, rtol=0, atol=1e-9)
    np.testing.assert_allclose(q_kvar[step], scheduled_q_kvar, rtol=0, atol=1e-9)


@pytest.mark.parametrize("code", ["1-LV-rural1--2-sw", "1-LV-semiurb5--0-sw",
                                  "1-LV-urban6--1-sw"])
def test_batched_solves_equal_single_solves(simbench_grid, code):
    grid = simbench_grid(code)
    p_kw, q_kvar = dsb.profile_injections(grid.case, grid.net, grid.profiles)
    steps = np.array(profile_steps(grid))
    case = Case.from_dict(grid.case)
    # The batch starts each step from the previous step's voltages, a single solve from flat:
    # both stop within tol_pu of the fixed point, so a tight tol_pu makes them agree to 1e-12.
    batch = dercoord.power_flow_batch(case, p_kw[steps], q_kvar[steps], tol_pu=1e-13)
    assert batch.n_not_converged == 0
    for row, step in enumerate(steps):
        single = dercoord.power_flow(case, p_kw=p_kw[step], q_kvar=q_kvar[step], tol_pu=1e-13)
        for name in ("vm_pu", "va_deg", "loading_percent", "i_from_a", "p_from_kw",
                     "q_from_kvar"):
            np.testing.assert_allclose(getattr(batch, name)[row], getattr(single, name),
                                       rtol=1e-12, atol=1e-12, err_msg=f"{name} step {step}")
        assert abs(batch.losses_kw[row] - single.losses_kw) <= 1e-12 * max(1.0, single.losses_kw)
    frame = batch.bus_frame("vm_pu")
    assert list(frame.columns) == list(case.handle.node_ids)


def _pandapower_lv_feeders():
    import pandapower.networks as pn

    return {
        "kerber_landnetz_kabel_1": pn.create_kerber_landnetz_kabel_1,
        "kerber_dorfnetz": pn.create_kerber_dorfnetz,
        "ieee_european_lv_balanced": lambda: balanced_equivalent(
            pn.ieee_european_lv_asymmetric()),
    }


@pytest.mark.parametrize("feeder", sorted(_pandapower_lv_feeders()))
@pytest.mark.parametrize("load_scale", [1.0, 3.0])
def test_pandapower_network_lv_feeder_matches_pandapower_nr(feeder, load_scale):
    """Radial LV feeders of pandapower.networks, as given and with loads tripled."""
    net = _pandapower_lv_feeders()[feeder]()
    net.load["scaling"] = load_scale
    run_pandapower(net)
    case = from_pandapower(net, name=feeder)
    result = dercoord.power_flow(case)
    assert_matches_pandapower(result, net, case, label=f"{feeder}@x{load_scale:g}")
