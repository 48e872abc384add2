"""Kill rate per physics module from a ``mutmut run`` (``make mutation``).

Reads mutmut's per-file results under ``mutants/`` and the reviewed list of equivalent
mutants (``tools/mutation_equivalent.json``: mutant name -> why no test can observe it), and
prints per module: mutants run, killed (a test failed), timed out (left out of the rate: on a
shared machine a timeout says nothing), survived, equivalent among the survivors, and the
kill rate ``killed / (killed + non-equivalent survivors)``.
Survivors that are not listed as equivalent are printed: each needs a test or a reason.
"""

from __future__ import annotations

import json
import sys
import tomllib
from pathlib import Path

KILLED = {1, 3}                          # a test failed (or pytest stopped on an error)
TIMEOUT = {36, 24, -24, 152, 255}        # out of CPU time: undecided on a loaded machine
SURVIVED = {0}


def module_results(root: Path, modules: list[str]) -> dict:
    """``{module: {mutant: exit code or None}}`` from ``mutants/<module>.meta``."""
    out = {}
    for mod in modules:
        meta = root / "mutants" / (mod + ".meta")
        out[mod] = json.loads(meta.read_text())["exit_code_by_key"] if meta.exists() else {}
    return out


def summarise(results: dict, equivalent: dict) -> list[dict]:
    rows = []
    for mod, codes in results.items():
        run = {k: c for k, c in codes.items() if c is not None and c not in (33, 5, 34)}
        killed = [k for k, c in run.items() if c in KILLED]
        timeout = [k for k, c in run.items() if c in TIMEOUT]
        survived = [k for k, c in run.items() if c in SURVIVED]
        equiv = [k for k in survived if k in equivalent]
        open_ = [k for k in survived if k not in equivalent]
        denom = len(killed) + len(open_)
        rows.append(dict(module=mod, total=len(codes), run=len(run), killed=len(killed),
                         timeout=len(timeout),
                         survived=len(survived), equivalent=len(equiv),
                         not_run=len(codes) - len(run),
                         kill_rate=(len(killed) / denom) if denom else None, open=open_))
    return rows


def main(argv=None) -> int:
    root = Path.cwd()
    cfg = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["mutmut"]
    equivalent = json.loads((root / "tools" / "mutation_equivalent.json").read_text())
    rows = summarise(module_results(root, cfg["only_mutate"]), equivalent)
    print(f"{'module':32s} {'mutants':>7s} {'run':>5s} {'killed':>6s} {'timeout':>7s} "
          f"{'survived':>8s} {'equiv.':>6s} {'kill rate (non-equiv.)':>22s}")
    for r in rows:
        rate = "-" if r["kill_rate"] is None else f"{100 * r['kill_rate']:.1f} %"
        print(f"{r['module']:32s} {r['total']:7d} {r['run']:5d} {r['killed']:6d} {r['timeout']:7d} "
              f"{r['survived']:8d} {r['equivalent']:6d} {rate:>22s}")
    for r in rows:
        for name in r["open"]:
            print(f"survived, not listed as equivalent: {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
