"""dercoord.from_opendss against OpenDSS itself and against power-grid-model.

The IEEE European LV test feeder (``examples/ieee_eu_lv_opendss``, the official
OpenDSS files) is imported with ``from_opendss(master, time_step)``; the case dict is solved
by power-grid-model's asymmetric power flow (``pgm_reference``, built from the dict alone) and
compared with OpenDSS's own solution of the original files (``opendss_reference``).

OpenDSS's "minute 566" (the feeder's usual on-peak snapshot, time 09:26) is the 566th point of
the 1-minute load shapes, i.e. ``time_step = 565`` (0-based): OpenDSS increments the time before
it solves and indexes its shapes 1-based.

The load-model caveat: OpenDSS's constant-PQ load (model 1) becomes a constant impedance
outside Vminpu .. Vmaxpu (0.95 .. 1.05 of the load's kV = 0.23 kV, i.e. above 1.0054 pu of the
0.416/sqrt(3) kV bus base, which most loads of this feeder are). dercoord's loads are constant
power, so the reference sets every load's Vminpu = 0.5, Vlowpu = 0.1, Vmaxpu = 1.5; at minute
566 this moves the voltages by up to 1.66e-3 pu (bus 562, phase a: 1.02082 -> 1.02248 pu).
"""
from __future__ import annotations

import math
import os
import re

import numpy as np
import pytest

import dercoord  # noqa: E402
from dercoord.errors import InputError  # noqa: E402
from opendss_reference import IEEE_EU_LV, solve_opendss  # noqa: E402
from pgm_reference import solve_pgm, vm_by_name  # noqa: E402

FEEDER_DIR = os.path.dirname(IEEE_EU_LV)
MINUTE_566 = 565  # 0-based load-shape index of OpenDSS's minute 566
OTHER_STEPS = [0, 119, 299, 419, 479, 599, 719, 899, 1079, 1199, 1319, 1439]
TOL_PU = 1e-6


def _max_dv(case: dict, vm_pu: np.ndarray, reference: dict) -> tuple[float, str]:
    got = vm_by_name(case, vm_pu)
    worst, where = 0.0, ""
    for bus, ref in reference.items():
        d = float(np.nanmax(np.abs(got[bus] - ref)))
        if d > worst:
            worst, where = d, bus
    return worst, where


def test_opendss_reference_reproduces_the_published_minute_566():
    """OpenDSS's default load limits (0.95/1.05), solved to 1e-10: the numbers quoted for the
    feeder at minute 566, to their 5 decimals (OpenDSS's default tolerance, 1e-4, leaves phase
    a at 1.0208145 and phase b at 0.992687: off in the fifth decimal)."""
    v = solve_opendss(MINUTE_566, wide_load_limits=False)
    lv = {bus: vm for bus, vm in v.items() if bus != "sourcebus"}
    names = list(lv)
    vm = np.array([lv[b] for b in names])
    assert names[int(np.argmin(vm[:, 0]))] == "562"
    assert vm[:, 0].min() == pytest.approx(1.02082, abs=5e-6)
    assert names[int(np.argmin(vm[:, 1]))] == "899"
    assert vm[:, 1].min() == pytest.approx(0.99268, abs=5e-6)
    assert vm[:, 2].max() == pytest.approx(1.06032, abs=5e-6)


def test_time_step_is_opendss_yearly_mode_step():
    """Setting the loads to multiplier x kW (how the importer reads time_step) is what
    OpenDSS's own yearly time stepping solves at that point (1e-9 pu)."""
    by_mult = solve_opendss(MINUTE_566, how="multipliers")
    by_mode = solve_opendss(MINUTE_566, how="yearly")
    assert max(np.nanmax(np.abs(by_mult[b] - by_mode[b])) for b in by_mult) < 1e-9


def test_opendss_load_limits_caveat_size():
    """With OpenDSS's default Vminpu/Vmaxpu its loads turn into impedances; the size of that
    effect at minute 566 (measured: 1.665e-3 pu at bus 562 phase a)."""
    wide = solve_opendss(MINUTE_566)
    default = solve_opendss(MINUTE_566, wide_load_limits=False)
    diff = {b: np.nanmax(np.abs(wide[b] - default[b])) for b in wide}
    bus = max(diff, key=diff.get)
    assert bus == "562"
    assert diff[bus] == pytest.approx(1.665e-3, abs=5e-6)


@pytest.mark.parametrize("method", ["newton_raphson", "iterative_current"])
def test_pgm_on_imported_case_matches_opendss_at_minute_566(method):
    case = dercoord.from_opendss(IEEE_EU_LV, time_step=MINUTE_566)
    reference = solve_opendss(MINUTE_566)
    vm, _ = solve_pgm(case, method=method)
    worst, bus = _max_dv(case, vm, reference)
    assert worst < TOL_PU, f"max |dV| {worst:.3e} pu at bus {bus}"
    # Every OpenDSS bus is a case node, with all three phases.
    assert set(reference) <= set(vm_by_name(case, vm))


