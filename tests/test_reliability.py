"""The reliability report in its quick form: every fault, fuzz, reproducibility and
safety check runs and comes out as the docs say it should."""

from __future__ import annotations

from comparisons.reporting.reliability_report import main


def _table(text: str, heading: str) -> list[list[str]]:
    section = text.split(f"## {heading}", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and not line.startswith("|---")]
    return [[c.strip() for c in r.strip("|").split("|")] for r in rows[1:]]


def test_quick_reliability_report(tmp_path):
    out = tmp_path / "rel.md"
    assert main(["--quick", "--out", str(out)]) == 0
    text = out.read_text()
    faults = _table(text, "Faults in flight")
    assert len(faults) >= 6
    for row in faults:
        assert row[3] == "0", row  # slots below C, robust tree search
        assert row[5] == "0", row  # slots below S0
        assert row[7] == "0", row  # lost data
    fuzz = _table(text, "Bad input, fuzzed")
    assert len(fuzz) == 16
    assert all(row[5] == "0" and row[6] == "0" for row in fuzz), fuzz
    repro = _table(text, "Reproducibility")
    assert all(row[2] == "yes" and row[3] == "yes" for row in repro), repro
    safety = _table(text, "Output safety")
    assert "log marked partial with 5 slots" in safety[0][1]
    assert safety[1][1] == "0"
    assert "exit 2, one-line message, existing log untouched" == safety[2][1]
