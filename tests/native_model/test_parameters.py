"""Parameter file loading and validation: one test per kind of bad input."""

import subprocess
import sys
import tomllib

import pytest

from native_model.errors import InputError
from native_model.parameters import (
    beam_section,
    config_from_dict,
    default_config_path,
    load_config,
    patch_section,
)


def _raw():
    return tomllib.loads(default_config_path().read_text())


def _bad(mutate):
    data = _raw()
    mutate(data)
    with pytest.raises(InputError) as exc:
        config_from_dict(data)
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_paper_values_are_si(paper_cfg):
    """Table 1 and sec. 4 values come through in SI units."""
    c = paper_cfg
    assert c.links.crank.length == pytest.approx(0.0988)
    assert c.geometry.ground_length == pytest.approx(0.3322)
    assert c.operation.crank_speed == pytest.approx(398 * 2 * 3.141592653589793 / 60)
    assert [p.kind for p in c.actuators] == ["actuator"] * 3
    # crank actuator centred at 1/4 of the crank, 30 mm long (sec. 4)
    a = c.patches_on("crank", "actuator")[0]
    assert a.start == pytest.approx(0.25 * 0.0988 - 0.015)
    assert a.end == pytest.approx(0.25 * 0.0988 + 0.015)


def test_effective_modulus_is_1_2_E_at_quarter_poisson(paper_cfg):
    """E(1-mu)/((1+mu)(1-2mu)) = 1.2 E for mu = 0.25 (ERRATA, section 4)."""
    m = paper_cfg.materials.link
    assert paper_cfg.modulus(m) == pytest.approx(1.2 * m.youngs_modulus_Pa, rel=1e-14)


def test_e31_is_d31_times_E(paper_cfg):
    """e31 = d31 E of the PZT: 185e-12 * 1.17e11 = 21.6 C/m^2 (ERRATA)."""
    assert paper_cfg.e31(paper_cfg.materials.actuator) == pytest.approx(21.645, rel=1e-12)


def test_sections_from_geometry(paper_cfg):
    """Bare-beam and layer-pair sections equal the rectangle formulas."""
    b, h = 0.025, 0.003
    s = beam_section(paper_cfg, "coupler")
    assert s.rhoA == pytest.approx(2700 * b * h)
    assert s.EI == pytest.approx(1.2 * 7e10 * b * h**3 / 12)
    p = paper_cfg.patches_on("coupler", "actuator")[0]
    ps = patch_section(paper_cfg, p)
    y1, y2 = h / 2, h / 2 + 0.0005
    assert ps.rhoA == pytest.approx(7500 * 2 * b * (y2 - y1))
    # parallel-axis theorem: two layers of area b*t at distance (y1+y2)/2, own I b t^3/12
    t = y2 - y1
    assert ps.EI / (1.2 * 1.17e11) == pytest.approx(2 * (b * t**3 / 12 + b * t * ((y1 + y2) / 2) ** 2))


@pytest.mark.parametrize(
    "mutate, fragment",
    [
        (lambda d: d["links"]["crank"].update(colour="red"), "links.crank.colour: unknown key"),
        (lambda d: d["links"]["crank"].pop("length_mm"), "links.crank.length_mm: missing key"),
        (lambda d: d["links"]["crank"].update(length_mm="long"), "links.crank.length_mm"),
        (lambda d: d["links"]["crank"].update(length_m=0.0988), "links.crank.length_m: unknown key"),
        (lambda d: d["links"]["coupler"].update(thickness_mm=-3.0), "links.coupler.thickness_mm: input should be greater than 0"),
        (lambda d: d["materials"]["link"].update(density_kg_m3=0.0), "materials.link.density_kg_m3"),
        (lambda d: d["materials"]["actuator"].update(youngs_modulus_Pa=-1.0), "materials.actuator.youngs_modulus_Pa"),
        (lambda d: d["materials"]["sensor"].update(poisson_ratio=0.5), "materials.sensor.poisson_ratio"),
        (lambda d: d["materials"]["link"].update(poisson_ratio=-1.0), "materials.link.poisson_ratio"),
        (lambda d: d["operation"].update(crank_speed_rpm=0.0), "operation.crank_speed_rpm"),
        (lambda d: d["operation"].update(crank_speed_rpm=-398.0), "operation.crank_speed_rpm"),
        (lambda d: d["patches"][0].update(center_mm=5.0), "outside the link"),
        (lambda d: d["patches"][2].update(width_mm=40.0), "exceeds the link width"),
        (lambda d: d["patches"][3].update(center_mm=130.0), "overlap on the coupler"),
        (lambda d: d["geometry"].update(ground_length_mm=800.0), "cannot be assembled"),
        (lambda d: d["links"]["crank"].update(length_mm=290.0), "s + l <= p + q"),
        (lambda d: d["control"].update(controlled_modes=6), "must not exceed retained_modes"),
        (lambda d: d["model"].update(damping="viscous"), "model.damping"),
    ],
)
def test_bad_input_is_one_clear_line(mutate, fragment):
    assert fragment.lower() in _bad(mutate).lower()


def test_crank_not_shortest_cannot_turn():
    """A Grashof linkage whose shortest link is the follower is a rocker-crank: crank can't turn."""
    def m(d):
        d["links"]["crank"].update(length_mm=200.0)
        d["links"]["follower"].update(length_mm=100.0)
        d["links"]["coupler"].update(length_mm=330.0)
        d["patches"] = [p for p in d["patches"] if p["link"] == "coupler"]
    assert "the crank cannot turn fully" in _bad(m)


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(InputError, match="cannot read config"):
        load_config(tmp_path / "nope.toml")
    f = tmp_path / "bad.toml"
    f.write_text("[links\n")
    with pytest.raises(InputError, match="not valid TOML"):
        load_config(f)


def test_cli_exits_2_without_traceback(tmp_path):
    text = default_config_path().read_text().replace("length_mm = 98.8", "length_mm = -98.8")
    f = tmp_path / "neg.toml"
    f.write_text(text)
    r = subprocess.run(
        [sys.executable, "-m", "crosscheck.cli", "kinematics", "--config", str(f), "--angles", "0"],
        capture_output=True, text=True,
    )
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert r.stderr.count("\n") == 1 and "links.crank.length_mm" in r.stderr
