"""Packaging: one parameter file, shipped inside the package with the reference bundle."""

import hashlib
import importlib.metadata
import json
import re
from pathlib import Path

import reference_bundle
from native_model.parameters import default_config_path
from reference_bundle.files import DEFAULT_REFERENCE, SCHEMA_PATH

REPO = Path(__file__).resolve().parents[1]


def test_the_paper_parameter_file_exists_once_inside_the_package():
    """No second copy that could drift from the one the code loads (nor a link to one)."""
    skip = {".venv", "build", ".git", "mutants"}  # mutants: mutmut's scratch copy (gitignored)
    found = [p for p in REPO.rglob("*.toml")
             if p.name != "pyproject.toml" and not skip & set(p.relative_to(REPO).parts)]
    assert found == [default_config_path()]
    assert not default_config_path().is_symlink()


def test_reference_bundle_and_schema_are_package_data():
    """verify's defaults are found beside the package, not in the source tree's root."""
    pkg = Path(reference_bundle.__file__).parent
    for path in (DEFAULT_REFERENCE, SCHEMA_PATH, DEFAULT_REFERENCE.with_suffix(".npz")):
        assert path.is_file() and path.parent == pkg / "data", path


def test_the_bundle_records_this_version_and_the_changelog_its_archive():
    """A re-exported bundle (changed results) cannot land without a CHANGELOG entry naming its
    archive's hash under the version that produced it (the versioning rule of CHANGELOG.md)."""
    meta = json.loads(DEFAULT_REFERENCE.read_text())
    assert meta["flexlink_version"] == importlib.metadata.version("flexlink")
    digest = hashlib.sha256(DEFAULT_REFERENCE.with_suffix(".npz").read_bytes()).hexdigest()
    assert digest == meta["arrays_sha256"]
    sections = re.split(r"^## ", (REPO / "CHANGELOG.md").read_text(), flags=re.MULTILINE)
    entry = [s for s in sections if s.startswith(meta["flexlink_version"] + "\n")]
    assert entry and digest in entry[0], f"CHANGELOG.md: no entry for {meta['flexlink_version']} with {digest}"
