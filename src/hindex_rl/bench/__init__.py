"""Benchmarking encoders: sweeps over encoders x tasks x seeds under named protocols of record,
reports from run folders, and the published numbers they are held against."""

from ..protocols import STATISTICS, Protocol, get_protocol, list_protocols, register_protocol
from .estimate import Estimate, Probe, estimate_trials
from .references import REFERENCE_SETS, against_published, load_references
from .report import build_report, success_table
from .runs import RunRecord, collect_runs
from .sweep import SweepConfig, Trial, enumerate_trials, run_sweep, run_trial

__all__ = [
    "REFERENCE_SETS",
    "STATISTICS",
    "Estimate",
    "Probe",
    "Protocol",
    "RunRecord",
    "SweepConfig",
    "Trial",
    "against_published",
    "build_report",
    "collect_runs",
    "enumerate_trials",
    "estimate_trials",
    "get_protocol",
    "list_protocols",
    "load_references",
    "register_protocol",
    "run_sweep",
    "run_trial",
    "success_table",
]
