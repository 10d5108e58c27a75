"""One closed-loop run written to a run directory (the ``run`` subcommand's work).

A run directory holds ``log.npz`` (docs/log_format.md), ``metrics.json``,
``scenario.toml`` (the exact scenario flown) and ``plots/``, drawn by the figure writer
the caller passes (the CLI passes
:func:`comparisons.reporting.figures.save_run_figures`; the core draws nothing and
imports no plotting library). It is assembled under a
temporary name beside the target and renamed into place at the end, so a reader never
sees half a directory. An existing directory is replaced only with ``force``.

Nothing flown is lost: a crashed or interrupted (Ctrl-C) flight still leaves a
readable directory whose log and metrics say ``partial``. Once the flight is over the
log, the metrics and the scenario are written with Ctrl-C held until they are whole;
an interrupt after that (while drawing the figures) still puts the directory in place,
without ``plots/`` (``covert-nmpc report`` draws them again).
"""

from __future__ import annotations

import enum
import hashlib
import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from covert_nmpc.config.scenario import Scenario, scenario_to_toml
from covert_nmpc.errors import InputError
from covert_nmpc.feasibility import check_scenario
from covert_nmpc.interrupts import holding_interrupts
from covert_nmpc.io_utils import StagedDirectory, atomic_write_text
from covert_nmpc.sim.log import SimLog
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.metrics_record import RunMetrics
from covert_nmpc.sim.simulator import Simulation, SlotRecord


class RunStage(enum.Enum):
    """Where a run stopped early."""

    FLIGHT = "flight"  #: while flying (the log is partial)
    SAVING = "saving"  #: while writing the log and metrics or putting the directory in place
    FIGURES = "figures"  #: while drawing the figures (the directory has no plots/)


@dataclass(frozen=True)
class RunOutcome:
    out_dir: Path
    log: SimLog
    metrics: RunMetrics
    error: BaseException | None = None
    stage: RunStage | None = None  #: where ``error`` happened
    plots: bool = False  #: the figures were drawn

    @property
    def complete(self) -> bool:
        return self.log.complete

    @property
    def interrupted(self) -> bool:
        return isinstance(self.error, KeyboardInterrupt)


#: Draws the figures of a run from its log into a directory (``plots/``), all or none:
#: :func:`comparisons.reporting.figures.save_run_figures`.
FigureWriter = Callable[[SimLog, Path], object]

#: hex digits of the scenario's hash in a default run directory's name
RUN_HASH_DIGITS = 8


def default_run_dir(scenario: Scenario, source: str | None = None, root: Path = Path("runs")) -> Path:
    """``root/<source>-<backend>-<constraints>-seed<seed>-<hash>``.

    ``source``: the scenario file's stem or the preset's name (default the scenario's
    ``[scenario] name``); ``hash``: the first 8 hex digits of the SHA-256 of the
    resolved scenario (the ``scenario.toml`` the run directory will hold), so two
    different scenarios never share a default directory and the same scenario flown
    again finds its own."""
    p = scenario.planner
    digest = hashlib.sha256(scenario_to_toml(scenario).encode("utf-8")).hexdigest()[:RUN_HASH_DIGITS]
    return root / f"{source or scenario.run.name}-{p.backend}-{p.constraints.value}-seed{scenario.run.seed}-{digest}"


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
    figures: FigureWriter | None = None,
    dump_instances: bool = False,
    on_slot: Callable[[SlotRecord], None] | None = None,
    on_start: Callable[[], None] | None = None,
    predict_horizon: int | None = None,
) -> RunOutcome:
    """Check, fly and write one run. Raises InputError before flying for bad input;
    ``on_start`` is called once the checks have passed, just before the first slot.

    ``figures`` draws ``plots/`` once the log is saved (None: no figures). A backend
    error or Ctrl-C during the flight, and Ctrl-C afterwards, end in an outcome with
    ``error`` and ``stage`` and the directory in place; after Ctrl-C no figures are
    drawn. ``predict_horizon``: the UAVs predict that far (at least the flown horizon)
    for ``on_slot`` (shadow lanes that plan further than the flown backend)."""
    out_dir = Path(out_dir)
    prepare_out_dir(out_dir, force)
    check_scenario(scenario).raise_if_refused(scenario.run.name)
    if on_start is not None:
        on_start()
    staged = StagedDirectory(out_dir)
    error: BaseException | None = None
    stage: RunStage | None = None
    drawn = False
    try:
        with staged:
            sim = Simulation(scenario, dump_dir=staged.path / "instances" if dump_instances else None, predict_horizon=predict_horizon)
            log = sim.new_log()
            error = _fly(sim, log, on_slot)
            stage = RunStage.FLIGHT if error is not None else None
            with holding_interrupts() as held:  # the log, metrics and scenario are written whole
                log.save(staged.path / "log.npz")
                metrics = compute_metrics(log)
                atomic_write_text(staged.path / "metrics.json", json.dumps(metrics.to_dict(), indent=1))
                atomic_write_text(staged.path / "scenario.toml", scenario_to_toml(scenario))
                staged.keep()
            if held.received and error is None:
                error, stage = KeyboardInterrupt(), RunStage.SAVING
            if figures is not None and log.slots_done > 0 and not (held.received or isinstance(error, KeyboardInterrupt)):
                try:
                    _draw_figures(figures, log, staged.path / "plots")
                    drawn = True
                except KeyboardInterrupt as err:
                    error, stage = err, RunStage.FIGURES
    except KeyboardInterrupt as err:  # while the directory was put in place: it is
        if not staged.committed:
            raise
        if error is None:
            error, stage = err, RunStage.SAVING
    return RunOutcome(out_dir, log, metrics, error, stage, drawn)


def _fly(sim: Simulation, log: SimLog, on_slot: Callable[[SlotRecord], None] | None) -> BaseException | None:
    """Fly into ``log``; a backend error or Ctrl-C ends the flight, the log says so."""
    try:
        sim.run(on_slot=on_slot, log=log)
    except (Exception, KeyboardInterrupt) as err:  # keep what was flown
        log.meta["partial"] = True
        detail = str(err) or ("interrupted (Ctrl-C)" if isinstance(err, KeyboardInterrupt) else "")
        log.meta["error"] = f"{type(err).__name__}: {detail}"
        return err
    return None


def _draw_figures(figures: FigureWriter, log: SimLog, plots_dir: Path) -> None:
    """The run's figures, all of them or none (an interrupted drawing leaves no plots/)."""
    try:
        figures(log, plots_dir)
    except BaseException:
        shutil.rmtree(plots_dir, ignore_errors=True)
        raise
