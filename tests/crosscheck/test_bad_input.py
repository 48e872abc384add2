"""Bad input of every class: exit status 2 and one line on stderr naming what is wrong.

Each test reproduces one class of defect found by throwing bad input at the command line
(the closing lines of each docstring say what happened before the fix). The command line is
run in-process (``crosscheck.cli.main``) where that is enough, so the file stays fast.
"""

from __future__ import annotations

import re

import pytest

from crosscheck.cli import main
from native_model.errors import InputError
from native_model.parameters import default_config_path, load_config
from native_model.problem_size import DEFAULT_MEMORY_LIMIT_GB


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    """``flexlink ARGV`` in-process: (exit status, stdout, stderr)."""
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def assert_one_line_error(code: int, err: str, *fragments: str) -> None:
    """Exit 2, exactly one line on stderr, no traceback, each fragment named."""
    assert code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for f in fragments:
        assert f in err, (f, err)


def edited_config(tmp_path, pattern: str, replacement: str):
    """The paper's parameter file with the first line matching `pattern` replaced."""
    text = default_config_path().read_text()
    new, n = re.subn(pattern, replacement, text, count=1, flags=re.MULTILINE)
    assert n == 1, pattern
    path = tmp_path / "edited.toml"
    path.write_text(new)
    return path


@pytest.mark.parametrize("pattern, replacement, key", [
    (r"^A_kg = 0\.2", "A_kg = true", "joint_masses.A_kg"),
    (r"^length_mm = 98\.8", 'length_mm = "98.8"', "links.crank.length_mm"),
    (r"^elements = 2", "elements = true", "links.crank.elements"),
    (r"^gravity = false", 'gravity = "yes"', "operation.gravity"),
])
def test_a_boolean_or_a_string_is_not_a_number(tmp_path, capsys, pattern, replacement, key):
    """Before: ``A_kg = true`` was read as 1 kg (first frequency 84.09 -> 54.37 Hz), and the
    string "98.8", ``elements = true`` and ``gravity = "yes"`` were accepted too."""
    cfg = edited_config(tmp_path, pattern, replacement)
    code, _, err = run_cli(capsys, "modes", "--frozen", "--angles", "0", "--config", cfg)
    assert_one_line_error(code, err, key, replacement.split(" = ")[1])


@pytest.mark.parametrize("pattern, replacement, key", [
    (r"^youngs_modulus_Pa = 7\.0e10", "youngs_modulus_Pa = inf", "materials.link.youngs_modulus_Pa"),
    (r"^density_kg_m3 = .*", "density_kg_m3 = inf", "materials.link.density_kg_m3"),
    (r"^A_kg = 0\.2", "A_kg = inf", "joint_masses.A_kg"),
    (r"^center_mm = 24\.7", "center_mm = nan", "patches[0].center_mm"),
    (r"^d31_m_V = 185\.0e-12", "d31_m_V = nan", "materials.actuator.d31_m_V"),
    (r"^crank_speed_rpm = 398\.0", "crank_speed_rpm = inf", "operation.crank_speed_rpm"),
])
def test_a_non_finite_value_in_the_file_is_refused(tmp_path, capsys, pattern, replacement, key):
    """Before: inf in a modulus, density or mass and NaN in a patch centre or d31 gave a
    traceback; ``crank_speed_rpm = inf`` made ``kinematics`` print NaN and exit 0."""
    cfg = edited_config(tmp_path, pattern, replacement)
    code, out, err = run_cli(capsys, "kinematics", "--angles", "0", "--config", cfg)
    assert_one_line_error(code, err, key, "must be a finite number")
    assert out == ""


@pytest.mark.parametrize("argv, flag", [
    (("static", "--angle", "0", "--actuator", "crank", "--volts", "nan"), "--volts"),
    (("static", "--angle", "nan", "--actuator", "crank", "--volts", "1"), "--angle:"),
    (("modes", "--angles", "0", "inf"), "--angles"),
    (("kinematics", "--angles=-inf"), "--angles"),
])
def test_a_non_finite_value_on_the_command_line_is_refused(capsys, argv, flag):
    """Before: ``--volts nan`` gave a traceback; ``static --angle nan`` named ``--angles``."""
    with pytest.raises(SystemExit) as exc:
        main(list(argv))
    err = capsys.readouterr().err
    assert_one_line_error(exc.value.code, err, flag, "finite number")


