"""Comparing a candidate bundle with the reference, quantity by quantity (``flexlink verify``).

Each quantity is compared as its :class:`~reference_bundle.spec.QuantitySpec` says, with its
tolerance; the candidate's DOF may be in its own order (``mesh.dof_names``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from native_model.errors import InputError
from reference_bundle.files import Bundle
from reference_bundle.spec import ASSEMBLY_ROUNDOFF, PARAMETER_RTOL, QUANTITIES, STAGES, QuantitySpec


@dataclass(frozen=True)
class Check:
    """The outcome of one compared quantity."""

    stage: str
    quantity: str
    error: float
    tolerance: float
    detail: str = ""

    @property
    def ok(self) -> bool:
        """True when the error is within the tolerance."""
        return bool(self.error <= self.tolerance)


def _flatten(obj, prefix=""):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _flatten(v, f"{prefix}{k}.")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _flatten(v, f"{prefix}{i}.")
    else:
        yield prefix[:-1], obj


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def compare_parameters(ref: dict, cand: dict, where: Path) -> Check:
    """Every parameter leaf of the reference, in the candidate: numbers to PARAMETER_RTOL."""
    got = dict(_flatten(cand))
    worst, detail = 0.0, ""
    for key, r in _flatten(ref):
        if key not in got:
            err, why = math.inf, f"{key} missing"
        else:
            c = got[key]
            if _is_number(r) and isinstance(c, str):
                raise InputError(f"{where}: field parameters.{key}: expected a number, got the "
                                 f"string {c!r}")
            if _is_number(r) and _is_number(c):
                err = abs(c - r) / abs(r) if r else abs(c)
                why = f"{key} = {c!r}, reference {r!r}"
            else:
                err, why = (0.0 if c == r else math.inf), f"{key} = {c!r}, reference {r!r}"
        if err > worst:
            worst, detail = err, why
    return Check("parameters", "parameters", worst, PARAMETER_RTOL, detail if worst > PARAMETER_RTOL else "")


def _check_names(ref: Bundle, cand: Bundle) -> np.ndarray:
    rm, cm = ref.meta["mesh"], cand.meta["mesh"]
    rn, cn = rm["dof_names"], cm["dof_names"]
    if sorted(rn) != sorted(cn) or len(set(cn)) != len(cn):
        missing = sorted(set(rn) - set(cn))[:3]
        extra = sorted(set(cn) - set(rn))[:3]
        raise InputError(f"{cand.path}: field mesh.dof_names: not a permutation of the reference's "
                         f"{len(rn)} names (missing {missing}, unexpected {extra}, or duplicates)")
    for key in ("actuator_names", "sensor_names"):
        if cm[key] != rm[key]:
            raise InputError(f"{cand.path}: field mesh.{key}: expected {rm[key]}, got {cm[key]}")
    return np.array([cn.index(n) for n in rn])


def _check_entry(name: str, ref: Bundle, cand: Bundle) -> None:
    re_ = ref.meta["quantities"][name]
    ce = cand.meta["quantities"].get(name)
    if ce is None:
        raise InputError(f"{cand.path}: field quantities.{name}: missing")
    if ce["shape"] != re_["shape"]:
        raise InputError(f"{cand.path}: field quantities.{name}.shape: expected {re_['shape']}, "
                         f"got {ce['shape']}")
    if ce["unit"] != re_["unit"]:
        raise InputError(f"{cand.path}: field quantities.{name}.unit: expected {re_['unit']!r}, "
                         f"got {ce['unit']!r}")
    if ce["dtype"] != re_["dtype"]:
        raise InputError(f"{cand.path}: field quantities.{name}.dtype: expected {re_['dtype']}, "
                         f"got {ce['dtype']}")


def reorder(spec: QuantitySpec, arr: np.ndarray, perm: np.ndarray) -> np.ndarray:
    """The candidate's array with its DOF axes in the reference's DOF order."""
    N = perm.shape[0]
    for axis, kind in spec.dof_axes:
        idx = perm if kind == "q" else np.concatenate([perm, perm + N])
        arr = np.take(arr, idx, axis=axis)
    return arr


def _scaled_error(diff: np.ndarray, ref: np.ndarray, scale_axes: tuple) -> float:
    """``max |diff| / scale`` with the reference's max-abs over `scale_axes` as the scale."""
    if diff.size == 0:
        return 0.0
    ax = tuple(scale_axes)
    scale = np.max(np.abs(ref), axis=ax, keepdims=True) if ax else np.abs(ref)
    num = np.max(np.abs(diff), axis=ax, keepdims=True) if ax else np.abs(diff)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(num == 0, 0.0, num / scale)
    return float(np.max(rel))


