"""Experiments: they run planners and flights and save their results; they never draw
(reporting reads what they saved)."""
