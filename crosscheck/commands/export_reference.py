"""``flexlink export-reference``: write the reference bundle (JSON + npz) of a configuration."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from crosscheck.commands._common import add_config_option, config_of
from crosscheck.outputs import check_output_file, file_pair
from native_model.reference_export import compute_bundle
from reference_bundle.files import bundle_files, validate_schema

DEFAULT_OUT = Path("reference_bundle.json")


def add_parser(sub) -> None:
    """Register ``export-reference``."""
    p = sub.add_parser("export-reference",
                       help="write a reference bundle other implementations can verify against")
    add_config_option(p)
    p.add_argument("--out", metavar="FILE", default=str(DEFAULT_OUT),
                   help="JSON file to write; the arrays go to FILE with suffix .npz "
                        f"(default {DEFAULT_OUT})")
    p.set_defaults(func=run)


def export_reference(cfg, out: Path) -> tuple[Path, Path]:
    """Compute and write the bundle of `cfg` to `out` (JSON) and its ``.npz`` beside it."""
    out = check_output_file(out, ".json")
    npz = check_output_file(out.with_suffix(".npz"))
    meta, arrays = compute_bundle(cfg, npz.name)
    text, data = bundle_files(meta, arrays)
    validate_schema(meta, out)
    with file_pair(npz, out) as write:   # the archive first: the JSON names it and holds its hash
        write(npz, data)
        write(out, text)
    return out, npz


def run(args) -> int:
    """Write the bundle and say where, how large and how long it took."""
    t0 = time.perf_counter()
    out, npz = export_reference(config_of(args), Path(args.out))
    size = out.stat().st_size + npz.stat().st_size
    print(f"wrote {out} and {npz.name} ({size / 1e6:.2f} MB) in {time.perf_counter() - t0:.1f} s",
          file=sys.stderr)
    return 0
