"""Planner backends behind one protocol, and the registry that names them."""

from covert_nmpc.planners.base import Planner, PlannerContext, PlanResult, PlanStatus, SearchOutcome, finish_plan
from covert_nmpc.planners.capabilities import BackendCapabilities
from covert_nmpc.planners.registry import backend_names, get_backend, make_planner
from covert_nmpc.planners.spec import BackendSpec

__all__ = [
    "BackendCapabilities", "BackendSpec", "PlanResult", "PlanStatus", "Planner", "PlannerContext", "SearchOutcome",
    "backend_names", "finish_plan", "get_backend", "make_planner",
]
