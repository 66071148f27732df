"""The three-phase power flow through ``dercoord.power_flow`` and its pandapower-shaped frames,
against power-grid-model's asymmetric power flow of the same case dict (``pgm_reference``).

The case is the IEEE European LV feeder imported from its OpenDSS files (``from_opendss``, whose
agreement with OpenDSS itself is in test_opendss_import.py). Tolerances: voltages 1e-6 pu,
angles 1e-4 deg, currents 1e-4 A, branch powers 1e-4 kW, losses 1e-3 kW, VUF 1e-4 %.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

import dercoord  # noqa: E402
from dercoord import _core  # noqa: E402
from opendss_reference import IEEE_EU_LV  # noqa: E402
from dercoord.power_flow import PowerFlow3phResult  # noqa: E402
from pgm_reference import build_pgm, phase_injections  # noqa: E402

STEP = 565  # OpenDSS's minute 566


def _pgm(case: dict, p_kw=None, q_kvar=None):
    from power_grid_model import ComponentType, PowerGridModel

    data, line_ids, trafo_ids = build_pgm(case, p_kw, q_kvar)
    out = PowerGridModel(data, system_frequency=50.0).calculate_power_flow(
        symmetric=False, error_tolerance=1e-10, max_iterations=100)
    return out[ComponentType.node], out[ComponentType.line], out[ComponentType.transformer]


def _vuf_percent(node) -> np.ndarray:
    v = node["u"] * np.exp(1j * node["u_angle"])
    a = np.exp(2j * np.pi / 3)
    v1 = (v[:, 0] + a * v[:, 1] + a * a * v[:, 2]) / 3
    v2 = (v[:, 0] + a * a * v[:, 1] + a * v[:, 2]) / 3
    return 100 * np.abs(v2) / np.abs(v1)


@pytest.fixture(scope="module")
def feeder():
    return dercoord.from_opendss(IEEE_EU_LV, time_step=STEP)


def test_res_bus_3ph_against_pgm(feeder):
    result = dercoord.power_flow(feeder)
    assert isinstance(result, PowerFlow3phResult)
    assert result.converged
    node, _, _ = _pgm(feeder)
    bus = result.res_bus_3ph
    assert list(bus.columns) == ["vm_a_pu", "va_a_degree", "vm_b_pu", "va_b_degree", "vm_c_pu",
                                 "va_c_degree", "unbalance_percent"]
    assert list(bus.index) == [n["id"] for n in feeder["nodes"]]
    vm = bus[["vm_a_pu", "vm_b_pu", "vm_c_pu"]].to_numpy()
    va = bus[["va_a_degree", "va_b_degree", "va_c_degree"]].to_numpy()
    assert np.abs(vm - node["u_pu"]).max() < 1e-6
    dva = (va - np.degrees(node["u_angle"]) + 180) % 360 - 180
    assert np.abs(dva).max() < 1e-4
    assert ((va > -180) & (va <= 180)).all()  # pandapower's range, behind the Dyn1 shift too
    assert np.abs(bus["unbalance_percent"].to_numpy() - _vuf_percent(node)).max() < 1e-4


def test_res_line_and_trafo_3ph_against_pgm(feeder):
    result = dercoord.power_flow(feeder)
    _, line, trafo = _pgm(feeder)
    res = result.res_line_3ph
    for k, p in enumerate("abc"):
        assert np.abs(res[f"i_{p}_from_ka"].to_numpy() * 1e3 - line["i_from"][:, k]).max() < 1e-4
        assert np.abs(res[f"i_{p}_to_ka"].to_numpy() * 1e3 - line["i_to"][:, k]).max() < 1e-4
        assert np.abs(res[f"p_{p}_from_mw"].to_numpy() * 1e6 - line["p_from"][:, k]).max() < 0.1
        assert np.abs(res[f"q_{p}_to_mvar"].to_numpy() * 1e6 - line["q_to"][:, k]).max() < 0.1
        i_max = np.array([l["i_max_a"] for l in feeder["lines"]])
        expected = 100 * np.maximum(line["i_from"][:, k], line["i_to"][:, k]) / i_max
        assert np.abs(res[f"loading_{p}_percent"].to_numpy() - expected).max() < 1e-4
    assert np.allclose(res["loading_percent"], res[["loading_a_percent", "loading_b_percent",
                                                    "loading_c_percent"]].max(axis=1))
    tr = result.res_trafo_3ph
    rated_hv = 800.0 / (np.sqrt(3) * 11.0)
    for k, p in enumerate("abc"):
        assert abs(tr[f"i_{p}_lv_ka"].iloc[0] * 1e3 - trafo["i_to"][0, k]) < 1e-4
        assert abs(tr[f"i_{p}_hv_ka"].iloc[0] * 1e3 - trafo["i_from"][0, k]) < 1e-4
        rated_lv = 800.0 / (np.sqrt(3) * 0.416)
        expected = 100 * max(trafo["i_from"][0, k] / rated_hv, trafo["i_to"][0, k] / rated_lv)
        assert tr[f"loading_{p}_percent"].iloc[0] == pytest.approx(expected, abs=1e-4)
    losses_w = (line["p_from"] + line["p_to"]).sum() + (trafo["p_from"] + trafo["p_to"]).sum()
    assert result.losses_kw == pytest.approx(losses_w / 1e3, abs=1e-3)


def test_scheduled_injections_and_explicit_ones(feeder):
    """The engine's scheduled injections are the format's rule (pgm_reference's own reading)."""
    case = dercoord.Case.from_dict(feeder)
    p, q = case.handle.scheduled_injections_3ph()
    p_ref, q_ref = phase_injections(feeder)
    assert np.abs(np.asarray(p) - p_ref).max() < 1e-12
    assert np.abs(np.asarray(q) - q_ref).max() < 1e-12
    # Explicit injections: everything on phase a.
    p_a = np.zeros_like(p_ref)
    q_a = np.zeros_like(q_ref)
    p_a[:, 0], q_a[:, 0] = p_ref.sum(axis=1), q_ref.sum(axis=1)
    result = dercoord.power_flow(case, p_kw=p_a, q_kvar=q_a)
    node, _, _ = _pgm(feeder, p_a, q_a)
    assert np.abs(result.vm_pu - node["u_pu"]).max() < 1e-6


def test_violations_frame_against_pgm(feeder):
    case = dict(feeder, limits={"v_min_pu": 0.995, "v_max_pu": 1.06})
    result = dercoord.power_flow(case)
    node, _, _ = _pgm(feeder)
    non_slack = np.array([n["id"] != feeder["slack"]["node"] for n in feeder["nodes"]])
    expected = set()
    for i in np.flatnonzero(non_slack):
        for k, p in enumerate("abc"):
            if node["u_pu"][i, k] > 1.06:
                expected.add(("over_voltage", feeder["nodes"][i]["id"], p))
            if node["u_pu"][i, k] < 0.995:
                expected.add(("under_voltage", feeder["nodes"][i]["id"], p))
    frame = result.violations_frame
    voltage = frame[frame["element"] == "node"]
    assert expected and set(zip(voltage["kind"], voltage["id"], voltage["phase"])) == expected


def test_batch_against_pgm(feeder):
    steps = [119, STEP, 1199]
    cases = [dercoord.from_opendss(IEEE_EU_LV, time_step=s) for s in steps]
    p = np.stack([phase_injections(c)[0] for c in cases])
    q = np.stack([phase_injections(c)[1] for c in cases])
    batch = dercoord.power_flow_batch(feeder, p, q, index=steps)
    assert batch.n_not_converged == 0
    for row, c in enumerate(cases):
        node, line, _ = _pgm(c)
        assert np.abs(batch.vm_pu[row] - node["u_pu"]).max() < 1e-6
        frame = batch.bus_frame("vm_pu", "b")
        assert np.abs(frame.loc[steps[row]].to_numpy() - node["u_pu"][:, 1]).max() < 1e-6
        assert np.abs(batch.bus_frame("vuf_percent").loc[steps[row]].to_numpy()
                      - _vuf_percent(node)).max() < 1e-4
        i_max = np.array([l["i_max_a"] for l in feeder["lines"]])
        loading = 100 * np.maximum(line["i_from"], line["i_to"]).max(axis=1) / i_max
        assert np.abs(batch.line_frame().loc[steps[row]].to_numpy() - loading).max() < 1e-4
    assert batch.bus_frame().shape == (3, 3 * len(feeder["nodes"]))


def test_engine_against_opendss_at_minute_566(feeder):
    """dercoord's three-phase power flow against OpenDSS on the original files (constant-power
    loads: wide Vminpu/Vmaxpu), every bus and phase, 1e-6 pu."""
    from opendss_reference import solve_opendss

    result = dercoord.power_flow(feeder)
    reference = solve_opendss(STEP)
    bus = result.res_bus_3ph
    vm = dict(zip((n["name"].lower() for n in feeder["nodes"]),
                  bus[["vm_a_pu", "vm_b_pu", "vm_c_pu"]].to_numpy()))
    assert max(np.nanmax(np.abs(vm[b] - v)) for b, v in reference.items()) < 1e-6


def test_whole_day_batch_against_pgm(feeder):
    """The day's 1440 one-minute points in one batch (load_shape_injections); three of them
    against PGM."""
    from dercoord.importers.opendss import load_shape_injections

    p, q = load_shape_injections(IEEE_EU_LV)
    batch = dercoord.power_flow_batch(feeder, p, q)
    assert len(batch) == 1440 and batch.n_not_converged == 0
    for step in (0, STEP, 1439):
        node, _, _ = _pgm(feeder, p[step], q[step])
        assert np.abs(batch.vm_pu[step] - node["u_pu"]).max() < 1e-6


def test_phase_model_keyword_and_bad_shapes(feeder):
    case = dercoord.Case.from_dict(feeder)
    balanced = dercoord.power_flow(case, phase_model="balanced")
    assert hasattr(balanced, "res_bus")
    with pytest.raises(dercoord.InputError, match=r"expected \(%d, 3\)" % len(feeder["nodes"])):
        dercoord.power_flow(case, p_kw=np.zeros(len(feeder["nodes"])),
                            q_kvar=np.zeros(len(feeder["nodes"])))
    with pytest.raises(dercoord.InputError, match="phase_model must be"):
        dercoord.power_flow(case, phase_model="three")


OTHER_STEPS = [0, 119, 299, 419, 479, 599, 719, 899, 1079, 1199, 1319, 1439]


def test_engine_against_opendss_at_twelve_more_minutes():
    """The same at twelve other minutes of the day (0-based load-shape points), 1e-6 pu: the
    whole day's load shapes in one batch, each checked against OpenDSS solving its own files."""
    from dercoord.importers.opendss import load_shape_injections
    from opendss_reference import solve_opendss

    case = dercoord.from_opendss(IEEE_EU_LV)
    p, q = load_shape_injections(IEEE_EU_LV)
    batch = dercoord.power_flow_batch(case, p[OTHER_STEPS], q[OTHER_STEPS], index=OTHER_STEPS)
    assert batch.n_not_converged == 0
    names = [n["name"].lower() for n in case["nodes"]]
    worst = 0.0
    for row, step in enumerate(OTHER_STEPS):
        reference = solve_opendss(step)
        vm = dict(zip(names, batch.vm_pu[row]))
        worst = max(worst, max(np.nanmax(np.abs(vm[b] - v)) for b, v in reference.items()))
    assert worst < 1e-6


#: Three SimBench LV grids of different kinds, 100 % scenario snapshots with phases dealt.
SIMBENCH_3PH = ["1-LV-rural1--2-sw", "1-LV-semiurb4--2-sw", "1-LV-urban6--2-sw"]


@pytest.mark.parametrize("code", SIMBENCH_3PH)
@pytest.mark.parametrize("method", ["round_robin", "random"])
def test_phased_simbench_grids_against_pgm(simbench_grid, code, method):
    """SimBench grids (imported from pandapower) with every household's load, EV and PV
    single-phase on a dealt phase and heat pumps three-phase, a winter-evening operating point:
    ours (sweep and Newton) against PGM's asymmetric Newton, every node and phase, 1e-6 pu.

    The transformers' magnetising branch is set to zero on both sides: dercoord places it in the
    middle of the T, as pandapower does (its balanced engine equals pandapower to 1e-11 pu with
    it), and PGM's transformer model differs from that by ~3e-6 pu in the LV voltages on these
    grids; with it the check would compare two transformer models, not two power flows."""
    import coordination_cases

    case = coordination_cases.winter_evening(code)
    for t in case["transformers"]:
        t["pfe_kw"] = 0.0
        t["i0_percent"] = 0.0
    phased = dercoord.assign_phases(case, method=method, seed=3)
    node, _, _ = _pgm(phased)
    for engine in ("sweep", "newton"):
        result = dercoord.power_flow(phased, method=engine)
        assert result.converged
        assert np.abs(np.asarray(result.vm_pu) - node["u_pu"]).max() < 1e-6, engine
    # Not a balanced operating point in disguise: the phases differ.
    assert np.ptp(node["u_pu"][1:], axis=1).max() > 1e-3