def test_the_remaining_offset_is_opendss_antifloat_admittance():
    """The 3.5e-8 pu left between OpenDSS and PGM is OpenDSS's ppm_antifloat (1 ppm of the
    transformer's rating to ground on its windings); without it: 7.9e-11 pu measured."""
    case = dercoord.from_opendss(IEEE_EU_LV, time_step=MINUTE_566)
    vm, _ = solve_pgm(case)
    with_it = _max_dv(case, vm, solve_opendss(MINUTE_566))[0]
    without = _max_dv(case, vm, solve_opendss(
        MINUTE_566, edits=("edit Transformer.tr1 ppm_antifloat=0",)))[0]
    assert 2e-8 < with_it < 5e-8
    assert without < 1e-9


@pytest.mark.parametrize("step", OTHER_STEPS)
def test_pgm_on_imported_case_matches_opendss_over_the_day(step):
    case = dercoord.from_opendss(IEEE_EU_LV, time_step=step)
    reference = solve_opendss(step)
    vm, _ = solve_pgm(case)
    worst, bus = _max_dv(case, vm, reference)
    assert worst < TOL_PU, f"step {step}: max |dV| {worst:.3e} pu at bus {bus}"


def test_pgm_on_imported_case_angles_match_opendss():
    """Angles too (Dyn1: the LV side lags 30 deg), 1e-4 deg."""
    import opendss_reference as ref

    case = dercoord.from_opendss(IEEE_EU_LV, time_step=MINUTE_566)
    solve_opendss(MINUTE_566)
    angles = ref.bus_angles_deg()
    _, va = solve_pgm(case)
    got = {n["name"].lower(): va[i] for i, n in enumerate(case["nodes"])}
    worst = max(np.nanmax(np.abs((got[b] - a + 180) % 360 - 180)) for b, a in angles.items())
    assert worst < 1e-4


def test_load_shape_injections_are_the_single_steps():
    """The day as (points, nodes, 3) injections: each row is the imported single step's net
    injection (pgm_reference.phase_injections, the format's rule), to 1e-12 kW."""
    from dercoord.importers.opendss import load_shape_injections
    from pgm_reference import phase_injections

    p_kw, q_kvar = load_shape_injections(IEEE_EU_LV)
    assert p_kw.shape == q_kvar.shape == (1440, 908, 3)  # ideal source node + 907 buses
    for step in (0, MINUTE_566, 1439):
        p_ref, q_ref = phase_injections(dercoord.from_opendss(IEEE_EU_LV, time_step=step))
        assert np.abs(p_kw[step] - p_ref).max() < 1e-12
        assert np.abs(q_kvar[step] - q_ref).max() < 1e-12
    # The day's load energy, against the profile files summed directly (kWh, 1-minute points).
    total = sum(np.loadtxt(os.path.join(FEEDER_DIR, "Daily_1min_100profiles",
                                        f"load_profile_{int(m)}.txt")).sum()
                for m in re.findall(r"Yearly=Shape_(\d+)",
                                    open(os.path.join(FEEDER_DIR, "Loads.txt")).read()))
    assert -p_kw.sum() / 60 == pytest.approx(total / 60, rel=1e-12)


def test_own_loads_without_time_step():
    """time_step None: the loads' own kW (1 kW at PF 0.95 each)."""
    case = dercoord.from_opendss(IEEE_EU_LV)
    reference = solve_opendss(None)
    vm, _ = solve_pgm(case)
    assert _max_dv(case, vm, reference)[0] < TOL_PU
    p = [h["p_load_kw"] for h in case["households"]]
    q = [h["q_load_kvar"] for h in case["households"]]
    assert p == pytest.approx([1.0] * 55, abs=1e-12)
    assert q == pytest.approx([math.tan(math.acos(0.95))] * 55, abs=1e-9)