def _paired_error(c: np.ndarray, r: np.ndarray) -> float:
    worst = 0.0
    for ci, ri in zip(c, r):
        d = np.abs(ri[:, None] - ci[None, :])
        rows, cols = linear_sum_assignment(d)
        worst = max(worst, float(np.max(d[rows, cols] / np.abs(ri[rows]))))
    return worst


def _column_scale_error(c: np.ndarray, r: np.ndarray) -> float:
    """Each column of c (n, m, k) fitted to r by one complex factor, error over the norm."""
    num = np.einsum("nmk,nmk->nk", np.conj(c), r)
    den = np.einsum("nmk,nmk->nk", np.conj(c), c)
    with np.errstate(divide="ignore", invalid="ignore"):
        fac = np.where(den == 0, 0.0, num / den)
    return _scaled_error(c * fac[:, None, :] - r, r, (1, 2))


def _worst_entry(diff: np.ndarray) -> str:
    """Where the largest absolute difference sits (reference index order)."""
    if diff.ndim == 0:
        return ""
    return f"largest difference at index {[int(i) for i in np.unravel_index(np.argmax(np.abs(diff)), diff.shape)]}"


def compare_quantity(spec: QuantitySpec, ref: np.ndarray, cand: np.ndarray) -> Check:
    """One quantity's check (candidate already in the reference's DOF order)."""
    detail = ""
    if spec.compare == "paired":
        err = _paired_error(cand, ref)
    elif spec.compare == "column_scale":
        err = _column_scale_error(cand, ref)
    else:
        err = _scaled_error(cand - ref, ref, spec.scale_axes)
        detail = _worst_entry(cand - ref) if err > spec.rtol else ""
    return Check(spec.stage, spec.name, err, spec.rtol, detail)


def compare(ref: Bundle, cand: Bundle) -> list[Check]:
    """All checks in stage order; InputError when the candidate is structurally unusable."""
    perm = _check_names(ref, cand)
    checks = [compare_parameters(ref.meta["parameters"], cand.meta["parameters"], cand.path)]
    for stage in STAGES[1:]:
        for spec in QUANTITIES:
            if spec.stage != stage or spec.name not in ref.arrays:
                continue
            _check_entry(spec.name, ref, cand)
            c = reorder(spec, cand.arrays[spec.name], perm)
            checks.append(compare_quantity(spec, ref.arrays[spec.name], c))
    return checks


def conditioning_note(checks: list[Check]) -> str:
    """A hint when a stage after the assembly fails although the assembly agrees loosely."""
    first = first_failing_stage(checks)
    if first is None or STAGES.index(first) <= STAGES.index("assembly"):
        return ""
    worst = max((c.error for c in checks if c.stage == "assembly"), default=0.0)
    if worst <= ASSEMBLY_ROUNDOFF:
        return ""
    return (f"note: the assembled matrices differ by up to {worst:.1e} of their norm (more than "
            f"round-off, {ASSEMBLY_ROUNDOFF:.0e}); the modes, gains and responses amplify that "
            f"~1e4-1e5 times, so look at the assembly first")


def first_failing_stage(checks: list[Check]) -> str | None:
    """The first stage (in :data:`STAGES` order) with a disagreeing quantity, or None."""
    for stage in STAGES:
        if any(not c.ok for c in checks if c.stage == stage):
            return stage
    return None
