"""The linkage, its materials, patches and model switches as immutable, validated objects.

The parameter file is TOML (``native_model/data/paper_fourbar.toml``, package data, is the
paper's example and the embedded default). Lengths in the file are in millimetres and say so
in the key name; every object here exposes SI values (metres) through properties.

Validation uses pydantic (frozen models, unknown keys forbidden, strict types: a boolean
or a string is not a number, every float finite). Every violation is raised as
:class:`native_model.errors.InputError` with a one-line message naming the key and the
reason, e.g. ``links.crank.length_mm: must be > 0 (got -1.0)``; list items are located as
``patches[0].poling``.

Conventions (see DESIGN.md): links are directed crank O->A, coupler A->B, follower C->B;
O is the origin, C lies on +X at the ground length; the crank angle is measured from +X,
counter-clockwise; patch stations are centre distances from the link's first node.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from native_model.errors import InputError

LINK_NAMES = ("crank", "coupler", "follower")
MM = 1e-3


class _Frozen(BaseModel):
    # strict: a boolean or a string is never read as a number (``A_kg = true`` is not 1 kg);
    # integers are accepted for floats. Every float must be finite (TOML allows inf and nan).
    model_config = ConfigDict(frozen=True, extra="forbid", strict=True, allow_inf_nan=False)


Positive = Field(gt=0)


class Geometry(_Frozen):
    """Ground link O-C (Table 1, link 4)."""

    ground_length_mm: float = Positive

    @property
    def ground_length(self) -> float:
        """Ground length O-C in metres."""
        return self.ground_length_mm * MM


class Link(_Frozen):
    """One moving link: rectangular aluminium section and its paper-mesh element count."""

    length_mm: float = Positive
    width_mm: float = Positive
    thickness_mm: float = Positive
    elements: int = Field(ge=1)

    @property
    def length(self) -> float:
        """Link length in metres."""
        return self.length_mm * MM

    @property
    def width(self) -> float:
        """Section width in metres."""
        return self.width_mm * MM

    @property
    def thickness(self) -> float:
        """Section thickness (height, in the bending plane) in metres."""
        return self.thickness_mm * MM


class Links(_Frozen):
    """The three moving links."""

    crank: Link
    coupler: Link
    follower: Link

    def __getitem__(self, name: str) -> Link:
        return getattr(self, name)


class Material(_Frozen):
    """An isotropic elastic material (Table 2)."""

    density_kg_m3: float = Positive
    youngs_modulus_Pa: float = Positive
    poisson_ratio: float = Field(gt=-1.0, lt=0.5)


class PiezoMaterial(Material):
    """A piezoelectric material: adds the free permittivity and d31 (Table 2)."""

    relative_permittivity: float = Positive
    d31_m_V: float


class Materials(_Frozen):
    """Materials of links, actuators and sensors."""

    vacuum_permittivity_F_m: float = Positive
    link: Material
    actuator: PiezoMaterial
    sensor: PiezoMaterial


class JointMasses(_Frozen):
    """Concentrated masses at the joints A and B (sec. 4)."""

    A_kg: float = Field(ge=0)
    B_kg: float = Field(ge=0)
    A_inertia_kg_m2: float = Field(ge=0)
    B_inertia_kg_m2: float = Field(ge=0)


class Patch(_Frozen):
    """A piezoelectric patch: a symmetric pair of layers bonded on top and bottom of a link."""

    link: Literal["crank", "coupler", "follower"]
    kind: Literal["actuator", "sensor"]
    center_mm: float
    length_mm: float = Positive
    width_mm: float = Positive
    layer_thickness_mm: float = Positive
    poling: Literal["reverse", "same"]

    @property
    def start(self) -> float:
        """Distance of the patch's first end from the link's first node, metres."""
        return (self.center_mm - 0.5 * self.length_mm) * MM

    @property
    def end(self) -> float:
        """Distance of the patch's second end from the link's first node, metres."""
        return (self.center_mm + 0.5 * self.length_mm) * MM

    @property
    def length(self) -> float:
        """Patch length in metres."""
        return self.length_mm * MM

    @property
    def width(self) -> float:
        """Patch width in metres."""
        return self.width_mm * MM

    @property
    def layer_thickness(self) -> float:
        """Thickness of one layer in metres."""
        return self.layer_thickness_mm * MM


class Operation(_Frozen):
    """Operating condition (sec. 4)."""

    crank_speed_rpm: float = Positive
    gravity: bool = False

    @property
    def crank_speed(self) -> float:
        """Crank speed in rad/s."""
        return self.crank_speed_rpm * 2.0 * 3.141592653589793 / 60.0

    @property
    def period(self) -> float:
        """Duration of one crank revolution in seconds."""
        return 60.0 / self.crank_speed_rpm


class Model(_Frozen):
    """Model switches of DESIGN.md."""

    modulus: Literal["effective", "uniaxial"]
    e31_rule: Literal["d31_times_E"]
    rotary_inertia: bool
    sensor_stiffening: bool
    damping: Literal["modal", "stiffness"]
    damping_ratio: float = Field(ge=0, lt=1)
    geometric_stiffness: Literal["none", "quasi_static", "dynamic"] = "none"


class Control(_Frozen):
    """Settings of the independent modal controller (sec. 3.2, sec. 4)."""

    retained_modes: int = Field(ge=1)
    controlled_modes: int = Field(ge=1)
    target_damping_ratio: float = Field(gt=0, lt=1)
    reference_fraction: float
    actuator_limit_V: float = Positive

    @model_validator(mode="after")
    def _controlled_within_retained(self) -> Control:
        if self.controlled_modes > self.retained_modes:
            raise ValueError(
                f"controlled_modes ({self.controlled_modes}) must not exceed "
                f"retained_modes ({self.retained_modes})"
            )
        return self


class Simulation(_Frozen):
    """Time-discretisation of the periodic solution (sec. 2.2)."""

    subintervals: int = Field(ge=4)
    cycles: int = Field(ge=1)


class Config(_Frozen):
    """The whole parameter file."""

    schema_version: Literal[1]
    geometry: Geometry
    links: Links
    materials: Materials
    joint_masses: JointMasses
    patches: tuple[Patch, ...] = Field(strict=False)  # a TOML array is a list; items stay strict
    operation: Operation
    model: Model
    control: Control
    simulation: Simulation

    @model_validator(mode="after")
    def _check_linkage_and_patches(self) -> Config:
        check_grashof(self)
        check_patches(self)
        return self

    # --- derived material facts: the one place each is computed -------------------
    def modulus(self, material: Material) -> float:
        """Modulus used in the stiffness for `material` (the `model.modulus` switch).

        ``effective``: ``E(1-mu)/((1+mu)(1-2mu))`` as in eq. (4) of the paper (1.2 E at
        mu = 0.25); ``uniaxial``: ``E``.
        """
        E, mu = material.youngs_modulus_Pa, material.poisson_ratio
        if self.model.modulus == "effective":
            return E * (1.0 - mu) / ((1.0 + mu) * (1.0 - 2.0 * mu))
        return E

    def e31(self, material: PiezoMaterial) -> float:
        """Stress/charge coefficient ``e31 = d31 * E`` with the uniaxial modulus (C/m^2)."""
        return material.d31_m_V * material.youngs_modulus_Pa

    def permittivity(self, material: PiezoMaterial) -> float:
        """Free permittivity ``xi33^T`` in F/m."""
        return material.relative_permittivity * self.materials.vacuum_permittivity_F_m

    def sensor_permittivity(self) -> float:
        """Denominator ``xi33^T - d31^2 E`` of eq. (4c) and of ``d_s`` (F/m)."""
        s = self.materials.sensor
        return self.permittivity(s) - s.d31_m_V**2 * s.youngs_modulus_Pa

    def sensor_modulus(self) -> float:
        """Stiffness modulus of the sensor layers, with the eq. (4c) term if switched on."""
        extra = 0.0
        if self.model.sensor_stiffening:
            extra = self.e31(self.materials.sensor) ** 2 / self.sensor_permittivity()
        return self.modulus(self.materials.sensor) + extra

    def patch_material(self, patch: Patch) -> PiezoMaterial:
        """The material of a patch's layers."""
        return self.materials.actuator if patch.kind == "actuator" else self.materials.sensor

    def patches_on(self, link: str, kind: str | None = None) -> tuple[Patch, ...]:
        """Patches on `link` (optionally of one kind), in file order."""
        return tuple(
            p for p in self.patches if p.link == link and (kind is None or p.kind == kind)
        )

    @property
    def actuators(self) -> tuple[Patch, ...]:
        """All actuator patches, in file order (the order of the voltage vector v_a)."""
        return tuple(p for p in self.patches if p.kind == "actuator")

    @property
    def sensors(self) -> tuple[Patch, ...]:
        """All sensor patches, in file order (the order of the output vector v_s)."""
        return tuple(p for p in self.patches if p.kind == "sensor")


