"""``flexlink codegen``: turn the Appendix A constants into a pure-NumPy module.

The CasADi Functions of :data:`native_model.symbolic.appendix.GENERATED` are printed
instruction by instruction (CasADi's SX algorithm, after common-subexpression elimination)
as NumPy statements. Every input is an array (a batch of segments or patches); every
statement is element-wise, so one call evaluates the whole batch. The printed module needs
only NumPy at run time. Output is deterministic: the same CasADi version and generator
sources give byte-identical files; ``manifest.json`` records the CasADi version and the
sha256 of the generator sources and of each generated file.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
from pathlib import Path

import casadi as ca

from native_model.symbolic import appendix

#: Folder of the committed generated code.
PACKAGE_DIR = Path(__file__).resolve().parent.parent / "_generated"
#: The module the generator writes, and the manifest.
MODULE_NAME = "element_terms.py"
INIT_NAME = "__init__.py"
MANIFEST_NAME = "manifest.json"
#: Sources whose content determines the generated code (paths relative to ``native_model``).
GENERATOR_SOURCES = ("symbolic/basis.py", "symbolic/appendix.py", "symbolic/codegen.py")

HEADER = (
    "# GENERATED FILE -- do not edit. Written by `flexlink codegen`\n"
    "# (native_model/symbolic/codegen.py) from native_model/symbolic/appendix.py\n"
    "# with CasADi {version}. Regenerate with `flexlink codegen`; check with\n"
    "# `flexlink codegen --check`.\n"
)

_BINARY = {ca.OP_ADD: "{0} + {1}", ca.OP_SUB: "{0} - {1}", ca.OP_MUL: "{0} * {1}",
           ca.OP_DIV: "{0} / {1}", ca.OP_POW: "{0} ** {1}", ca.OP_CONSTPOW: "{0} ** {1}",
           ca.OP_ATAN2: "np.arctan2({0}, {1})"}
_UNARY = {ca.OP_NEG: "-{0}", ca.OP_SQ: "{0} * {0}", ca.OP_TWICE: "2.0 * {0}",
          ca.OP_INV: "1.0 / {0}", ca.OP_SQRT: "np.sqrt({0})", ca.OP_SIN: "np.sin({0})",
          ca.OP_COS: "np.cos({0})", ca.OP_TAN: "np.tan({0})", ca.OP_EXP: "np.exp({0})",
          ca.OP_LOG: "np.log({0})", ca.OP_FABS: "np.abs({0})", ca.OP_ASSIGN: "{0}"}


def _shape_suffix(sp: ca.Sparsity) -> tuple[int, ...]:
    """Trailing shape of an output in the generated code: matrices (6,6), vectors (6,), scalars ()."""
    r, c = sp.size1(), sp.size2()
    if r == 1 and c == 1:
        return ()
    if r == 1 or c == 1:
        return (r * c,)
    return (r, c)


def print_function(f: ca.Function) -> str:
    """Python source of a vectorised NumPy function equivalent to the SX Function `f`.

    Parameters
    ----------
    f : casadi.Function
        An SX Function with scalar inputs and dense outputs.

    Returns
    -------
    str
        ``def <name>(<inputs>): ...`` returning a tuple of arrays; each output gets the
        batch shape of the broadcast inputs followed by its own shape.
    """
    f = f.expand() if not f.is_a("SXFunction") else f
    for i in range(f.n_in()):
        if f.nnz_in(i) != 1:
            raise ValueError(f"{f.name()}: input {f.name_in(i)} must be scalar")
    outs = f.call(f.sx_in())
    f = ca.Function(f.name(), f.sx_in(), [ca.densify(ca.cse(o)) for o in outs],
                    f.name_in(), f.name_out())
    names_in = f.name_in()
    lines = [f"def {f.name()}({', '.join(names_in)}):"]
    lines.append(f'    """Generated from ``appendix.{f.name()}``: returns ({", ".join(f.name_out())})."""')
    lines.append(f"    {', '.join(names_in)} = np.broadcast_arrays("
                 + ", ".join(f"np.asarray({n}, dtype=float)" for n in names_in) + ")")
    lines.append(f"    batch = {names_in[0]}.shape")
    for k in range(f.n_out()):
        shape = _shape_suffix(f.sparsity_out(k))
        lines.append(f"    out{k} = np.empty(batch + {shape!r})")
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        iin = f.instruction_input(k)
        iout = f.instruction_output(k)
        if op == ca.OP_INPUT:
            lines.append(f"    w{iout[0]} = {names_in[iin[0]]}")
        elif op == ca.OP_CONST:
            lines.append(f"    w{iout[0]} = {float(f.instruction_constant(k))!r}")
        elif op == ca.OP_OUTPUT:
            sp = f.sparsity_out(iout[0])
            nz = iout[1]
            shape = _shape_suffix(sp)
            if shape == ():
                index = "..."
            elif len(shape) == 1:
                index = f"..., {nz}"
            else:
                index = f"..., {nz % sp.size1()}, {nz // sp.size1()}"
            lines.append(f"    out{iout[0]}[{index}] = w{iin[0]}")
        elif op in _BINARY:
            lines.append(f"    w{iout[0]} = " + _BINARY[op].format(f"w{iin[0]}", f"w{iin[1]}"))
        elif op in _UNARY:
            lines.append(f"    w{iout[0]} = " + _UNARY[op].format(f"w{iin[0]}"))
        else:
            raise NotImplementedError(f"{f.name()}: CasADi operation {op} has no NumPy printer")
    lines.append("    return " + ", ".join(f"out{k}" for k in range(f.n_out())) + ("," if f.n_out() == 1 else ""))
    return "\n".join(lines) + "\n"


def _module_source() -> str:
    header = HEADER.format(version=ca.__version__)
    doc = ('"""Motion-independent constants of the KED beam-piezo element (Appendix A, errata\n'
           "applied), as vectorised NumPy functions. Inputs broadcast against each other; each\n"
           'output has the batch shape followed by (6, 6), (6,) or ().\n"""\n')
    funcs = [print_function(make()) for make in appendix.GENERATED]
    names = ", ".join(repr(make.__name__) for make in appendix.GENERATED)
    return (header + doc + "\nimport numpy as np\n\n" + f"__all__ = [{names}]\n\n\n"
            + "\n\n".join(funcs))


