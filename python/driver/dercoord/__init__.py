"""dercoord: real-time coordination of EVs, heat pumps and PV in low-voltage grids.

The C++ core (``dercoord._core``) holds the network model, the backward-forward sweep power
flow and the coordination SOCP; this package adds data import, the time loop and reporting.
Units are explicit in every name: kW, kvar, kV, A, ohm, pu, degC.
"""
from dercoord._core import __version__
from dercoord.errors import Error, InputError, TopologyError
from dercoord.case import Case
from dercoord.importers.pandapower import from_pandapower
from dercoord.importers.opendss import from_opendss
from dercoord.phasing import assign_phases
from dercoord.power_flow import power_flow, power_flow_batch
from dercoord.step import PowerFlowStatus, SolveStatus, StepSession, run_step
from dercoord.forecast import ForecastModel
from dercoord.scenario import DevicePlan, ScenarioParameters
from dercoord.study import Study, StudyResult, ThreePhase, simulate, write
from dercoord.writeback import apply_setpoints

__all__ = [
    "__version__",
    "apply_setpoints",
    "assign_phases",
    "Case",
    "Error",
    "InputError",
    "TopologyError",
    "from_opendss",
    "from_pandapower",
    "power_flow",
    "power_flow_batch",
    "run_step",
    "PowerFlowStatus",
    "SolveStatus",
    "StepSession",
    "DevicePlan",
    "ForecastModel",
    "ScenarioParameters",
    "Study",
    "StudyResult",
    "ThreePhase",
    "simulate",
    "write",
]
