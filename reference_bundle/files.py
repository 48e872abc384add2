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
import zipfile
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


def _read_json(path: Path) -> dict:
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    text = path.read_text(encoding="utf-8", errors="replace")
    try:
        doc = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: invalid JSON (truncated?) at line {exc.lineno} column "
                         f"{exc.colno}: {exc.msg}") from None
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


def _read_arrays(path: Path, doc: dict) -> dict:
    npz = path.parent / doc["arrays_file"]
    if not npz.is_file():
        raise InputError(f"{path}: field arrays_file: {npz.name} not found beside the JSON file")
    data = npz.read_bytes()
    want = doc.get("arrays_sha256")
    if want is not None and hashlib.sha256(data).hexdigest() != want:
        raise InputError(f"{path}: field arrays_sha256: {npz.name} does not match its recorded hash "
                         f"(stale or edited archive)")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise InputError(f"{path}: field arrays_file: {npz.name} is not a readable npz archive "
                         f"without pickle ({exc})") from None


def _check_array(name: str, entry: dict, arr: np.ndarray | None, where: Path) -> np.ndarray:
    if arr is None:
        raise InputError(f"{where}: quantity {name}: array missing from {where.stem}'s npz archive")
    if arr.dtype.kind not in "fc" and arr.dtype.kind not in "iu":
        raise InputError(f"{where}: quantity {name}: expected numbers, got dtype {arr.dtype} "
                         f"(strings or objects are not numbers)")
    if list(arr.shape) != list(entry["shape"]):
        raise InputError(f"{where}: quantity {name}: array shape {list(arr.shape)} differs from "
                         f"its declared shape {entry['shape']}")
    if entry["dtype"] == "float64" and arr.dtype.kind == "c":
        raise InputError(f"{where}: quantity {name}: declared float64 but the array is complex")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{where}: quantity {name}: contains NaN or infinite entries")
    return arr.astype(complex if entry["dtype"] == "complex128" else float)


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
