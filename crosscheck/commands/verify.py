"""``flexlink verify``: check a candidate reference bundle against the reviewed reference.

Exit status: 0 every quantity agrees; 1 a required quantity disagrees (the first
disagreeing stage is named); 2 the candidate (or reference) is malformed (one line naming the
field and what is wrong, printed by the CLI from the :class:`~native_model.errors.InputError`).
"""

from __future__ import annotations

from reference_bundle.compare import compare, conditioning_note, first_failing_stage
from reference_bundle.files import DEFAULT_REFERENCE, load_bundle

from crosscheck.commands._common import print_json


def add_parser(sub) -> None:
    """Register ``verify``."""
    p = sub.add_parser("verify", help="compare a candidate reference bundle with the reference")
    p.add_argument("candidate", metavar="CANDIDATE", help="the candidate bundle's JSON file")
    p.add_argument("--reference", metavar="FILE", default=str(DEFAULT_REFERENCE),
                   help="reference bundle (default: the reviewed paper example shipped with flexlink)")
    p.add_argument("--json", action="store_true", help="print the checks as JSON")
    p.set_defaults(func=run)


def verify_report(candidate, reference) -> dict:
    """The checks of `candidate` against `reference` as a JSON-ready document."""
    ref = load_bundle(reference)
    cand = load_bundle(candidate)
    checks = compare(ref, cand)
    first = first_failing_stage(checks)
    return {"reference": str(reference), "candidate": str(candidate), "agree": first is None,
            "first_failing_stage": first, "note": conditioning_note(checks),
            "checks": [{"stage": c.stage, "quantity": c.quantity, "max_rel_error": c.error,
                        "tolerance": c.tolerance, "ok": c.ok, "detail": c.detail} for c in checks]}


def format_table(report: dict) -> str:
    """The human-readable table: quantity, max relative error, tolerance, status."""
    rows = [f"{'stage':<14} {'quantity':<42} {'max rel err':>11} {'tolerance':>9}  status"]
    for c in report["checks"]:
        status = "ok" if c["ok"] else "FAIL"
        line = (f"{c['stage']:<14} {c['quantity']:<42} {c['max_rel_error']:>11.2e} "
                f"{c['tolerance']:>9.0e}  {status}")
        rows.append(line + (f"  ({c['detail']})" if c["detail"] else ""))
    first = report["first_failing_stage"]
    if first is None:
        rows.append("all quantities agree")
    else:
        bad = [c["quantity"] for c in report["checks"] if c["stage"] == first and not c["ok"]]
        rows.append(f"first disagreeing stage: {first} ({', '.join(bad)})")
        if report["note"]:
            rows.append(report["note"])
    return "\n".join(rows)


def run(args) -> int:
    """Print the table (or JSON) and return 0 when all agree, 1 otherwise."""
    report = verify_report(args.candidate, args.reference)
    if args.json:
        print_json(report)
    else:
        print(format_table(report))
    return 0 if report["agree"] else 1
