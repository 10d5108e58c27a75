"""Comparisons: figures from saved logs, benchmarks, shadow runs, sweeps and reports."""