def test_a_problem_above_the_memory_limit_is_refused_before_it_is_built(capsys):
    """Before: ``modes --mesh 2000`` took about 22 GB, ``--mesh 1e30`` gave a traceback. The
    estimate is quadratic in the DOF (dense eigenproblems): 2000 elements per link is ~18000
    DOF, hundreds of GB; the message states the limit and how to raise it."""
    code, _, err = run_cli(capsys, "modes", "--angles", "0", "--mesh", "2000")
    assert_one_line_error(code, err, "--mesh", f"limit of {DEFAULT_MEMORY_LIMIT_GB:g} GB",
                          "--memory-limit")
    code, _, err = run_cli(capsys, "modes", "--angles", "0", "--mesh", "1e30")
    assert_one_line_error(code, err, "--mesh", "positive integer")
    # the limit is the caller's: a small mesh under a smaller limit is refused too ...
    code, _, err = run_cli(capsys, "modes", "--angles", "0", "--mesh", "16", "--memory-limit", "0.1")
    assert_one_line_error(code, err, "limit of 0.1 GB")
    # ... and runs under the default one
    code, out, err = run_cli(capsys, "modes", "--frozen", "--angles", "0", "--mesh", "16")
    assert code == 0, err


def test_library_errors_name_the_value_and_the_command_line_names_its_flag(capsys, paper_cfg):
    """Before: library code named command-line flags (``--subintervals``, ``--path``,
    ``--mesh``) in its errors; now it names its own argument and the CLI maps it."""
    from native_model.simulation import Propagation

    with pytest.raises(InputError) as exc:
        Propagation.of(paper_cfg, 2)
    assert exc.value.parameter == "subintervals" and "--" not in str(exc.value)
    code, _, err = run_cli(capsys, "simulate", "--subintervals", "2")
    assert_one_line_error(code, err, "--subintervals: expected at least 4")


def test_error_locations_have_one_form(tmp_path):
    """Before: locations were written ``patches.0.poling`` and ``patches[0]``."""
    cfg = edited_config(tmp_path, r'^poling = "reverse"', 'poling = "sideways"')
    with pytest.raises(InputError, match=r"^patches\[0\]\.poling: "):
        load_config(cfg)
    cfg = edited_config(tmp_path, r"^center_mm = 24\.7", "center_mm = 95.0")
    with pytest.raises(InputError, match=r"^patches\[0\] \(crank actuator\): spans"):
        load_config(cfg)


def test_a_binary_file_is_not_a_parameter_file(tmp_path, capsys):
    """Before: a binary garbage config gave a UnicodeDecodeError traceback."""
    path = tmp_path / "garbage.toml"
    path.write_bytes(bytes(range(256)) * 4)
    code, _, err = run_cli(capsys, "kinematics", "--angles", "0", "--config", path)
    assert_one_line_error(code, err, "--config: ", "not a text file")


@pytest.mark.parametrize("name, reason", [("", "empty file name"), (".", "is a folder")])
def test_an_empty_or_folder_config_name_is_refused(capsys, name, reason):
    """Before: ``--config ""`` said "Is a directory"."""
    code, _, err = run_cli(capsys, "kinematics", "--angles", "0", "--config", name)
    assert_one_line_error(code, err, "--config: ", reason)


def _without_actuators(tmp_path):
    blocks = default_config_path().read_text().split("[[patches]]")
    kept = [blocks[0]] + [b for b in blocks[1:] if 'kind = "actuator"' not in b]
    path = tmp_path / "no_actuators.toml"
    path.write_text("[[patches]]".join(kept))
    return path


def test_control_without_actuators_is_bad_input(tmp_path, capsys):
    """Before: a configuration with no actuators, run with control, exited 3 (numerical
    failure); it is the configuration that is wrong, and without control it runs."""
    cfg = _without_actuators(tmp_path)
    sim = ("simulate", "--cycles", "1", "--subintervals", "60", "--config", cfg)
    code, _, err = run_cli(capsys, *sim, "--out", tmp_path / "on")
    assert_one_line_error(code, err, "no actuator patch", "control off")
    code, _, err = run_cli(capsys, *sim, "--control", "off", "--out", tmp_path / "off")
    assert code == 0, err


def test_a_target_damping_below_the_open_loop_damping_is_refused(tmp_path, capsys):
    """Before: a target damping ratio below the open-loop ratio was accepted and the controller
    lowered the damping (exit 0, no warning). The paper's modes have 0.01 (modal damping,
    within 1 % at speed); a target of 0.005 must be refused, naming the key."""
    cfg = edited_config(tmp_path, r"^target_damping_ratio = 0\.03", "target_damping_ratio = 0.005")
    code, _, err = run_cli(capsys, "simulate", "--cycles", "1", "--subintervals", "60", "--config", cfg,
                           "--out", tmp_path / "sim")
    assert_one_line_error(code, err, "control.target_damping_ratio: 0.005 is below the open-loop",
                          "lower the damping")
    assert not (tmp_path / "sim").exists()
