"""One closed-loop run written to a run directory (the ``run`` subcommand's work).

A run directory holds ``log.npz`` (docs/log_format.md), ``metrics.json``,
``scenario.toml`` (the exact scenario flown) and ``plots/``. It is assembled under a
temporary name beside the target and renamed into place at the end, so a reader never
sees half a directory. An interrupted or crashed run still leaves a complete, readable
directory whose log and metrics say ``partial``; an existing directory is replaced only
with ``force``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from covert_nmpc.config.scenario import Scenario, scenario_to_toml
from covert_nmpc.errors import InputError
from covert_nmpc.feasibility import check_scenario
from covert_nmpc.io_utils import atomic_write_text, staged_directory
from covert_nmpc.sim.log import SimLog
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.simulator import Simulation, SlotRecord


@dataclass(frozen=True)
class RunOutcome:
    out_dir: Path
    log: SimLog
    metrics: dict
    error: BaseException | None = None

    @property
    def complete(self) -> bool:
        return self.log.complete


def default_run_dir(scenario: Scenario, root: Path = Path("runs")) -> Path:
    p = scenario.planner
    return root / f"{scenario.run.name}-{p.backend}-{p.constraints.value}-seed{scenario.run.seed}"


def prepare_out_dir(out_dir: Path, force: bool) -> None:
    """Refuse to overwrite an existing run directory unless ``force``."""
    if out_dir.exists() and not force:
        raise InputError("--out", f"{out_dir} exists; pass --force to replace it")
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("--out", f"{out_dir} exists and is not a directory")


def run_scenario(
    scenario: Scenario,
    out_dir: Path,
    *,
    force: bool = False,
    plots: bool = True,
    dump_instances: bool = False,
    on_slot: Callable[[SlotRecord], None] | None = None,
) -> RunOutcome:
    """Check, fly and write one run. Raises InputError before flying for bad input."""
    out_dir = Path(out_dir)
    prepare_out_dir(out_dir, force)
    check_scenario(scenario).raise_if_refused(scenario.run.name)
    with staged_directory(out_dir) as tmp:
        sim = Simulation(scenario, dump_dir=tmp / "instances" if dump_instances else None)
        error: BaseException | None = None
        try:
            log = sim.run(on_slot=on_slot)
        except (Exception, KeyboardInterrupt) as err:  # keep what was flown
            error = err
            log = sim.log
            log.meta["partial"] = True
            log.meta["error"] = f"{type(err).__name__}: {err}"
        log.save(tmp / "log.npz")
        metrics = compute_metrics(log)
        atomic_write_text(tmp / "metrics.json", json.dumps(metrics, indent=1))
        atomic_write_text(tmp / "scenario.toml", scenario_to_toml(scenario))
        if plots and log.slots_done > 0:
            from comparisons.figures import save_run_figures

            save_run_figures(log, tmp / "plots")
    return RunOutcome(out_dir, log, metrics, error)


