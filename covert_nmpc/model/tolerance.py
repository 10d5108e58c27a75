"""The shared model's one feasibility tolerance (docs/model.md section 5)."""

#: A constraint holds when its margin is >= -FEASIBILITY_TOL (metres, dB, radians).
FEASIBILITY_TOL = 1e-9
