"""The model description (docs/model.md) and the instance reference (docs/instances.md)
exist, every citation of them points at a section that exists, and their examples and
numbers are what the code computes."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from covert_nmpc.model import ModelParams, PlanningInstance, range_for_threshold
from covert_nmpc.model.params import linear_to_db
from covert_nmpc.planners import PlannerContext, make_planner

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
MODEL_MD = DOCS / "model.md"
INSTANCES_MD = DOCS / "instances.md"
# "docs/model.md section 6", "[model.md](model.md) section 8", "docs/model.md sections 1 and 9"
CITATION = re.compile(r"model\.md(?:\]\(model\.md\))? sections? (\d+)(?: and (\d+))?")


def _sources() -> list[Path]:
    """The project's own text files (docs/report/ is generated, left out)."""
    out = []
    for pattern in ("*.py", "*.toml", "*.md"):
        for path in ROOT.rglob(pattern):
            rel = path.relative_to(ROOT)
            if rel.parts[0].startswith(".") or rel.parts[:2] == ("docs", "report") or "venv" in rel.parts[0]:
                continue
            out.append(path)
    return out


def _model_sections() -> set[int]:
    return {int(m) for m in re.findall(r"^## (\d+)\. ", MODEL_MD.read_text(), flags=re.M)}


def test_model_md_has_the_numbered_sections() -> None:
    sections = _model_sections()
    assert set(range(1, 10)) <= sections, sorted(sections)
    assert sections == set(range(1, max(sections) + 1)), "sections must be numbered without gaps"


def test_every_citation_of_model_md_names_an_existing_section() -> None:
    sections = _model_sections()
    found = 0
    for path in _sources():
        for m in CITATION.finditer(path.read_text(errors="replace")):
            for group in m.groups():
                if group is not None:
                    found += 1
                    assert int(group) in sections, f"{path.relative_to(ROOT)} cites model.md section {group}"
    assert found >= 30  # the code, presets and docs cite it throughout


def test_model_md_internal_section_references_exist() -> None:
    sections = _model_sections()
    for m in re.finditer(r"\bsections? (\d+)(?: and (\d+))?", MODEL_MD.read_text()):
        for group in m.groups():
            if group is not None:
                assert int(group) in sections, f"model.md refers to its section {group}"


def test_no_citation_of_files_users_do_not_have() -> None:
    for path in _sources():
        text = path.read_text(errors="replace")
        for name in ("MODEL" + ".md", "INSTANCE" + ".md"):  # split, so that this file passes too
            assert name not in text, f"{path.relative_to(ROOT)} cites {name}"


@pytest.mark.parametrize("P0_db", [-50.0, -20.0])
def test_model_md_link_budget_table(P0_db: float) -> None:
    """The row of section 1's link-budget table for P0 is range_for_threshold's."""
    p = ModelParams(P0_db=P0_db)
    row = next(line for line in MODEL_MD.read_text().splitlines() if line.startswith(f"| {P0_db:g} dB ("))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == f"{linear_to_db(p.link_gain):.0f} dB"
    for n in (1, 2, 3):
        assert cells[1 + n] == f"{range_for_threshold(n, p):.1f} m"


def _json_blocks(text: str) -> list[dict]:
    return [json.loads(block) for block in re.findall(r"```json\n(.*?)\n```", text, flags=re.S)]


def test_instances_md_example_solves_as_documented() -> None:
    """The example instance of docs/instances.md loads, has every parameter, and
    tree-exact gives the documented answer (the first ``solve --json`` output)."""
    blocks = _json_blocks(INSTANCES_MD.read_text())
    example = next(b for b in blocks if "format" in b)
    outputs = [b for b in blocks if "status" in b]
    assert set(example["params"]) == set(ModelParams().to_dict()) - {"avg_window", "notice_range"}  # written when set only
    instance = PlanningInstance.from_dict(example)
    result = make_planner("tree-exact", PlannerContext(uav=instance.planner)).plan(instance)
    got = result.to_json_dict(instance.planner)
    documented = outputs[0]
    assert set(documented) == set(got)
    assert got["status"] == documented["status"] == "optimal"
    assert got["sequences"] == documented["sequences"]
    np.testing.assert_allclose(got["controls"], documented["controls"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got["first_control"], documented["first_control"], rtol=0, atol=1e-12)
    assert got["objective"] == pytest.approx(documented["objective"], rel=1e-9)
    assert (got["fallback"], got["total_violation"]) == (documented["fallback"], documented["total_violation"])
    assert set(got["stats"]) == set(documented["stats"])


def test_instances_md_outputs_have_every_key_and_consistent_first_controls() -> None:
    """Every documented ``solve --json`` output has the keys of PlanResult.to_json_dict,
    and its first_control is the planner's first command of its controls."""
    blocks = _json_blocks(INSTANCES_MD.read_text())
    example = next(b for b in blocks if "format" in b)
    outputs = [b for b in blocks if "status" in b]
    assert len(outputs) >= 2
    keys = {"status", "objective", "sequences", "controls", "first_control", "solve_time_s", "fallback", "total_violation", "given_up", "stats", "message"}
    grid = np.array([[30.0, mu, phi] for mu in (-1.0, 0.0, 1.0) for phi in (-0.5, 0.0, 0.5)])
    for out in outputs:
        assert set(out) == keys
        assert out["first_control"] == out["controls"][example["planner"]][0]
        if out["sequences"] is not None:
            np.testing.assert_array_equal(grid[np.array(out["sequences"])], out["controls"])
        assert out["fallback"] == (out["status"] in ("infeasible", "failed"))
        assert (out["total_violation"] > 0) == (out["status"] == "infeasible")