@dataclass(frozen=True)
class Section:
    """Section properties of a uniform part of a link (per unit length).

    Attributes are mass per length ``rhoA``, rotary inertia per length ``rhoI``, axial
    stiffness ``EA`` and bending stiffness ``EI`` (with the modulus convention applied).
    """

    rhoA: float
    rhoI: float
    EA: float
    EI: float

    def __add__(self, other: Section) -> Section:
        return Section(
            self.rhoA + other.rhoA, self.rhoI + other.rhoI, self.EA + other.EA, self.EI + other.EI
        )


def beam_section(cfg: Config, link: str) -> Section:
    """Section of the bare link (rectangle ``width x thickness``)."""
    lk = cfg.links[link]
    m = cfg.materials.link
    A = lk.width * lk.thickness
    I = lk.width * lk.thickness**3 / 12.0
    rhoI = m.density_kg_m3 * I if cfg.model.rotary_inertia else 0.0
    E = cfg.modulus(m)
    return Section(m.density_kg_m3 * A, rhoI, E * A, E * I)


def layer_faces(cfg: Config, patch: Patch) -> tuple[float, float]:
    """Inner and outer face ``(y1, y2)`` of the upper layer of `patch`, from the beam mid-plane."""
    y1 = 0.5 * cfg.links[patch.link].thickness
    return y1, y1 + patch.layer_thickness


