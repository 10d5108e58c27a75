"""Damaged files: a truncated or garbled log.npz, metrics.json, shadow.npz or instance
file gives exit 2 and one line naming the file, and compare flies a damaged cell again
instead of reusing it."""

from __future__ import annotations

import json

import pytest

from comparisons.experiments.sweep import reported_cells
from covert_nmpc.cli import main
from covert_nmpc.errors import InputError
from covert_nmpc.sim.log import SimLog
from covert_nmpc.sim.metrics_record import RunMetrics

RUN = ["--backend", "random", "--slots", "3", "--no-plots", "--quiet"]


def _one_error_line(capsys, path) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"covert-nmpc: error: {path}: "), err
    return lines[0]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("damaged") / "run"
    assert main(["run", "paper-case2", *RUN, "--dump-instances", "--out", str(out)]) == 0
    return out


def _copy(run_dir, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    return copy


@pytest.mark.parametrize("size", [0, 100, 2000])
def test_a_truncated_log_is_refused_naming_the_file(run_dir, tmp_path, capsys, size):
    copy = _copy(run_dir, tmp_path)
    log = copy / "log.npz"
    log.write_bytes(log.read_bytes()[:size])
    assert main(["report", str(copy)]) == 2
    assert "damaged covert-log/1 file" in _one_error_line(capsys, log)
    with pytest.raises(InputError):
        SimLog.load(log)


def test_a_damaged_metrics_file_is_refused_naming_the_file(run_dir, tmp_path):
    metrics = _copy(run_dir, tmp_path) / "metrics.json"
    assert RunMetrics.load(run_dir / "metrics.json").slots == 3
    for text, words in (('{"scenario": "paper-ca', "damaged metrics file (not JSON"), ("[1, 2]", "a JSON list, not an object"),
                        ('{"scenario": "x"}', "missing key")):
        metrics.write_text(text)
        with pytest.raises(InputError) as err:
            RunMetrics.load(metrics)
        assert err.value.field == str(metrics) and words in err.value.message
    metrics.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(InputError, match="damaged metrics file"):
        RunMetrics.load(metrics)


def test_a_damaged_instance_file_is_refused_naming_the_file(run_dir, tmp_path, capsys):
    instance = sorted((run_dir / "instances").glob("*.json"))[0]
    assert main(["solve", str(instance), "--backend", "random", "--json"]) == 0
    capsys.readouterr()
    for content, words in ((instance.read_bytes()[:300], "damaged instance file (not valid JSON"),
                           (b"\x00\xff\xfe", "damaged instance file (not UTF-8 text"), (b"  \n", "the instance file is empty")):
        bad = tmp_path / "bad.json"
        bad.write_bytes(content)
        assert main(["solve", str(bad), "--backend", "random"]) == 2
        assert words in _one_error_line(capsys, bad)


def test_a_damaged_shadow_file_is_refused_naming_the_file(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["shadow", "paper-case2", "--fly", "random", "--shadow", "random", "--slots", "2", "--no-plots", "--quiet", "--out", str(out)]) == 0
    npz = out / "shadow.npz"
    npz.write_bytes(npz.read_bytes()[:700])
    assert main(["report", str(out)]) == 2
    assert "damaged covert-shadow/1 file" in _one_error_line(capsys, npz)


def test_compare_flies_a_damaged_cell_again_and_report_names_a_damaged_one(tmp_path, capsys):
    out = tmp_path / "cmp"
    args = ["compare", "--scenarios", "paper-case2", "--backends", "random", "--constraints", "robust", "--seeds", "2",
            "--slots", "3", "--no-scaling", "--workers", "1", "--quiet", "--out", str(out)]
    assert main(args) == 0
    cells = sorted((out / "runs").iterdir())
    damaged, intact = cells
    log = damaged / "log.npz"
    good_log = log.read_bytes()
    flown = SimLog.load(log).commands
    log.write_bytes(good_log[: len(good_log) // 2])
    untouched = (intact / "log.npz").stat().st_mtime_ns
    assert main(["report", str(out)]) == 2  # the report draws from the logs: the damaged one is named
    assert "damaged covert-log/1 file" in _one_error_line(capsys, log)
    assert main(args) == 0  # the damaged cell is flown again, the intact one reused
    again = SimLog.load(log)
    assert again.slots_done == 3 and (again.commands == flown).all()  # the same flight
    assert (intact / "log.npz").stat().st_mtime_ns == untouched
    (damaged / "metrics.json").write_text('{"scen')
    with pytest.raises(InputError) as err:
        reported_cells(out)
    assert err.value.field == str(damaged / "metrics.json")
    assert main(["report", str(out)]) == 2
    assert "damaged metrics file" in _one_error_line(capsys, damaged / "metrics.json")
    assert main(args) == 0 and json.loads((damaged / "metrics.json").read_text())["slots"] == 3
