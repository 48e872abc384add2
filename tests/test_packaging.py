"""Packaging: one parameter file, shipped inside the package with the reference bundle."""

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
