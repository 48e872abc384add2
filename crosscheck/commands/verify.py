"""``flexlink verify``: check a candidate reference bundle against the reviewed reference.

A candidate may leave quantities out: they are reported ``not provided`` and compare
nothing. ``--require STAGE...`` makes stages (or single quantities) mandatory. Under the
table come a summary (provided / agreeing / not provided), the verdict and the diagnoses of
:mod:`reference_bundle.diagnose`.

Exit status: 0 every provided quantity agrees and every required stage is present; 1 a
provided quantity disagrees or a required stage is missing (the first disagreeing stage is
named); 2 the candidate (or reference) is malformed (one line naming the field and what is
wrong, printed by the CLI from the :class:`~native_model.errors.InputError`).
"""

from __future__ import annotations

from crosscheck.outputs import print_json
from native_model.errors import InputError
from reference_bundle.compare import (
    align,
    compare,
    first_failing_stage,
    missing_required,
    summary_counts,
)
from reference_bundle.diagnose import diagnoses
from reference_bundle.files import DEFAULT_REFERENCE, load_bundle
from reference_bundle.spec import STAGES


def add_parser(sub) -> None:
    """Register ``verify``."""
    p = sub.add_parser("verify", help="compare a candidate reference bundle with the reference")
    p.add_argument("candidate", metavar="CANDIDATE", help="the candidate bundle's JSON file")
    p.add_argument("--reference", metavar="FILE", default=str(DEFAULT_REFERENCE),
                   help="reference bundle (default: the reviewed paper example shipped with flexlink)")
    p.add_argument("--require", metavar="STAGE", nargs="+", default=[],
                   help=f"stages (or quantities) the candidate must provide; stages: "
                        f"{', '.join(STAGES[1:])}")
    p.add_argument("--json", action="store_true", help="print the checks as JSON")
    p.set_defaults(func=run)


def verify_report(candidate, reference, require=()) -> dict:
    """The checks of `candidate` against `reference` as a JSON-ready document."""
    ref = load_bundle(reference)
    for r in require:
        if r not in STAGES and r not in ref.arrays:
            raise InputError(f"--require: {r!r} is neither a stage ({', '.join(STAGES[1:])}) "
                             f"nor a quantity of the reference")
    cand = load_bundle(candidate)
    aligned = align(ref, cand)
    checks = compare(ref, cand, aligned)
    first = first_failing_stage(checks)
    missing = missing_required(checks, require)
    return {"reference": str(reference), "candidate": str(candidate),
            "agree": first is None and not missing, "first_failing_stage": first,
            "required": list(require), "required_missing": missing,
            "counts": summary_counts(checks), "diagnoses": diagnoses(ref, aligned, checks),
            "checks": [{"stage": c.stage, "quantity": c.quantity, "status": c.status,
                        "max_rel_error": c.error if c.provided else None,
                        "tolerance": c.tolerance, "ok": c.ok, "detail": c.detail}
                       for c in checks]}


def format_table(report: dict) -> str:
    """The human-readable table, then the summary, the verdict and the diagnoses."""
    rows = [f"{'stage':<14} {'quantity':<42} {'max rel err':>11} {'tolerance':>9}  status"]
    for c in report["checks"]:
        err = "-" if c["max_rel_error"] is None else f"{c['max_rel_error']:.2e}"
        line = f"{c['stage']:<14} {c['quantity']:<42} {err:>11} {c['tolerance']:>9.0e}  {c['status']}"
        rows.append(line + (f"  ({c['detail']})" if c["detail"] else ""))
    n = report["counts"]
    rows.append(f"summary: {n['provided']} provided, {n['agreeing']} agree, "
                f"{n['not_provided']} not provided")
    first = report["first_failing_stage"]
    if first is not None:
        bad = [c["quantity"] for c in report["checks"] if c["stage"] == first and c["status"] == "FAIL"]
        rows.append(f"first disagreeing stage: {first} ({', '.join(bad)})")
    if report["required_missing"]:
        rows.append(f"required but not provided: {', '.join(report['required_missing'])}")
    if report["agree"]:
        rows.append("all provided quantities agree")
    rows.extend(f"diagnosis: {d}" for d in report["diagnoses"])
    return "\n".join(rows)


def run(args) -> int:
    """Print the table (or JSON) and return 0 when all agree, 1 otherwise."""
    report = verify_report(args.candidate, args.reference, args.require)
    if args.json:
        print_json(report)
    else:
        print(format_table(report))
    return 0 if report["agree"] else 1
