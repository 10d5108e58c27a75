"""Mutation fuzzing of scenario and instance files through the command line.

A valid input (a preset scenario, or an instance dumped from a run) is mutated at one
place: a wrong type, NaN, infinity, a negative or huge value, a missing key, a list of
the wrong length, an unknown key. The mutated file goes through ``covert-nmpc run``
(scenarios) or ``covert-nmpc solve`` (instances). A correct program either rejects it
(exit 2, one line naming the field, no traceback, nothing written) or accepts it
(exit 0, complete output); anything else is a crash. Used by the reliability report
and, with hypothesis choosing the mutations, by the tests.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

KINDS = ("wrong_type", "nan", "inf", "negative", "huge", "missing", "wrong_length", "unknown_key")


@dataclass(frozen=True)
class Mutation:
    path: tuple[Any, ...]
    kind: str

    def describe(self) -> str:
        return f"{self.kind} at {'.'.join(str(p) for p in self.path) or '<root>'}"


@dataclass(frozen=True)
class Outcome:
    mutation: Mutation
    exit_code: int | None
    stderr: str
    crashed: bool  #: traceback, unexpected exit code, or partial output
    names_field: bool  #: the one-line message names a key of the mutated path

    @property
    def rejected(self) -> bool:
        return self.exit_code == 2 and not self.crashed


def _paths(data: Any, prefix: tuple = ()) -> list[tuple]:
    out = []
    if isinstance(data, dict):
        for key, value in data.items():
            out.append(prefix + (key,))
            out += _paths(value, prefix + (key,))
    elif isinstance(data, list):
        for k, value in enumerate(data):
            out.append(prefix + (k,))
            out += _paths(value, prefix + (k,))
    return out


def _get(data: Any, path: tuple) -> Any:
    for p in path:
        data = data[p]
    return data


def mutate(data: Any, rng: np.random.Generator, kind: str | None = None) -> tuple[Any, Mutation]:
    """One random mutation of a copy of ``data`` (a JSON/TOML-like tree)."""
    data = copy.deepcopy(data)
    kind = kind or KINDS[int(rng.integers(len(KINDS)))]
    paths = _paths(data)
    if kind == "wrong_length":
        paths = [p for p in paths if isinstance(_get(data, p), list) and _get(data, p)]
    elif kind in ("missing", "unknown_key"):
        paths = [p for p in paths if isinstance(p[-1], str)]
    else:
        paths = [p for p in paths if isinstance(_get(data, p), (int, float, str, bool))]
    path = paths[int(rng.integers(len(paths)))]
    parent = _get(data, path[:-1])
    key = path[-1]
    value = parent[key]
    if kind == "wrong_type":
        parent[key] = "text" if not isinstance(value, str) else 12345
    elif kind == "nan":
        parent[key] = math.nan
    elif kind == "inf":
        parent[key] = math.inf if rng.random() < 0.5 else -math.inf
    elif kind == "negative":
        parent[key] = -abs(value) - 1 if isinstance(value, (int, float)) and not isinstance(value, bool) else -1
    elif kind == "huge":
        parent[key] = 10**12 if isinstance(value, int) and not isinstance(value, bool) else 1e300
    elif kind == "missing":
        del parent[key]
    elif kind == "wrong_length":
        if rng.random() < 0.5:
            value.pop()
        else:
            value.append(copy.deepcopy(value[-1]))
    elif kind == "unknown_key":
        parent[f"{key}_typo"] = 1
    return data, Mutation(path, kind)


def _call_cli(argv: list[str]) -> tuple[int | None, str, bool]:
    from covert_nmpc.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = exc.code if isinstance(exc.code, int) else 2
        except BaseException:
            return None, err.getvalue() + traceback.format_exc(), True
    text = err.getvalue()
    return code, text, "Traceback" in text


def _judge(mutation: Mutation, code: int | None, stderr: str, crashed: bool, wrote_partial: bool) -> Outcome:
    lines = [line for line in stderr.splitlines() if line.strip() and "it/s" not in line and "%|" not in line]
    keys = [str(p) for p in mutation.path if isinstance(p, str)]
    names = bool(lines) and any(k.lower() in lines[-1].lower() for k in keys) if code == 2 else True
    if code == 2 and len(lines) != 1:
        crashed = True
    if code not in (0, 2) or wrote_partial:
        crashed = True
    return Outcome(mutation, code, stderr, crashed, names)


def fuzz_scenario(base: dict, rng: np.random.Generator, workdir: Path, kind: str | None = None) -> Outcome:
    """Mutate a scenario (as a dict), run it for 2 slots with the random backend."""
    import tomli_w

    data, mutation = mutate(base, rng, kind)
    workdir.mkdir(parents=True, exist_ok=True)
    path = workdir / "scenario.toml"
    try:
        path.write_text(tomli_w.dumps(data))
    except (TypeError, ValueError):  # a mutation TOML cannot hold (for example a None)
        return Outcome(mutation, 2, "not representable in TOML", False, True)
    out = workdir / "run"
    code, stderr, crashed = _call_cli(
        ["run", str(path), "--backend", "random", "--slots", "2", "--out", str(out), "--quiet", "--no-plots", "--force"]
    )
    wrote_partial = code == 2 and out.exists() or code == 0 and not (out / "metrics.json").exists()
    if out.exists():
        import shutil

        shutil.rmtree(out)
    return _judge(mutation, code, stderr, crashed, wrote_partial)


def fuzz_instance(base: dict, rng: np.random.Generator, workdir: Path, kind: str | None = None) -> Outcome:
    """Mutate an instance (as a dict) and solve it with the random backend."""
    data, mutation = mutate(base, rng, kind)
    workdir.mkdir(parents=True, exist_ok=True)
    path = workdir / "instance.json"
    path.write_text(json.dumps(data))
    code, stderr, crashed = _call_cli(["solve", str(path), "--backend", "random", "--json"])
    return _judge(mutation, code, stderr, crashed, False)
