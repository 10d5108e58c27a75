"""Decentralised closed-loop simulation: estimation, the loop, the log, metrics."""
