"""``flexlink crosscheck``: the native KED model against the independent Exudyn model."""

from __future__ import annotations

import sys
from pathlib import Path

from crosscheck.commands._common import add_config_option, config_of
from crosscheck.outputs import OutputSet, print_json


def add_parser(sub) -> None:
    """Register ``crosscheck``."""
    p = sub.add_parser("crosscheck", help="cross-check the native model against Exudyn; write a report")
    add_config_option(p)
    p.add_argument("--quick", action="store_true", help="coarser meshes, fewer angles and cycles (CI)")
    p.add_argument("--out", default="results/crosscheck", metavar="DIR")
    p.add_argument("--json", action="store_true", help="print results.json on stdout")
    p.set_defaults(func=run)


def run(args) -> int:
    """Run ``flexlink crosscheck``; return the exit status."""
    from crosscheck.run import run_crosscheck
    from crosscheck.scenarios import FULL, QUICK

    cfg = config_of(args)
    with OutputSet(args.out) as out:  # the folder is checked and locked before computing
        results, paths = run_crosscheck(cfg, QUICK if args.quick else FULL, out.path)
        paths = [out.target / Path(p).name for p in paths]
    failed = [c["name"] for c in results["checks"] if not c["passed"]]
    if args.json:
        print_json(results)
    else:
        n = len(results["checks"])
        print(f"{n - len(failed)} of {n} checks passed" + (f"; FAILED: {', '.join(failed)}" if failed else ""))
        print(f"report: {paths[0]}")
    print(f"wrote {len(paths)} files in {Path(args.out)}", file=sys.stderr)
    return 1 if failed else 0
