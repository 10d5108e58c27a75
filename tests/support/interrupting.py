"""The command line with a Ctrl-C at a well-defined point (a helper of test_interrupts.py).

``python -m tests.support.interrupting MODE CLI-ARGS...`` runs ``covert-nmpc CLI-ARGS...`` in a
process that sends SIGINT to itself at the point MODE names, never on a timer:

- ``slot3``: backend ``signal-at-slot3``, the random baseline that sends SIGINT while
  UAV 0 plans slot 3 and then plans on (Python raises at its next bytecode);
- ``swallow``: backend ``swallow-at-slot3``, which sends it at the same point, catches
  the KeyboardInterrupt itself (as a C library may) and returns its plan;
- ``ipopt``: the backend of CLI-ARGS (nmpc, hybrid) unchanged; when UAV 0 plans slot 3,
  an IPOPT iteration callback sends SIGINT at the first iteration of the solve. On
  exit the process prints ``solves after the interrupt: N`` on stderr;
- ``save``: the log's save sends SIGINT just before it writes (after the flight).

The exit code is the command line's.
"""

from __future__ import annotations

import os
import signal
import sys
from dataclasses import dataclass

from covert_nmpc.planners.base import SearchOutcome
from covert_nmpc.planners.random_planner import RandomOptions, RandomPlanner
from covert_nmpc.planners.registry import BUILTIN_BACKENDS
from covert_nmpc.planners.spec import BackendSpec

#: the slot and UAV at which the interrupt comes
SLOT, UAV = 3, 0


def _interrupt() -> None:
    os.kill(os.getpid(), signal.SIGINT)


class SignalAtSlot3(RandomPlanner):
    name = "signal-at-slot3"

    def search(self, instance, seed_controls=None) -> SearchOutcome:
        if instance.meta["slot"] == SLOT and self.context.uav == UAV:
            _interrupt()
        return super().search(instance, seed_controls)


class SwallowAtSlot3(RandomPlanner):
    name = "swallow-at-slot3"

    def search(self, instance, seed_controls=None) -> SearchOutcome:
        if instance.meta["slot"] == SLOT and self.context.uav == UAV:
            try:
                _interrupt()
                sum(range(1000))  # the handler runs here at the latest
            except KeyboardInterrupt:
                pass
        return super().search(instance, seed_controls)


SIGNAL_SPEC = BackendSpec("signal-at-slot3", RandomOptions, lambda c, o: SignalAtSlot3(c, o), "test: SIGINT at slot 3")
SWALLOW_SPEC = BackendSpec("swallow-at-slot3", RandomOptions, lambda c, o: SwallowAtSlot3(c, o), "test: SIGINT swallowed at slot 3")


@dataclass
class _IpoptState:
    slot: int = -1
    uav: int = -1
    sent: bool = False
    after: int = 0  #: NLP solves begun after the interrupt


def _arm_ipopt() -> _IpoptState:
    import casadi as ca

    from covert_nmpc.nmpc import solver
    from covert_nmpc.nmpc.backend import NmpcPlanner

    state = _IpoptState()
    keep: list[ca.Callback] = []  # CasADi holds callbacks by reference only

    class SignalOnce(ca.Callback):
        def __init__(self, sizes: dict[str, int]) -> None:
            ca.Callback.__init__(self)
            self.sizes = sizes
            self.construct("signal_once", {})

        def get_n_in(self):
            return ca.nlpsol_n_out()

        def get_n_out(self):
            return 1

        def get_name_in(self, i):
            return ca.nlpsol_out(i)

        def get_name_out(self, i):
            return "ret"

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(self.sizes[ca.nlpsol_out(i)], 1)

        def eval(self, arg):
            if not state.sent and (state.slot, state.uav) == (SLOT, UAV):
                state.sent = True
                _interrupt()
            return [0]

    original_options = solver.solver_options

    def solver_options(options, problem, wall_limit_s, warm=False):
        name, opts = original_options(options, problem, wall_limit_s, warm)
        nlp = problem.as_dict()
        nx, ng, n_p = (nlp[k].numel() for k in ("x", "g", "p"))
        keep.append(SignalOnce({"x": nx, "f": 1, "g": ng, "lam_x": nx, "lam_g": ng, "lam_p": n_p}))
        return name, {**opts, "iteration_callback": keep[-1]}

    original_search = NmpcPlanner.search

    def search(self, instance, seed_controls=None):
        state.slot, state.uav = instance.meta["slot"], self.context.uav
        return original_search(self, instance, seed_controls)

    original_solve = solver.BuiltSolver.solve

    def solve(self, *args, **kwargs):
        state.after += state.sent
        return original_solve(self, *args, **kwargs)

    solver.solver_options = solver_options
    NmpcPlanner.search = search
    solver.BuiltSolver.solve = solve
    return state


def _arm_save() -> None:
    from covert_nmpc.sim.log import SimLog

    original = SimLog.save

    def save(self, path):
        _interrupt()
        original(self, path)

    SimLog.save = save


def main(argv: list[str]) -> int:
    from covert_nmpc.cli import main as cli_main

    mode, args = argv[0], argv[1:]
    BUILTIN_BACKENDS["signal-at-slot3"] = "tests.support.interrupting:SIGNAL_SPEC"
    BUILTIN_BACKENDS["swallow-at-slot3"] = "tests.support.interrupting:SWALLOW_SPEC"
    state = _arm_ipopt() if mode == "ipopt" else None
    if mode == "save":
        _arm_save()
    code = cli_main(args)
    if state is not None:
        print(f"solves after the interrupt: {state.after}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