def patch_section(cfg: Config, patch: Patch) -> Section:
    """Section of a patch's layer pair alone (both layers, inertia about the beam mid-plane)."""
    y1, y2 = layer_faces(cfg, patch)
    b = patch.width
    A = 2.0 * b * (y2 - y1)
    I = 2.0 * b * (y2**3 - y1**3) / 3.0
    mat = cfg.patch_material(patch)
    E = cfg.modulus(mat) if patch.kind == "actuator" else cfg.sensor_modulus()
    rhoI = mat.density_kg_m3 * I if cfg.model.rotary_inertia else 0.0
    return Section(mat.density_kg_m3 * A, rhoI, E * A, E * I)


# --- validation rules ---------------------------------------------------------------
def check_grashof(cfg: Config) -> None:
    """Raise ValueError if the four-bar cannot be assembled or its crank cannot turn fully."""
    r1 = cfg.links.crank.length_mm
    r2 = cfg.links.coupler.length_mm
    r3 = cfg.links.follower.length_mm
    g = cfg.geometry.ground_length_mm
    lengths = {"crank": r1, "coupler": r2, "follower": r3, "ground": g}
    longest = max(lengths, key=lengths.get)
    if 2 * lengths[longest] >= sum(lengths.values()):
        raise ValueError(
            f"linkage cannot be assembled: the {longest} ({lengths[longest]} mm) is not "
            f"shorter than the sum of the other three links"
        )
    shortest = min(lengths, key=lengths.get)
    s, l = lengths[shortest], lengths[longest]
    if s + l > sum(lengths.values()) - s - l:
        raise ValueError(
            f"Grashof condition s + l <= p + q violated ({s} + {l} > "
            f"{sum(lengths.values()) - s - l} mm): no link can turn fully"
        )
    if shortest not in ("crank", "ground"):
        raise ValueError(
            f"the crank cannot turn fully: the shortest link is the {shortest} "
            f"({s} mm), not the crank ({r1} mm) or the ground ({g} mm)"
        )
    # With the ground shortest (double crank) the crank still must close the loop at
    # every angle: |AC| ranges over [g - r1, g + r1] when r1 > g, etc.
    dmin, dmax = abs(g - r1), g + r1
    if dmax > r2 + r3 or dmin < abs(r2 - r3):
        raise ValueError(
            "the crank cannot turn fully: |r2 - r3| <= |g - r1| and g + r1 <= r2 + r3 "
            "must hold"
        )


def check_patches(cfg: Config) -> None:
    """Raise ValueError if a patch sticks out of its link or overlaps another patch."""
    for i, p in enumerate(cfg.patches):
        lk = cfg.links[p.link]
        where = f"{field_location(('patches', i))} ({p.link} {p.kind})"
        if p.start < -1e-12 or p.end > lk.length + 1e-12:
            raise ValueError(
                f"{where}: spans {p.start / MM:g}..{p.end / MM:g} mm, outside the link "
                f"(0..{lk.length_mm:g} mm)"
            )
        if p.width_mm > lk.width_mm:
            raise ValueError(
                f"{where}: width {p.width_mm:g} mm exceeds the link width {lk.width_mm:g} mm"
            )
    for i, p in enumerate(cfg.patches):
        for j in range(i + 1, len(cfg.patches)):
            q = cfg.patches[j]
            if p.link == q.link and p.start < q.end - 1e-12 and q.start < p.end - 1e-12:
                raise ValueError(
                    f"{field_location(('patches', i))} and {field_location(('patches', j))} "
                    f"overlap on the {p.link} "
                    f"({p.start / MM:g}..{p.end / MM:g} mm and {q.start / MM:g}..{q.end / MM:g} mm)"
                )