def _init_source() -> str:
    return (HEADER.format(version=ca.__version__)
            + '"""Generated code of the element (see ``manifest.json``); do not edit."""\n')


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _sources_root() -> Path:
    return Path(__file__).resolve().parent.parent


def generate(out_dir) -> list[Path]:
    """Write the generated module, the package ``__init__`` and ``manifest.json`` to `out_dir`.

    Parameters
    ----------
    out_dir : path-like
        Target folder (created if absent).

    Returns
    -------
    list of pathlib.Path
        The files written, manifest last.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {INIT_NAME: _init_source(), MODULE_NAME: _module_source()}
    written = []
    for name, text in files.items():
        path = out / name
        path.write_bytes(text.encode("utf-8"))
        written.append(path)
    root = _sources_root()
    manifest = {
        "generator": "flexlink codegen (native_model/symbolic/codegen.py)",
        "casadi_version": ca.__version__,
        "generator_sources": {f"native_model/{p}": _sha256((root / p).read_bytes())
                              for p in GENERATOR_SOURCES},
        "files": {name: _sha256(text.encode("utf-8")) for name, text in files.items()},
    }
    path = out / MANIFEST_NAME
    path.write_bytes((json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode("utf-8"))
    written.append(path)
    return written


def read_manifest(package_dir) -> dict:
    """The parsed ``manifest.json`` of `package_dir` (``FileNotFoundError`` / ``ValueError`` if bad)."""
    path = Path(package_dir) / MANIFEST_NAME
    data = json.loads(path.read_text(encoding="utf-8"))
    if not isinstance(data, dict) or "casadi_version" not in data or "files" not in data:
        raise ValueError(f"{path}: not a codegen manifest (needs 'casadi_version' and 'files')")
    return data


def recorded_mismatches(package_dir, manifest: dict) -> list[str]:
    """Files of `package_dir` that are missing or differ from the hash the manifest records.

    Needs no CasADi of the manifest's version: this check always runs.
    """
    package_dir = Path(package_dir)
    bad = []
    for name, digest in manifest["files"].items():
        path = package_dir / name
        if not path.is_file() or _sha256(path.read_bytes()) != digest:
            bad.append(name)
    return bad


def check(package_dir=PACKAGE_DIR) -> tuple[list[str], str | None]:
    """Check `package_dir` against its manifest's hashes, then against a fresh generation.

    Parameters
    ----------
    package_dir : path-like
        Folder holding the committed generated files and ``manifest.json``.

    Returns
    -------
    stale : list of str
        Names of files that are missing, differ from the hash recorded in the manifest, or
        differ from a fresh generation.
    skipped_note : str or None
        Set when the installed CasADi version differs from the manifest's: the generated
        code then cannot be reproduced byte for byte here, so only the regeneration is
        skipped (the recorded hashes are still checked).

    Raises
    ------
    FileNotFoundError, ValueError
        If `package_dir` has no readable manifest.
    """
    package_dir = Path(package_dir)
    manifest = read_manifest(package_dir)
    stale = recorded_mismatches(package_dir, manifest)
    if manifest["casadi_version"] != ca.__version__:
        return stale, (f"regeneration skipped: generated with CasADi {manifest['casadi_version']}, "
                       f"installed {ca.__version__}; byte comparison needs the same version "
                       f"(recorded hashes checked)")
    with tempfile.TemporaryDirectory() as tmp:
        for fresh in generate(tmp):
            old = package_dir / fresh.name
            if (not old.is_file() or old.read_bytes() != fresh.read_bytes()) and fresh.name not in stale:
                stale.append(fresh.name)
    return stale, None
