"""The reference bundle is the paper's KED model: a geometric-stiffness setting is refused.

Its split of ``assembly.K`` into terms has no geometric-stiffness term, so a
``quasi_static`` export would not sum to ``K``; ``dynamic`` iterates a response the bundle
does not describe. Both are bad input (exit 2, one line, no file written).
"""

import pytest

from crosscheck.cli import main
from native_model.errors import InputError
from native_model.parameters import default_config_path, with_overrides
from native_model.reference_export import compute_bundle


@pytest.mark.parametrize("setting", ["quasi_static", "dynamic"])
def test_compute_bundle_refuses_geometric_stiffness(paper_cfg, setting):
    with pytest.raises(InputError, match="model.geometric_stiffness"):
        compute_bundle(with_overrides(paper_cfg, model={"geometric_stiffness": setting}), "x.npz")


def test_export_reference_with_geometric_stiffness_is_bad_input(tmp_path, capsys):
    text = default_config_path().read_text()
    assert 'geometric_stiffness = "none"' in text
    cfg = tmp_path / "qs.toml"
    cfg.write_text(text.replace('geometric_stiffness = "none"', 'geometric_stiffness = "quasi_static"'))
    code = main(["export-reference", "--config", str(cfg), "--out", str(tmp_path / "b.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert "geometric_stiffness" in err[-1] and "Traceback" not in "\n".join(err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["qs.toml"]