# --- loading ------------------------------------------------------------------------
def default_config_path() -> Path:
    """Path of the embedded default parameter file (the paper's example)."""
    return Path(str(resources.files("native_model") / "data" / "paper_fourbar.toml"))


def field_location(parts) -> str:
    """A key path in the one form every error message uses: ``patches[0].poling``."""
    out = ""
    for part in parts:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _toml_text(value) -> str:
    """`value` as it would be written in the parameter file."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return repr(value)


#: One-line reasons for pydantic's type errors (its own wording says "input should be").
_TYPE_REASONS = {
    "float_type": "expected a number",
    "int_type": "expected an integer",
    "bool_type": "expected true or false",
    "string_type": "expected a string",
    "finite_number": "must be a finite number",
    "model_type": "expected a table",
    "tuple_type": "expected an array",
}


def _format_error(err: ValidationError) -> str:
    e = err.errors()[0]
    loc = field_location(e["loc"])
    msg = e["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    kind = e["type"]
    if kind == "extra_forbidden":
        return f"{loc}: unknown key"
    if kind == "missing":
        return f"{loc}: missing key"
    msg = _TYPE_REASONS.get(kind, msg if kind == "value_error" else msg[:1].lower() + msg[1:])
    got = e.get("input")
    tail = "" if isinstance(got, dict) or got is None or not loc else f" (got {_toml_text(got)})"
    return f"{loc}: {msg}{tail}" if loc else msg


def config_from_dict(data: dict) -> Config:
    """Validate a parsed parameter mapping; raise InputError naming the first bad key."""
    try:
        return Config.model_validate(data)
    except ValidationError as err:
        raise InputError(_format_error(err)) from None


def load_config(path: str | Path | None = None) -> Config:
    """Load and validate a parameter file (default: the paper's example).

    Raises
    ------
    InputError
        If the file is missing, not TOML, or any value is invalid.
    """
    if path is not None and not str(path):
        raise InputError("empty file name", "config")
    p = Path(path) if path is not None else default_config_path()
    if p.is_dir():
        raise InputError(f"{p} is a folder, not a parameter file", "config")
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read config {p}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{p}: not a text file (byte {exc.start} is not UTF-8); a parameter "
                         f"file is TOML", "config") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{p}: not valid TOML: {exc}") from None
    return config_from_dict(data)


def with_overrides(cfg: Config, **sections: dict) -> Config:
    """A copy of `cfg` with some keys replaced, e.g. ``operation={"crank_speed_rpm": 200}``.

    Re-validated, so the result obeys every rule of a loaded file.
    """
    data = cfg.model_dump()
    for section, values in sections.items():
        if isinstance(data.get(section), dict):
            data[section] = {**data[section], **values}
        else:
            data[section] = values
    return config_from_dict(data)


# --- what defines the model, what only the propagation --------------------------------
#: Keys of the parameter file (sections or ``section.key``) that are settings of the
#: propagation, not part of the model: the crank speed, the physical damping model and ratio,
#: the controller and the time discretisation. A model (``assembly.build_model``) built from
#: one configuration serves every configuration that differs from it in these keys only
#: (e.g. every point of a speed sweep); every other key defines the model (geometry, links
#: and their element counts, materials, joint masses, patches, ``operation.gravity``, the
#: model switches including ``model.geometric_stiffness``: its quasi-static strains are taken
#: at each propagation's own speed).
PROPAGATION_KEYS = ("operation.crank_speed_rpm", "model.damping", "model.damping_ratio", "control", "simulation")


def model_defining(cfg: Config) -> dict:
    """The model-defining part of `cfg`: its content without :data:`PROPAGATION_KEYS`."""
    data = cfg.model_dump()
    for key in PROPAGATION_KEYS:
        *head, last = key.split(".")
        node = data
        for part in head:
            node = node[part]
        del node[last]
    return data


def model_difference(a: Config, b: Config) -> tuple[str, str, str] | None:
    """The first key at which the model-defining parts of `a` and `b` differ, as
    ``(key, value in a, value in b)`` (key as :func:`field_location` writes it, values as in
    the parameter file); None if they define the same model."""
    def first(x, y, path):
        if isinstance(x, dict) and isinstance(y, dict):
            return next((d for k in x if (d := first(x[k], y.get(k), path + (k,))) is not None), None)
        if isinstance(x, (list, tuple)) and isinstance(y, (list, tuple)):
            if len(x) != len(y):
                return field_location(path), f"{len(x)} entries", f"{len(y)} entries"
            return next((d for i, (u, v) in enumerate(zip(x, y)) if (d := first(u, v, path + (i,))) is not None),
                        None)
        return None if x == y else (field_location(path), _toml_text(x), _toml_text(y))
    return first(model_defining(a), model_defining(b), ())
