"""Diagnostics over a split: what a follower relies on (token-class ablations), which skills it has
(skill probes, success per phenomenon), and whether the speaker's words can guide a follower (cycle
consistency). `diagnose_split` runs them all into DIR/diagnostics.json; each section has its module."""
from .run import DIAGNOSE_VERSION, SECTIONS, diagnose_split, diagnostics_table, load_diagnostics

__all__ = ["SECTIONS", "DIAGNOSE_VERSION", "diagnose_split", "diagnostics_table", "load_diagnostics"]
