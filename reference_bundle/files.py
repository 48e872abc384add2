"""Reference bundle files: writing the two files, reading and validating them.

A bundle is one JSON document (format, versions, parameters, conventions, settings, an index
of quantities with shape, dtype and unit) plus an ``.npz`` archive beside it holding the
arrays (float64 / complex128, read with ``allow_pickle=False``). The schema
(``reference_schema.json``) and the reviewed paper-example bundle (``paper_fourbar.json`` +
``.npz``, verify's default reference) are package data of :mod:`reference_bundle`.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import zipfile
import zlib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from native_model.errors import InputError
from reference_bundle.spec import FORMAT_NAME, FORMAT_VERSION, QuantitySpec

DATA_DIR = Path(str(resources.files("reference_bundle") / "data"))
SCHEMA_PATH = DATA_DIR / "reference_schema.json"
DEFAULT_REFERENCE = DATA_DIR / "paper_fourbar.json"


def quantity_entry(spec: QuantitySpec, value: np.ndarray) -> dict:
    """The JSON index entry of one quantity."""
    return {"stage": spec.stage, "shape": list(value.shape),
            "dtype": "complex128" if np.iscomplexobj(value) else "float64",
            "unit": spec.unit, "description": spec.description}


def bundle_files(meta: dict, arrays: dict) -> tuple[str, bytes]:
    """The JSON text and the compressed npz bytes of a bundle (the JSON records the npz hash)."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    data = buf.getvalue()
    doc = dict(meta, arrays_sha256=hashlib.sha256(data).hexdigest())
    return json.dumps(doc, indent=1, allow_nan=False) + "\n", data



@dataclass(frozen=True)
class Bundle:
    """A loaded, structurally valid bundle: its JSON document and its arrays."""

    path: Path
    meta: dict
    arrays: dict


def _reject_constant(token: str):
    raise ValueError(f"{token} is not valid JSON (write finite numbers only)")


def _finite_float(token: str) -> float:
    value = float(token)
    if not math.isfinite(value):
        raise ValueError(f"{token} is not a finite double (write finite numbers only)")
    return value


def _read_json(path: Path) -> dict:
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if not path.is_file():
        raise InputError(f"{path}: not a file")
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        doc = json.loads(text, parse_constant=_reject_constant, parse_float=_finite_float)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: invalid JSON (truncated?) at line {exc.lineno} column "
                         f"{exc.colno}: {exc.msg}") from None
    except RecursionError:
        raise InputError(f"{path}: JSON nested too deeply to be a bundle") from None
    except ValueError as exc:
        raise InputError(f"{path}: {exc}") from None
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a JSON object at the top level")
    return doc


def _field(path_parts) -> str:
    return ".".join(str(p) for p in path_parts) or "(top level)"


def validate_schema(doc: dict, where: Path) -> None:
    """Validate the JSON document against the bundle schema (one-line error)."""
    import jsonschema

    schema = json.loads(SCHEMA_PATH.read_text())
    err = jsonschema.exceptions.best_match(jsonschema.Draft202012Validator(schema).iter_errors(doc))
    if err is not None:
        raise InputError(f"{where}: field {_field(err.absolute_path)}: {err.message}")


#: Room for the ``.npy`` header of a member beyond its data (the header is <= 64 KiB).
NPY_HEADER_ROOM = 65536


_NPY_HEADER_READERS = {(1, 0): np.lib.format.read_array_header_1_0,
                       (2, 0): np.lib.format.read_array_header_2_0}


def _sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _read_member(zf: zipfile.ZipFile, name: str, entry: dict, where: Path) -> np.ndarray | None:
    """One declared quantity from the archive, its size checked before it is decompressed."""
    try:
        info = zf.getinfo(f"{name}.npy")
    except KeyError:
        return None
    dtype = np.dtype(entry["dtype"])
    need = math.prod(entry["shape"]) * dtype.itemsize
    if info.file_size > need + NPY_HEADER_ROOM:
        raise InputError(f"{where}: quantity {name}: archive member holds {info.file_size} bytes, "
                         f"more than its declared shape {entry['shape']} of {entry['dtype']} needs "
                         f"({need})")
    with zf.open(info) as fh:
        read_header = _NPY_HEADER_READERS.get(np.lib.format.read_magic(fh))
        if read_header is None:
            raise InputError(f"{where}: quantity {name}: unsupported .npy format version")
        shape, fortran, got = read_header(fh)
        if got != dtype:
            raise InputError(f"{where}: quantity {name}: array dtype {got} differs from its declared "
                             f"dtype {entry['dtype']} (convert it; values are not cast)")
        if list(shape) != list(entry["shape"]):
            raise InputError(f"{where}: quantity {name}: array shape {list(shape)} differs from its "
                             f"declared shape {entry['shape']}")
        data = fh.read(need)
    if len(data) != need:
        raise InputError(f"{where}: quantity {name}: archive member is truncated")
    arr = np.frombuffer(data, dtype=dtype)
    return arr.reshape(shape, order="F" if fortran else "C")


def _read_arrays(path: Path, doc: dict) -> dict:
    """The declared quantities only, each checked against its declared size before reading."""
    npz = path.parent / doc["arrays_file"]
    if not npz.is_file():
        raise InputError(f"{path}: field arrays_file: {npz.name} not found beside the JSON file")
    want = doc.get("arrays_sha256")
    try:
        if want is not None and _sha256_of(npz) != want:
            raise InputError(f"{path}: field arrays_sha256: {npz.name} does not match its recorded "
                             f"hash (stale or edited archive)")
        with zipfile.ZipFile(npz) as zf:
            out = {}
            for name, entry in doc["quantities"].items():
                arr = _read_member(zf, name, entry, path)
                if arr is not None:
                    out[name] = arr
            return out
    except (zipfile.BadZipFile, zlib.error, ValueError, OSError, EOFError, NotImplementedError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"{path}: field arrays_file: {npz.name} is not a readable npz archive "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None


def _check_array(name: str, entry: dict, arr: np.ndarray | None, where: Path) -> np.ndarray:
    if arr is None:
        raise InputError(f"{where}: quantity {name}: array missing from {where.stem}'s npz archive")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{where}: quantity {name}: contains NaN or infinite entries")
    return arr


def load_bundle(path) -> Bundle:
    """Read and structurally validate a bundle (JSON + npz); InputError names what is wrong."""
    path = Path(path)
    doc = _read_json(path)
    validate_schema(doc, path)
    fmt = doc["format"]
    if fmt["name"] != FORMAT_NAME or fmt["version"] != FORMAT_VERSION:
        raise InputError(f"{path}: field format: expected {FORMAT_NAME} version {FORMAT_VERSION}, "
                         f"got {fmt['name']} version {fmt['version']}")
    raw = _read_arrays(path, doc)
    arrays = {name: _check_array(name, entry, raw.get(name), path)
              for name, entry in doc["quantities"].items()}
    return Bundle(path, doc, arrays)
