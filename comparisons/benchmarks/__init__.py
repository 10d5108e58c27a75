"""Benchmarks of the backends, run as scripts (``python -m comparisons.benchmarks.<name>``);
no other module imports them."""
