"""verify on malformed candidates: exit 2 with one line naming what is wrong, never a crash.

Each test reproduces one class found by feeding verify broken candidates (the docstring says
what happened before the fix). Candidates are copies of the committed reference with one
defect; none needs the model, so the file is fast.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from bundle_tools import read_bundle, run_verify, write_candidate

from reference_bundle.files import DEFAULT_REFERENCE, NPY_HEADER_ROOM


@pytest.fixture(scope="module")
def reference():
    return read_bundle(DEFAULT_REFERENCE)


def assert_malformed(capsys, candidate, *fragments):
    code, out, err = run_verify(candidate, DEFAULT_REFERENCE, capsys)
    assert code == 2, (out, err)
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for f in fragments:
        assert f in err, (f, err)


def test_a_corrupt_archive_without_a_hash_is_malformed(reference, tmp_path, capsys):
    """Before: a corrupt npz with no hash recorded gave a traceback (zlib error while reading)."""
    path = write_candidate(tmp_path / "c.json", *reference)
    meta = json.loads(path.read_text())
    meta.pop("arrays_sha256")
    path.write_text(json.dumps(meta))
    npz = path.with_suffix(".npz")
    data = bytearray(npz.read_bytes())
    with zipfile.ZipFile(npz) as z:   # inside the compressed members, not the headers or the directory
        for info in z.infolist():
            local = info.header_offset
            name_len = int.from_bytes(data[local + 26:local + 28], "little")
            extra_len = int.from_bytes(data[local + 28:local + 30], "little")
            start = local + 30 + name_len + extra_len   # the local header's fixed 30 bytes, name, extra
            for i in range(start, start + info.compress_size, 97):
                data[i] ^= 0xFF
    npz.write_bytes(bytes(data))
    assert_malformed(capsys, path, "field arrays_file", "not a readable npz archive")


@pytest.mark.parametrize("kind", ["folder", "permission"])
def test_an_unreadable_candidate_is_malformed(reference, tmp_path, capsys, monkeypatch, kind):
    """Before: an unreadable candidate gave a traceback."""
    if kind == "folder":
        (tmp_path / "c.json").mkdir()
        assert_malformed(capsys, tmp_path / "c.json", "not a file")
        return
    path = write_candidate(tmp_path / "c.json", *reference)
    real = type(path).read_text

    def read_text(self, *args, **kwargs):  # what a file without read permission does (tests run as root)
        if self == path:
            raise PermissionError(13, "Permission denied", str(self))
        return real(self, *args, **kwargs)
    monkeypatch.setattr(type(path), "read_text", read_text)
    assert_malformed(capsys, path, "cannot read", "Permission denied")


def test_deeply_nested_json_is_malformed(tmp_path, capsys):
    """Before: deeply nested JSON gave a RecursionError traceback."""
    path = tmp_path / "c.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    assert_malformed(capsys, path, "nested too deeply")


def _without_hash(path):
    doc = json.loads(path.read_text())
    doc.pop("arrays_sha256")
    path.write_text(json.dumps(doc))
    return path


def test_an_undeclared_or_oversized_member_is_not_decompressed(reference, tmp_path, capsys, monkeypatch):
    """Before: an npz holding an undeclared 2 GiB member was decompressed in full. Only declared
    members are opened (recorded here), and each one's stored size is checked against its
    declared shape before it is opened."""
    meta, arrays = reference
    path = _without_hash(write_candidate(tmp_path / "c.json", meta, arrays))
    with zipfile.ZipFile(path.with_suffix(".npz"), "a", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("undeclared.npy", bytes(1 << 24))
    opened = []
    real_open = zipfile.ZipFile.open

    def recording_open(self, name, *args, **kwargs):
        opened.append((Path(str(self.filename)).name, getattr(name, "filename", name)))
        return real_open(self, name, *args, **kwargs)
    monkeypatch.setattr(zipfile.ZipFile, "open", recording_open)
    code, out, err = run_verify(path, DEFAULT_REFERENCE, capsys)
    assert code == 0, err  # the undeclared member is ignored, the declared ones agree
    assert ("c.npz", "undeclared.npy") not in opened
    assert ("c.npz", f"{next(iter(meta['quantities']))}.npy") in opened
    # a declared member stored larger than its declared shape needs is refused unopened
    name = "responses.time"
    small = _without_hash(write_candidate(tmp_path / "d.json", meta, arrays))
    with zipfile.ZipFile(small.with_suffix(".npz")) as zf:
        members = {i.filename: zf.read(i) for i in zf.infolist()}
    members[f"{name}.npy"] += bytes(NPY_HEADER_ROOM + 8 * 1000)
    with zipfile.ZipFile(small.with_suffix(".npz"), "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for k, v in members.items():
            zf.writestr(k, v)
    opened.clear()
    assert_malformed(capsys, small, f"quantity {name}", "more than its declared shape")
    assert ("d.npz", f"{name}.npy") not in opened


@pytest.mark.parametrize("name, cast", [
    ("assembly.K", np.float32),
    ("element.motion_state", np.int64),
    ("complex_modes.eigenvalues", lambda a: a.real.astype(np.float64)),
])
def test_a_wrong_dtype_is_malformed_not_failed(reference, tmp_path, capsys, name, cast):
    """Before: float32, int64, or a real array where the field is complex was cast, compared and
    FAILed with exit 1; a candidate whose arrays are not what it declares is malformed."""
    meta, arrays = reference
    arrays = dict(arrays, **{name: cast(arrays[name])})
    path = write_candidate(tmp_path / "c.json", meta, arrays, index=meta["quantities"])
    assert_malformed(capsys, path, f"quantity {name}", "dtype")


def test_a_number_beyond_double_range_is_malformed(reference, tmp_path, capsys):
    """Before: ``1e400`` (read as infinity) was compared and FAILed with exit 1."""
    path = write_candidate(tmp_path / "c.json", *reference)
    text = path.read_text()
    key = '"crank_speed_rpm": '
    start = text.index(key) + len(key)
    end = start + len(text[start:].split(",")[0].split("\n")[0])
    path.write_text(text[:start] + "1e400" + text[end:])
    assert_malformed(capsys, path, "1e400", "finite")
