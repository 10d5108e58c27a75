"""The reliability report (docs/reliability.md), assembled from the measurements of
:mod:`comparisons.experiments.reliability`:

    python -m comparisons.reporting.reliability_report --out docs/reliability.md   # the full report
    python -m comparisons.reporting.reliability_report --quick --out /tmp/rel.md   # what the tests run
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from comparisons.experiments.reliability import (
    disagreement_rows,
    fault_rows,
    first_step_rows,
    fuzz_rows,
    reproducibility_rows,
    safety_rows,
    settings_for,
)
from comparisons.reporting.document import Document
from covert_nmpc.io_utils import atomic_write_text


def build_report(quick: bool) -> Document:
    cfg = settings_for(quick)
    workdir = Path(tempfile.mkdtemp(prefix="covert-reliability-"))
    try:
        doc = Document("Reliability")
        doc.para(
            f"Produced by `python -m comparisons.reporting.reliability_report{' --quick' if quick else ''}` "
            f"({cfg.seeds} seed(s), {cfg.slots} slots per run, {cfg.fuzz_cases} fuzz cases per kind). "
            "Every number below is measured by that script; the tests run it in its quick form."
        )
        doc.heading("Faults in flight (paper-case3, 3 UAVs, robust constraints)")
        doc.para(
            "Slots below C and below S_0 are judged on the true positions of the UAVs still flying. "
            "'Lost data' counts runs whose saved log did not load back complete and identical."
        )
        doc.table(
            ["fault", "backend", "runs", "slots below C", "min separation (m)", "slots below S0", "fallback UAV-slots", "lost data"],
            fault_rows(cfg, workdir),
        )
        doc.heading("The decentralised guarantee")
        doc.para(
            "Breaks at t_k+1 on the true positions, over paper-case1..3: total / with estimation error (some planner's own "
            "plan breaks the truth even if everyone follows it) / caused by disagreement alone (no planner's plan, followed "
            "by all, would have broken it). The last column is the share of first commands that differ from what another "
            "UAV planned for that UAV (by more than COMMAND_AGREEMENT_TOL = 0.1 % of a command bound, covert_nmpc.model.agreement)."
        )
        doc.table(["backend", "constraints", "runs", "SNR breaks", "separation breaks", "first commands differing (%)"], disagreement_rows(cfg, workdir))
        doc.para(
            "First-step safety ([planner] first_step_safe = true) makes each UAV's own first command keep (7) and (8) at "
            "t_k+1 whatever grid command each other UAV takes. Its cost, tree-exact with robust constraints:"
        )
        doc.table(
            ["scenario", "first-step safety", "runs", "disguise / UAV / node / slot (m)", "infeasible UAV-slots (%)", "slots below C or S0", "first commands differing (%)"],
            first_step_rows(cfg),
        )
        doc.heading("Bad input, fuzzed")
        doc.para(
            "Each case mutates one place of a valid file and passes it through what `covert-nmpc run` (scenario) or "
            "`covert-nmpc solve` (instance) does with it, at the library's boundary. Expected: rejected (an InputError of "
            "one line naming the field, nothing written; the command line prints that line and exits 2) or accepted "
            "(complete output when the mutation is still valid, e.g. a missing key with a default); crashed (any other "
            "exception, a failed run or plan, partial output) and 'rejected without naming the field' should be 0."
        )
        doc.table(["input", "mutation", "cases", "rejected", "accepted", "crashed", "rejected without naming the field"], fuzz_rows(cfg, workdir))
        doc.heading("Reproducibility")
        doc.para("SHA-256 of the log (everything but the wall-clock solve times), paper-case1, seed 7.")
        doc.table(["backend", "hash", "same in one process", "same in another process"], reproducibility_rows(cfg))
        doc.heading("Output safety")
        doc.table(["situation", "result"], safety_rows(workdir))
        return doc
    finally:
        shutil.rmtree(workdir, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", type=Path, default=Path("docs/reliability.md"))
    args = parser.parse_args(argv)
    doc = build_report(args.quick)
    atomic_write_text(args.out, doc.markdown())
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
