"""The registry's singletons survive pickling (a sweep sends results between processes)
and every registered spec is reachable by the global its pickle names."""

from __future__ import annotations

import pickle

from covert_nmpc.model.specs import Constraint
from covert_nmpc.model.specs.registry import CONSTRAINTS, OBJECTIVE_TERMS


def test_every_registered_spec_and_term_pickles_to_itself():
    for item in CONSTRAINTS + OBJECTIVE_TERMS:
        assert pickle.loads(pickle.dumps(item)) is item, item


def test_the_registry_looks_specs_up_by_name_as_the_enum_did():
    assert [spec.name for spec in Constraint] == [spec.name for spec in CONSTRAINTS]
    for spec in CONSTRAINTS:
        assert Constraint(spec.name) is spec and getattr(Constraint, spec.name.upper()) is spec