def test_case_records_against_the_files():
    """Each record against the text of the files (parsed here, not through OpenDSS)."""
    case = dercoord.from_opendss(IEEE_EU_LV, time_step=MINUTE_566)
    assert case["phase_model"] == "unbalanced"
    loads = re.findall(r"New Load\.(\S+) .*?Bus1=(\S+)\.(\d).*?Yearly=(\S+)",
                       open(os.path.join(FEEDER_DIR, "Loads.txt")).read())
    assert len(case["households"]) == len(loads) == 55
    node_name = {n["id"]: n["name"] for n in case["nodes"]}
    for h, (name, bus, node, shape) in zip(case["households"], loads):
        assert h["name"] == name.lower()
        assert node_name[h["node"]] == bus.lower()
        assert h["phase"] == "abc"[int(node) - 1]
        number = int(shape.split("_")[1])
        mult = np.loadtxt(os.path.join(FEEDER_DIR, "Daily_1min_100profiles",
                                       f"load_profile_{number}.txt"))[MINUTE_566]
        assert h["p_load_kw"] == pytest.approx(mult, rel=1e-12)
        assert h["q_load_kvar"] == pytest.approx(mult * math.tan(math.acos(0.95)), rel=1e-9)
    # Source: ISC3 = 3000 A, ISC1 = 5 A at 11 kV, X1/R1 = 4, X0/R0 = 3 (OpenDSS defaults).
    source_line = case["lines"][0]
    assert source_line["meta"]["source_impedance"] is True
    z1 = 11.0 ** 2 / (math.sqrt(3) * 11.0 * 3000 / 1e3)
    assert source_line["r_ohm"] == pytest.approx(z1 / math.sqrt(17), rel=1e-9)
    assert source_line["x_ohm"] == pytest.approx(4 * z1 / math.sqrt(17), rel=1e-9)
    assert case["slack"] == {"node": 0, "vm_pu": pytest.approx(1.05), "va_deg": 0.0,
                             "meta": case["slack"]["meta"]}
    # Lines: sequence data per km x length in m.
    codes = {m[0].lower(): [float(x) for x in m[1:]] for m in re.findall(
        r"New LineCode\.(\S+) nphases=3 R1=(\S+) X1=(\S+) R0=(\S+) X0=(\S+)",
        open(os.path.join(FEEDER_DIR, "LineCode.txt")).read())}
    lines = re.findall(r"New Line\.(\S+) Bus1=(\S+) Bus2=(\S+) phases=3 Linecode=(\S+) "
                       r"Length=(\S+) Units=m", open(os.path.join(FEEDER_DIR, "Lines.txt")).read())
    assert len(case["lines"]) == len(lines) + 1 == 906
    for record, (name, bus1, bus2, code, length) in zip(case["lines"][1:], lines):
        r1, x1, r0, x0 = (v * float(length) / 1e3 for v in codes[code.lower()])
        assert record["name"] == name.lower()
        assert (node_name[record["from_node"]], node_name[record["to_node"]]) == \
            (bus1.lower(), bus2.lower())
        assert [record["r_ohm"], record["x_ohm"], record["r0_ohm"], record["x0_ohm"]] == \
            pytest.approx([r1, x1, r0, x0], rel=1e-9)
        assert record["b_us"] == record["b0_us"] == 0.0
    # Transformer: Dyn, 800 kVA, 11/0.416 kV, XHL 4 %, %R 0.2 per winding (OpenDSS default).
    (trafo,) = case["transformers"]
    assert trafo["vector_group"] == "Dyn" and trafo["shift_deg"] == 30.0
    assert trafo["vk_percent"] == pytest.approx(math.hypot(4.0, 0.4), rel=1e-12)
    assert trafo["vkr_percent"] == pytest.approx(0.4, rel=1e-12)
    assert (trafo["sn_kva"], trafo["vn_hv_kv"], trafo["vn_lv_kv"]) == (800.0, 11.0, 0.416)


# --- what the format cannot express --------------------------------------------------------

_SMALL = """clear
New Circuit.small basekV=0.4 pu=1.0 ISC3=10000 ISC1=10000
New Line.L1 Bus1=SourceBus Bus2=B2 phases=3 R1=0.2 X1=0.08 R0=0.8 X0=0.3 C1=0 C0=0 Length=0.1 Units=km
{extra}
Set voltagebases=[0.4]
Calcvoltagebases
"""


def _small(tmp_path, extra: str) -> str:
    path = tmp_path / "Master.dss"
    path.write_text(_SMALL.format(extra=extra))
    return str(path)


def test_small_circuit_without_transformer(tmp_path):
    """A circuit without transformer, a three-phase and a single-phase load, vs OpenDSS."""
    import opendssdirect as dss

    master = _small(tmp_path, "New Load.A Phases=1 Bus1=B2.3 kV=0.23 kW=5 kvar=1 Vminpu=0.5 "
                              "Vmaxpu=1.5\nNew Load.T Phases=3 Bus1=B2 kV=0.4 kW=9 PF=0.9 "
                              "Vminpu=0.5 Vmaxpu=1.5")
    case = dercoord.from_opendss(master)
    assert [h["phase"] for h in case["households"]] == ["c", "abc"]
    dss.Text.Command("set tolerance=1e-10")
    dss.Text.Command("solve")
    import opendss_reference as ref

    reference = ref.bus_voltages_pu()
    vm, _ = solve_pgm(case)
    assert _max_dv(case, vm, reference)[0] < TOL_PU


