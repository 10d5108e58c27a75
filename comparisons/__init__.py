"""Comparisons of the backends, in subpackages by role (docs/comparisons.md, "Where the code is"):

- :mod:`comparisons.experiments`: run things and save results (the sweep of closed-loop
  runs, the scaling study, shadow runs, the reliability study, input fuzzing, generated
  planning instances);
- :mod:`comparisons.reporting`: read saved results and draw and tabulate them (the
  compare report, figures, tables, claims, the animation, the shadow, scaling and
  reliability reports);
- :mod:`comparisons.benchmarks`: ``python -m`` scripts timing the backends.
"""
