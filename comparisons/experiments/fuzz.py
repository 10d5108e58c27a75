"""Mutation fuzzing of scenario and instance files at the library's boundary.

A valid input (a preset scenario, or an instance dumped from a run) is mutated at one
place: a wrong type, NaN, infinity, a negative or huge value, a missing key, a list of
the wrong length, an unknown key. The mutated file goes through what ``covert-nmpc
run`` does with a scenario file (:func:`~covert_nmpc.config.scenario.load_scenario`,
:func:`~covert_nmpc.runs.run_scenario`, which checks it before flying) or ``covert-nmpc
solve`` with an instance file (:meth:`~covert_nmpc.model.PlanningInstance.load`,
:func:`~covert_nmpc.solve.solve_instance`). A correct library either rejects it (an
:class:`~covert_nmpc.errors.InputError` of one line naming the field, nothing written:
the CLI prints that line and exits 2, tests/test_cli.py checks it) or accepts it
(complete output); anything else is a crash. Used by the reliability report and, with
hypothesis choosing the mutations, by the tests.
"""

from __future__ import annotations

import copy
import enum
import json
import math
import shutil
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from covert_nmpc.config.scenario import load_scenario
from covert_nmpc.errors import InputError
from covert_nmpc.model import PlanningInstance
from covert_nmpc.planners import PlanStatus
from covert_nmpc.runs import run_scenario
from covert_nmpc.solve import solve_instance

KINDS = ("wrong_type", "nan", "inf", "negative", "huge", "missing", "wrong_length", "unknown_key")


@dataclass(frozen=True)
class Mutation:
    path: tuple[Any, ...]
    kind: str

    def describe(self) -> str:
        return f"{self.kind} at {'.'.join(str(p) for p in self.path) or '<root>'}"


class Verdict(enum.Enum):
    """What became of a mutated input."""

    REJECTED = "rejected"  #: an InputError of one line, nothing written
    ACCEPTED = "accepted"  #: ran to the end, complete output
    CRASHED = "crashed"  #: any other exception, a failed run or plan, a message of several lines, or partial output


@dataclass(frozen=True)
class Outcome:
    mutation: Mutation
    verdict: Verdict
    message: str  #: the InputError's message, or what crashed (with its traceback)
    names_field: bool  #: a rejection's message names a key of the mutated path (True otherwise)

    @property
    def rejected(self) -> bool:
        return self.verdict is Verdict.REJECTED

    @property
    def accepted(self) -> bool:
        return self.verdict is Verdict.ACCEPTED

    @property
    def crashed(self) -> bool:
        return self.verdict is Verdict.CRASHED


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


def _rejection(mutation: Mutation, err: InputError, wrote: bool) -> Outcome:
    """The outcome of an InputError: a rejection if its message is one line and nothing
    was written (the CLI prints it as its one line and exits 2), else a crash."""
    message = str(err)
    keys = [str(p) for p in mutation.path if isinstance(p, str)]
    names = any(k.lower() in message.lower() for k in keys)
    verdict = Verdict.REJECTED if "\n" not in message.strip() and not wrote else Verdict.CRASHED
    return Outcome(mutation, verdict, message, names)


def _crash(mutation: Mutation, what: str) -> Outcome:
    return Outcome(mutation, Verdict.CRASHED, what, True)


def fuzz_scenario(base: dict, rng: np.random.Generator, workdir: Path, kind: str | None = None) -> Outcome:
    """Mutate a scenario (as a dict), write it as a file and fly it as ``covert-nmpc run
    FILE --backend random --slots 2 --no-plots --force`` does: load, check, fly, write."""
    import tomli_w

    data, mutation = mutate(base, rng, kind)
    workdir.mkdir(parents=True, exist_ok=True)
    path = workdir / "scenario.toml"
    try:
        path.write_text(tomli_w.dumps(data))
    except (TypeError, ValueError):  # a mutation TOML cannot hold (for example a None)
        return Outcome(mutation, Verdict.REJECTED, "not representable in TOML", True)
    out = workdir / "run"
    try:
        try:
            scenario = load_scenario(str(path)).with_backend("random").with_run(slots=2)
            run = run_scenario(scenario, out, force=True)
        except InputError as err:
            return _rejection(mutation, err, wrote=out.exists())
        except Exception:
            return _crash(mutation, traceback.format_exc())
        if run.error is not None:  # the CLI exits 1
            return _crash(mutation, str(run.log.meta.get("error")))
        if not (out / "metrics.json").exists():
            return _crash(mutation, "accepted without a complete run directory")
        return Outcome(mutation, Verdict.ACCEPTED, "", True)
    finally:
        shutil.rmtree(out, ignore_errors=True)


def fuzz_instance(base: dict, rng: np.random.Generator, workdir: Path, kind: str | None = None) -> Outcome:
    """Mutate an instance (as a dict), write it as a file and solve it as ``covert-nmpc
    solve FILE --backend random --json`` does: load, plan, the JSON answer."""
    data, mutation = mutate(base, rng, kind)
    workdir.mkdir(parents=True, exist_ok=True)
    path = workdir / "instance.json"
    path.write_text(json.dumps(data))
    try:
        solved = solve_instance(PlanningInstance.load(path), "random")
        json.dumps(solved.to_json_dict())
    except InputError as err:
        return _rejection(mutation, err, wrote=False)
    except Exception:
        return _crash(mutation, traceback.format_exc())
    if solved.result.status is PlanStatus.FAILED:  # the CLI exits 1
        return _crash(mutation, f"plan failed: {solved.result.message}")
    return Outcome(mutation, Verdict.ACCEPTED, "", True)
