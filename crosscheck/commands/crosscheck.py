"""``flexlink crosscheck``: the native KED model against the independent Exudyn model."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from crosscheck.commands._common import add_config_option, config_of, positive_int
from crosscheck.outputs import OutputSet, print_json
from native_model.errors import InputError

#: Where ``make bench`` writes the benchmark results the report shows.
DEFAULT_BENCH = "results/bench/bench.json"


def _bench(path: str):
    """The benchmark results at `path` and its figure, or ``(None, None)``; a file given
    explicitly must exist and be a bench result (exit 2 otherwise)."""
    p = Path(path)
    if not p.is_file():
        if path != DEFAULT_BENCH:
            raise InputError(f"no such file: {path}", "bench")
        return None, None
    try:
        data = json.loads(p.read_text())
    except (ValueError, OSError) as exc:
        raise InputError(f"cannot read {path}: {exc}", "bench") from None
    if not isinstance(data, dict) or not {"steady_uncontrolled_mesh4", "steady_cost_vs_dof"} <= set(data):
        raise InputError(f"{path} is not a flexlink bench result", "bench")
    return data, p.with_name("cost_vs_dof.png")


def add_parser(sub) -> None:
    """Register ``crosscheck``."""
    p = sub.add_parser("crosscheck", help="cross-check the native model against Exudyn; write a report")
    add_config_option(p)
    p.add_argument("--quick", action="store_true", help="coarser meshes, fewer angles and cycles (CI)")
    p.add_argument("--out", default="results/crosscheck", metavar="DIR")
    p.add_argument("--json", action="store_true", help="print results.json on stdout")
    p.add_argument("--bench", default=DEFAULT_BENCH, metavar="FILE",
                   help="bench.json of `flexlink bench --out DIR` to show in the report "
                        f"(default {DEFAULT_BENCH}, when it exists)")
    p.add_argument("--jobs", type=positive_int, default=os.cpu_count() or 1, metavar="N",
                   help="worker processes for the independent solver runs (default: the CPU count)")
    p.set_defaults(func=run)


def run(args) -> int:
    """Run ``flexlink crosscheck``; return the exit status."""
    from crosscheck.run import run_crosscheck
    from crosscheck.scenarios import FULL, QUICK

    cfg = config_of(args)
    bench, figure = _bench(args.bench)
    with OutputSet(args.out) as out:  # the folder is checked and locked before computing
        results, paths = run_crosscheck(cfg, QUICK if args.quick else FULL, out.path, jobs=args.jobs,
                                        bench=bench, bench_figure=figure)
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
