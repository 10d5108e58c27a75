"""Helpers shared by the tests (instance factories, figure checks, the interrupting CLI)."""