def test_untransposed_matrix_line_against_opendss(tmp_path):
    """A line given by R/X matrices (not transposed) becomes r_abc_ohm / x_abc_ohm; PGM's
    asym_line on it against OpenDSS (1e-9 pu; measured 1.0e-11)."""
    import opendss_reference as ref
    import opendssdirect as dss

    master = _small(tmp_path, (
        "New Line.M Bus1=B2 Bus2=B3 phases=3 rmatrix=[0.3 |0.1 0.32 |0.09 0.11 0.31] "
        "xmatrix=[0.8 |0.3 0.82 |0.25 0.28 0.79] cmatrix=[0 |0 0 |0 0 0] Length=0.2 Units=km\n"
        "New Load.A Phases=1 Bus1=B3.2 kV=0.23 kW=8 kvar=2 Vminpu=0.5 Vmaxpu=1.5\n"
        "New Load.B Phases=1 Bus1=B3.1 kV=0.23 kW=3 kvar=1 Vminpu=0.5 Vmaxpu=1.5"))
    case = dercoord.from_opendss(master)
    line = case["lines"][2]
    assert "r0_ohm" not in line
    assert np.allclose(line["r_abc_ohm"], 0.2 * np.array([[0.3, 0.1, 0.09], [0.1, 0.32, 0.11],
                                                          [0.09, 0.11, 0.31]]), rtol=1e-12)
    assert line["r_ohm"] == pytest.approx(0.2 * ((0.3 + 0.32 + 0.31) - (0.1 + 0.09 + 0.11)) / 3)
    dss.Text.Command("set tolerance=1e-10")
    dss.Text.Command("solve")
    vm, _ = solve_pgm(case)
    assert _max_dv(case, vm, ref.bus_voltages_pu())[0] < 1e-9


@pytest.mark.parametrize("extra, words", [
    ("New Load.Z Phases=1 Bus1=B2.1 kV=0.23 kW=5 model=2", ["Z (model 2)", "model 1"]),
    ("New Load.D Phases=1 Bus1=B2.1.2 kV=0.4 kW=5 conn=delta", ["Load.d", "delta"]),
    ("New Load.D3 Phases=3 Bus1=B2 kV=0.4 kW=5 conn=delta", ["Load.d3", "delta"]),
    ("New Load.P2 Phases=2 Bus1=B2.1.2 kV=0.4 kW=5", ["Load.p2", "phases = 2"]),
    ("New Capacitor.C1 Bus1=B2 kvar=10 kV=0.4", ["capacitor.c1", "capacitor"]),
    ("New Transformer.R Phases=1 Buses=[B2.1 B3.1] kVs=[0.23 0.23] kVAs=[50 50] XHL=1\n"
     "New RegControl.RC transformer=R winding=2 vreg=120", ["regcontrol.rc", "regulators"]),
    ("New Generator.G Bus1=B2 kV=0.4 kW=5", ["generator.g", "generators"]),
    ("New Storage.S Bus1=B2 kV=0.4 kWrated=5 kWhrated=10", ["storage.s", "storage"]),
    ("New Reactor.R Bus1=B2 kvar=5 kV=0.4", ["reactor.r", "reactors"]),
    ("New Transformer.T Buses=[B2 B3] Conns=[Wye Delta] kVs=[0.4 0.4] kVAs=[100 100] XHL=4",
     ["Transformer.t", "Wye Delta"]),
    ("New Line.L2 Bus1=B2.1 Bus2=B3.1 phases=1 R1=0.2 X1=0.08 Length=0.1 Units=km",
     ["Line.l2", "phases = 1"]),
])
def test_refusals_name_the_element(tmp_path, extra, words):
    with pytest.raises(InputError) as info:
        dercoord.from_opendss(_small(tmp_path, extra))
    message = str(info.value)
    for word in words:
        assert word.lower() in message.lower(), message


def test_bad_time_step_and_missing_file(tmp_path):
    with pytest.raises(InputError, match="0-based indices 0..1439"):
        dercoord.from_opendss(IEEE_EU_LV, time_step=1440)
    with pytest.raises(InputError, match="integer >= 0"):
        dercoord.from_opendss(IEEE_EU_LV, time_step=-1)
    with pytest.raises(InputError, match="cannot open file"):
        dercoord.from_opendss(tmp_path / "nothing.dss")
    bad = tmp_path / "bad.dss"
    bad.write_text("clear\nNew Circuit.x\nNew Line.L1 Bus1=SourceBus Bus2=B2 Linecode=missing\n")
    with pytest.raises(InputError, match="bad.dss"):
        dercoord.from_opendss(bad)
