"""Ctrl-C at every stage of a run: the run stops, exits 1 and keeps what was flown.

The SIGINTs of the subprocess tests are sent by the process to itself at a fixed point
(tests/support/interrupting.py), never on a timer.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from covert_nmpc.cli import main
from covert_nmpc.interrupts import holding_interrupts, surfacing_interrupts
from covert_nmpc.io_utils import StagedDirectory
from covert_nmpc.sim.log import SimLog

ROOT = Path(__file__).resolve().parents[1]
#: a hung subprocess fails the test instead of the suite; no assertion depends on time
HANG_GUARD_S = 600


def _interrupted_cli(tmp_path: Path, mode: str, *args: str) -> tuple[subprocess.CompletedProcess, Path]:
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    proc = subprocess.run(
        [sys.executable, "-m", "tests.support.interrupting", mode, *args, "--out", str(out)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=HANG_GUARD_S,
    )
    return proc, out


def _assert_kept(tmp_path: Path, out: Path, slots: int, complete: bool) -> SimLog:
    log = SimLog.load(out / "log.npz")
    assert log.slots_done == slots and log.complete is complete
    assert np.all(np.isfinite(log.commands[:slots])) and np.all(log.status[:slots] >= 0)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["slots"] == slots and metrics["complete"] is complete
    assert (out / "scenario.toml").exists()
    assert not (out / "plots").exists()  # nothing drawn after Ctrl-C
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary directory left
    return log


@pytest.mark.parametrize("mode", ["slot3", "swallow"])
def test_ctrl_c_in_a_backend_stops_the_flight_and_keeps_the_slots_flown(tmp_path, mode):
    # "swallow": the backend catches the KeyboardInterrupt itself, as a C library may
    backend = {"slot3": "signal-at-slot3", "swallow": "swallow-at-slot3"}[mode]
    proc, out = _interrupted_cli(tmp_path, mode, "run", "paper-case2", "--backend", backend, "--slots", "8")
    assert proc.returncode == 1, proc.stderr
    assert f"covert-nmpc: interrupted after 3 slots; partial log kept in {out}" in proc.stderr
    assert "Traceback" not in proc.stderr
    log = _assert_kept(tmp_path, out, slots=3, complete=False)
    assert log.meta["error"] == "KeyboardInterrupt: interrupted (Ctrl-C)"


@pytest.mark.parametrize("backend", ["nmpc", "hybrid"])
def test_ctrl_c_inside_an_ipopt_solve_stops_at_once(tmp_path, backend):
    # CasADi stops IPOPT on the interrupt but reports a failed solve; the NMPC used to
    # take it for a breakdown, try its retry and fly on to the end with exit 0
    proc, out = _interrupted_cli(tmp_path, "ipopt", "run", "paper-case2", "--backend", backend, "--slots", "8", "--no-plots")
    assert proc.returncode == 1, proc.stderr
    assert f"covert-nmpc: interrupted after 3 slots; partial log kept in {out}" in proc.stderr
    assert "solves after the interrupt: 0" in proc.stderr  # no further start, no retry
    _assert_kept(tmp_path, out, slots=3, complete=False)


def test_ctrl_c_in_a_shadowed_flight_keeps_the_slots_flown(tmp_path):
    from comparisons.experiments.shadow_data import ShadowData

    proc, out = _interrupted_cli(
        tmp_path, "slot3", "shadow", "paper-case2", "--fly", "signal-at-slot3", "--shadow", "tree-paper", "--slots", "8", "--no-plots"
    )
    assert proc.returncode == 1, proc.stderr
    assert f"covert-nmpc: interrupted after 3 slots; partial results kept in {out}" in proc.stderr
    assert ShadowData.load(out / "shadow.npz").slots_done == 3
    assert SimLog.load(out / "run" / "log.npz").slots_done == 3


def test_ctrl_c_while_saving_keeps_the_whole_log(tmp_path):
    proc, out = _interrupted_cli(tmp_path, "save", "run", "paper-case2", "--backend", "random", "--slots", "6")
    assert proc.returncode == 1, proc.stderr
    assert f"covert-nmpc: interrupted while saving, after all 6 slots; log kept in {out}" in proc.stderr
    assert f"'covert-nmpc report {out}' draws them" in proc.stderr
    _assert_kept(tmp_path, out, slots=6, complete=True)


def test_ctrl_c_while_drawing_the_figures_keeps_the_directory(tmp_path, monkeypatch, capsys):
    import comparisons.reporting.figures

    def interrupted(log, plots_dir):
        plots_dir.mkdir(parents=True)
        (plots_dir / "tracks.png").write_bytes(b"half a figure")
        raise KeyboardInterrupt

    monkeypatch.setattr(comparisons.reporting.figures, "save_run_figures", interrupted)
    out = tmp_path / "run"
    assert main(["run", "paper-case2", "--backend", "random", "--slots", "4", "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert f"interrupted while drawing the figures, after all 4 slots; log kept in {out}" in err
    _assert_kept(tmp_path, out, slots=4, complete=True)  # and the half-drawn plots/ removed


def test_shadow_interrupted_while_writing_its_report_keeps_the_directory(tmp_path):
    from comparisons.experiments.shadow import run_shadow
    from covert_nmpc.config.scenario import load_scenario

    def interrupted(data, out_dir, figures):
        raise KeyboardInterrupt

    out = tmp_path / "sh"
    with pytest.raises(KeyboardInterrupt):
        run_shadow(load_scenario("paper-case2").with_run(slots=3), "random", ["tree-paper"], out, outputs=interrupted)
    assert SimLog.load(out / "run" / "log.npz").slots_done == 3
    assert (out / "shadow.npz").exists()


def test_swapping_in_a_staged_directory_finishes_through_ctrl_c(tmp_path, monkeypatch):
    import covert_nmpc.io_utils as io_utils

    target = tmp_path / "d"
    target.mkdir()
    (target / "old").write_text("old")
    rmtree = io_utils.shutil.rmtree

    def interrupted_rmtree(path, *args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)  # held until the new directory is in place
        rmtree(path, *args, **kwargs)

    monkeypatch.setattr(io_utils.shutil, "rmtree", interrupted_rmtree)
    with pytest.raises(KeyboardInterrupt):
        with StagedDirectory(target) as staged:
            (staged.path / "new").write_text("new")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"] and (target / "new").read_text() == "new"


def test_a_kept_staged_directory_is_put_in_place_when_the_block_fails(tmp_path):
    with pytest.raises(RuntimeError):
        with StagedDirectory(tmp_path / "d") as staged:
            (staged.path / "log").write_text("flown")
            staged.keep()
            raise RuntimeError("figures broke")
    assert (tmp_path / "d" / "log").read_text() == "flown"
    with pytest.raises(RuntimeError):
        with StagedDirectory(tmp_path / "e") as staged:
            raise RuntimeError("before anything worth keeping")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]


def test_surfacing_raises_an_interrupt_the_block_swallowed():
    swallowed = []
    with pytest.raises(KeyboardInterrupt):
        with surfacing_interrupts():
            try:
                os.kill(os.getpid(), signal.SIGINT)
                sum(range(100))
            except KeyboardInterrupt:
                swallowed.append(True)
    assert swallowed == [True]
    with pytest.raises(KeyboardInterrupt) as info:  # turned into an error of its own
        with surfacing_interrupts():
            try:
                os.kill(os.getpid(), signal.SIGINT)
                sum(range(100))
            except KeyboardInterrupt:
                raise RuntimeError("nlpsol process failed") from None
    assert isinstance(info.value.__cause__, RuntimeError)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_holding_lets_the_block_finish():
    with holding_interrupts() as held:
        os.kill(os.getpid(), signal.SIGINT)
        finished = sum(range(100))
    assert held.received and finished == 4950
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


#: The line CasADi 3.8 wrote on stderr when Ctrl-C stopped IPOPT in a run (seen by hand)
CASADI_LINE = 'CasADi - 2026-12-21 18:30:52 WARNING("KeyboardInterruptException") [.../casadi/interfaces/ipopt/ipopt_nlp.cpp:132]\n'


def test_casadis_interrupt_warning_is_dropped_from_stderr(capsys):
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # a background job may start with SIGINT ignored
    try:
        with surfacing_interrupts():
            import sys

            sys.stderr.write("before\n")
            for piece in (CASADI_LINE[:4], CASADI_LINE[4:30], CASADI_LINE[30:]):  # written in pieces, as a logger may
                sys.stderr.write(piece)
            sys.stderr.write("CasADi - 2026-12-21 18:30:53 WARNING(\"other\") [x.cpp:1]\nCas")
            sys.stderr.write("cade\nafter")
    finally:
        signal.signal(signal.SIGINT, previous)
    assert capsys.readouterr().err == 'before\nCasADi - 2026-12-21 18:30:53 WARNING("other") [x.cpp:1]\nCascade\nafter'
