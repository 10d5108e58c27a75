"""Scenario configuration: TOML files, typed dataclasses, built-in presets."""
