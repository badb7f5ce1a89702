"""Benchmarking encoders: sweeps over encoders x tasks x seeds under named protocols of record,
reports from run folders, and the published numbers they are held against."""

from ..protocols import STATISTICS, Protocol, get_protocol, list_protocols, register_protocol
from .references import REFERENCE_SETS, against_published, load_references
from .report import build_report, collect_runs, success_table
from .sweep import SweepConfig, Trial, enumerate_trials, run_sweep, run_trial

__all__ = [
    "REFERENCE_SETS",
    "STATISTICS",
    "Protocol",
    "SweepConfig",
    "Trial",
    "against_published",
    "build_report",
    "collect_runs",
    "enumerate_trials",
    "get_protocol",
    "list_protocols",
    "load_references",
    "register_protocol",
    "run_sweep",
    "run_trial",
    "success_table",
]
