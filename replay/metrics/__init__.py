"""Exploration metrics: coverage over time, finish time, tracking losses."""

from replay.metrics.coverage import CHECKPOINTS_S, FINISHED_AT, coverage_abs, coverage_rel

__all__ = ["CHECKPOINTS_S", "FINISHED_AT", "coverage_abs", "coverage_rel"]
