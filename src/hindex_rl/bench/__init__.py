"""Benchmarking encoders: sweeps over encoders x tasks x seeds, and reports from run folders."""

from .report import build_report, collect_runs, success_table
from .sweep import SweepConfig, Trial, enumerate_trials, run_sweep, run_trial

__all__ = [
    "SweepConfig",
    "Trial",
    "build_report",
    "collect_runs",
    "enumerate_trials",
    "run_sweep",
    "run_trial",
    "success_table",
]
