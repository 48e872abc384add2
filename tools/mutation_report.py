"""Kill rate per physics module from a ``mutmut run`` (``make mutation``).

Reads mutmut's per-file results under ``mutants/`` and the reviewed list of equivalent
mutants (``tools/mutation_equivalent.json``: mutant name -> why no test can observe it), and
prints per module: mutants run, killed (a test failed), timed out, survived, equivalent among
the survivors, mutants of functions that no selected test executes ("no test"), and two rates
over the non-equivalent mutants:

* ``killed``: ``killed / (killed + open survivors + no test)``, timeouts left out (undecided);
* ``detected``: ``(killed + timeout) / (killed + timeout + open survivors + no test)``.

A timeout is mutmut's CPU-time limit, a multiple (``timeout_multiplier``) of the recorded
durations of the covering tests; those leave out shared fixtures built earlier in the recording
session, so a timeout may only mean that the mutant's run rebuilt them: undecided, hence both
rates (the second an upper bound).
Survivors that are not listed as equivalent are printed: each needs a test or a reason. So are
listed names that match no mutant of a mutated module: mutmut numbers the mutants of a function
in order, so an entry of a function that has changed since it was reviewed may name another
mutation, or none (check each entry's mutation against its reason when its function changes).

If ``tools/mutation_sample.py`` ran (``mutants/sample-order.json``: its seeded random order of
the mutants that were undecided when it started), a module's mutants fall in two strata: the
rest, all decided, and the sample set, of which the run decided a uniform random subset (the
mutants it reached). A second table gives per module the sample's kill rate with its exact
(Clopper-Pearson) binomial 95 % interval and the module's estimated rate over all its mutants:
the rest counted exactly, the sample set's undecided part at the sample's rates (the interval
from the sample's; the share of equivalents and timeouts taken as measured).
"""

from __future__ import annotations

import json
import sys
import tomllib
from pathlib import Path

KILLED = {1, 3}                          # a test failed (or pytest stopped on an error)
TIMEOUT = {36, 24, -24, 152, 255}        # CPU-time limit (SIGXCPU) or wall-clock timeout
SURVIVED = {0}
NO_TEST = {33}                           # no selected test executes the mutated function


def module_results(root: Path, modules: list[str]) -> dict:
    """``{module: {mutant: exit code or None}}`` from ``mutants/<module>.meta``."""
    out = {}
    for mod in modules:
        meta = root / "mutants" / (mod + ".meta")
        out[mod] = json.loads(meta.read_text())["exit_code_by_key"] if meta.exists() else {}
    return out


def _rate(good: int, bad: int):
    return good / (good + bad) if good + bad else None


def summarise(results: dict, equivalent: dict) -> list[dict]:
    rows = []
    for mod, codes in results.items():
        run = {k: c for k, c in codes.items() if c is not None and c not in (5, 34)}
        killed = [k for k, c in run.items() if c in KILLED]
        timeout = [k for k, c in run.items() if c in TIMEOUT]
        survived = [k for k, c in run.items() if c in SURVIVED]
        no_test = [k for k, c in run.items() if c in NO_TEST and k not in equivalent]
        equiv = [k for k in survived if k in equivalent]
        open_ = [k for k in survived if k not in equivalent]
        missed = len(open_) + len(no_test)
        rows.append(dict(module=mod, total=len(codes), run=len(run), killed=len(killed),
                         timeout=len(timeout), survived=len(survived), equivalent=len(equiv),
                         no_test=len(no_test), not_run=len(codes) - len(run),
                         kill_rate=_rate(len(killed), missed),
                         detect_rate=_rate(len(killed) + len(timeout), missed),
                         open=open_ + no_test))
    return rows


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact binomial interval of a rate from `k` successes in `n` trials."""
    from scipy.stats import beta
    a = (1.0 - level) / 2
    lo = beta.ppf(a, k, n - k + 1) if k > 0 else 0.0
    hi = beta.ppf(1 - a, k + 1, n - k) if k < n else 1.0
    return float(lo), float(hi)


def sampled(results: dict, equivalent: dict, sample: list[str]) -> list[dict]:
    """Per module with mutants in `sample`: the sample's decided part and the stratified
    estimate of the module's kill rate (see the module docstring)."""
    in_sample = set(sample)
    rows = []
    for mod, codes in results.items():
        part = {k: c for k, c in codes.items() if k in in_sample}
        if not part:
            continue
        rest = {k: c for k, c in codes.items() if k not in in_sample}
        a = summarise({mod: rest}, equivalent)[0]
        b = summarise({mod: part}, equivalent)[0]
        decided = b["killed"] + b["timeout"] + b["survived"] + b["no_test"]
        k, m = b["killed"], b["killed"] + len(b["open"])
        lo, hi = clopper_pearson(k, m) if m else (None, None)
        scale = len(part) / decided if decided else 0.0      # the sample set per decided one
        M = m * scale
        known_k, known_m = a["killed"], a["killed"] + len(a["open"])

        def total(p):
            return None if p is None or not known_m + M else (known_k + M * p) / (known_m + M)
        rows.append(dict(module=mod, set=len(part), decided=decided, killed=k, open=m - k,
                         equivalent=b["equivalent"], timeout=b["timeout"],
                         rate=k / m if m else None, lo=lo, hi=hi,
                         estimate=total(k / m if m else None), est_lo=total(lo),
                         est_hi=total(hi), rest_undecided=a["not_run"]))
    return rows


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def main(argv=None) -> int:
    root = Path.cwd()
    cfg = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["mutmut"]
    equivalent = json.loads((root / "tools" / "mutation_equivalent.json").read_text())
    rows = summarise(module_results(root, cfg["only_mutate"]), equivalent)
    print("| module | mutants | run | killed | timeout | survived | equivalent | no test | "
          "killed (non-equiv.) | detected incl. timeouts |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['module']} | {r['total']} | {r['run']} | {r['killed']} | {r['timeout']} | "
              f"{r['survived']} | {r['equivalent']} | {r['no_test']} | {_pct(r['kill_rate'])} | "
              f"{_pct(r['detect_rate'])} |")
    order = root / "mutants" / "sample-order.json"
    if order.exists():
        info = json.loads(order.read_text())
        srows = sampled(module_results(root, cfg["only_mutate"]), equivalent, info["sample"])
        print(f"\nRandom sample (tools/mutation_sample.py, seed {info['seed']}):")
        print("| module | sample set | decided | killed | open | equivalent | timeout | "
              "sample kill rate (95 % interval) | module estimate (95 % interval) |")
        print("|---|---|---|---|---|---|---|---|---|")
        for r in srows:
            print(f"| {r['module']} | {r['set']} | {r['decided']} | {r['killed']} | {r['open']} | "
                  f"{r['equivalent']} | {r['timeout']} | {_pct(r['rate'])} ({_pct(r['lo'])} - "
                  f"{_pct(r['hi'])}) | {_pct(r['estimate'])} ({_pct(r['est_lo'])} - "
                  f"{_pct(r['est_hi'])}) |")
            if r["rest_undecided"]:
                print(f"warning: {r['module']}: {r['rest_undecided']} mutants outside the sample "
                      "are undecided (the estimate takes the rest as decided)")
    for r in rows:
        for name in r["open"]:
            print(f"not killed, not listed as equivalent: {name}")
    known = {k for codes in module_results(root, cfg["only_mutate"]).values() for k in codes}
    mutated = tuple(m[:-3].replace("/", ".") + "." for m in cfg["only_mutate"])
    for name in equivalent:
        if name.startswith(mutated) and name not in known:
            print(f"listed as equivalent, no such mutant (the function changed?): {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
