"""``flexlink codegen``: regenerate the element's NumPy code, or check it is not stale."""

from __future__ import annotations

import sys
from pathlib import Path


def add_parser(sub) -> None:
    """Register ``codegen [--check] [--dir DIR]`` on the subparsers `sub`."""
    p = sub.add_parser(
        "codegen",
        help="regenerate native_model/_generated from the symbolic element (or --check it)",
        description="Write the generated NumPy element code and manifest.json; with --check, "
        "regenerate into a temporary folder and byte-compare (exit 1 naming stale files).",
    )
    p.add_argument("--check", action="store_true",
                   help="do not write; exit 1 if any committed generated file is stale")
    p.add_argument("--dir", default=None, metavar="DIR",
                   help="generated-code folder (default: the installed native_model/_generated)")
    p.set_defaults(func=run)


def run(args) -> int:
    """Run ``flexlink codegen``.

    Returns
    -------
    int
        0 up to date / written (for another CasADi version only the recorded hashes are
        checked, with a note on stderr); 1 stale, edited or missing files (each named on
        stderr); 2 bad input (missing folder or manifest).
    """
    from native_model.symbolic import codegen  # CasADi only when the command runs

    target = Path(args.dir) if getattr(args, "dir", None) else codegen.PACKAGE_DIR
    if target.exists() and not target.is_dir():
        print(f"flexlink codegen: error: {target} is not a folder", file=sys.stderr)
        return 2
    if not getattr(args, "check", False):
        for path in codegen.generate(target):
            print(f"wrote {path}")
        return 0
    try:
        stale, note = codegen.check(target)
    except (FileNotFoundError, ValueError) as exc:
        print(f"flexlink codegen: error: cannot check {target}: {exc}", file=sys.stderr)
        return 2
    if note:
        print(f"flexlink codegen --check: {note}", file=sys.stderr)
    if stale:
        for name in stale:
            print(f"stale generated file: {target / name} (run `flexlink codegen`)", file=sys.stderr)
        return 1
    print(f"generated code in {target} " + ("matches its manifest" if note else "is up to date"))
    return 0
