"""Regression around pandapower's backward-forward sweep, and numbering invariance.

pandapower 3.5.6's ``algorithm="bfsw"`` fails on the scenario-0 SimBench LV grids, whose slack
(ext_grid) bus is not the first bus: ``ValueError: negative axis 1 index: -1`` (simbench issue
#33). ``test_pandapower_bfsw_still_fails_on_scenario_0`` asserts that it still fails, so that it
starts failing (and tells us) when upstream fixes it; our sweep must give the NR answer there
regardless. Our result must also not depend on the order of nodes, lines or households in the
case (the internal order comes from the topology alone).
"""
from __future__ import annotations

import copy

import numpy as np
import pytest

import dercoord
from dercoord.importers import simbench as dsb

from conftest import assert_matches_pandapower, run_pandapower

SCENARIO_0_CODES = [code for code in dsb.LV_GRID_CODES if code.endswith("--0-sw")]


@pytest.mark.parametrize("code", SCENARIO_0_CODES)
def test_pandapower_bfsw_still_fails_on_scenario_0(simbench_grid, code):
    net = simbench_grid(code).fresh_net()
    assert net.ext_grid.bus.iloc[0] != net.bus.index[0]
    with pytest.raises(ValueError, match="negative axis 1 index"):
        run_pandapower(net, algorithm="bfsw")


@pytest.mark.parametrize("code", SCENARIO_0_CODES)
def test_our_sweep_gives_the_nr_answer_where_bfsw_fails(simbench_grid, code):
    grid = simbench_grid(code)
    step = dsb.heaviest_step(grid.net, grid.profiles)
    dsb.apply_profiles(grid.net, step, grid.profiles)
    run_pandapower(grid.net, algorithm="nr")
    case = dercoord.from_pandapower(grid.net, name=code)
    assert_matches_pandapower(dercoord.power_flow(case), grid.net, case,
                              label=f"{code}@{step} (bfsw case)")


def permuted_case(case: dict, rng: np.random.Generator) -> dict:
    """The same case with nodes, lines, transformers and households in a random order."""
    shuffled = copy.deepcopy(case)
    for key in ("nodes", "lines", "transformers", "households"):
        order = rng.permutation(len(shuffled[key]))
        shuffled[key] = [shuffled[key][i] for i in order]
    return shuffled


@pytest.mark.parametrize("code", ["1-LV-rural3--0-sw", "1-LV-semiurb4--2-sw"])
def test_result_is_invariant_to_the_order_of_the_case(simbench_grid, code):
    grid = simbench_grid(code)
    step = dsb.heaviest_step(grid.net, grid.profiles)
    dsb.apply_profiles(grid.net, step, grid.profiles)
    case = dercoord.from_pandapower(grid.net)
    reference = dercoord.power_flow(case)
    shuffled = dercoord.power_flow(permuted_case(case, np.random.default_rng(20260101)))
    for table in ("res_bus", "res_line", "res_trafo"):
        ours = getattr(shuffled, table).sort_index()
        expected = getattr(reference, table).sort_index()
        assert list(ours.index) == list(expected.index)
        np.testing.assert_allclose(ours.to_numpy(), expected.to_numpy(), rtol=0, atol=1e-12,
                                   err_msg=table)
    assert abs(shuffled.losses_kw - reference.losses_kw) <= 1e-12 * max(1.0, reference.losses_kw)
