"""Run mutmut on the undecided mutants in a seeded random order (``make mutation-sample``).

mutmut runs the mutants cheapest-covering-tests first, so a run stopped before the end has
decided a biased subset: the cheap helper functions, not the expensive solvers that call
them. This generates the mutants (as ``mutmut run`` does; results of unchanged functions in
``mutants/<module>.meta`` are kept) and runs the ones that have no result yet in a random
order instead, interleaved across modules (every module's i-th mutant before any
module's (i+1)-th). Wherever the run is stopped, the mutants it decided are, per module, a
uniform random sample of that module's undecided ones; ``tools/mutation_report.py`` reads the
order from ``mutants/sample-order.json`` and gives the sample's kill rate with its binomial
95 % interval. Names given with ``--first`` (one per line in a file, e.g. earlier survivors
to run against new tests) run before the sample and are not part of it.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import tomllib
from pathlib import Path

ORDER_FILE = Path("mutants") / "sample-order.json"


def generate(mutmut_main) -> None:
    """Create (or update) the mutants under ``mutants/``: the first steps of ``mutmut run``
    (mutmut 3.8.1, pinned in the ``mutation`` extra)."""
    mutmut_main.set_mutant_under_test("mutant_generation")
    Path("mutants").mkdir(exist_ok=True)
    mutmut_main.copy_src_dir()
    mutmut_main.copy_also_copy_files()
    mutmut_main.setup_source_paths()
    mutmut_main.store_lines_covered_by_tests()
    mutmut_main.create_mutants(1)


def undecided(modules: list[str]) -> dict[str, list[str]]:
    """``{module: [mutant names without a result]}`` from ``mutants/<module>.meta``."""
    out = {}
    for mod in modules:
        meta = Path("mutants") / (mod + ".meta")
        codes = json.loads(meta.read_text())["exit_code_by_key"] if meta.exists() else {}
        out[mod] = sorted(k for k, c in codes.items() if c is None)
    return out


def interleaved_order(names_by_module: dict[str, list[str]], seed: int) -> list[str]:
    """Each module's names shuffled with ``seed``, then taken round-robin across modules."""
    rng = random.Random(seed)
    shuffled = []
    for mod in sorted(names_by_module):
        names = list(names_by_module[mod])
        rng.shuffle(names)
        shuffled.append(names)
    order = []
    for i in range(max((len(s) for s in shuffled), default=0)):
        order += [s[i] for s in shuffled if i < len(s)]
    return order


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=17)
    ap.add_argument("--modules", nargs="*", help="paths as in [tool.mutmut] only_mutate "
                    "(default: all of them)")
    ap.add_argument("--first", type=Path, help="file of mutant names to run before the sample")
    ap.add_argument("--max-children", type=int, default=1)
    args = ap.parse_args(argv)
    modules = args.modules or tomllib.loads(Path("pyproject.toml").read_text())[
        "tool"]["mutmut"]["only_mutate"]
    first = args.first.read_text().split() if args.first else []

    import mutmut.__main__ as mutmut_main  # only with the `mutation` extra

    generate(mutmut_main)
    sample = [n for n in interleaved_order(undecided(modules), args.seed) if n not in first]
    if not first + sample:
        print("every mutant has a result: nothing to run")
        return 0
    ORDER_FILE.write_text(json.dumps({"seed": args.seed, "modules": modules, "first": first,
                                      "sample": sample}, indent=0))
    rank = {name: i for i, name in enumerate(first + sample)}
    print(f"{len(first)} named first, then {len(sample)} undecided mutants in random order "
          f"(seed {args.seed})", flush=True)
    # mutmut sorts the mutants to run by this estimate (cheapest first); run ours in order
    mutmut_main.estimated_worst_case_time = lambda name: rank.get(name, len(rank))
    mutmut_main._run(first + sample, args.max_children)
    return 0


if __name__ == "__main__":
    sys.exit(main())
