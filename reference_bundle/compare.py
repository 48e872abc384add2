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
from reference_bundle.spec import PARAMETER_RTOL, QUANTITIES, SPECS, STAGES, QuantitySpec


@dataclass(frozen=True)
class Check:
    """The outcome of one quantity: compared (error, tolerance) or not provided.

    ``error`` is NaN when the candidate does not provide the quantity.
    """

    stage: str
    quantity: str
    error: float
    tolerance: float
    detail: str = ""

    @property
    def provided(self) -> bool:
        """True when the candidate gives the quantity (or every term of it)."""
        return not math.isnan(self.error)

    @property
    def ok(self) -> bool:
        """True when provided and within the tolerance."""
        return bool(self.error <= self.tolerance)

    @property
    def failed(self) -> bool:
        """True when provided and outside the tolerance."""
        return self.provided and not self.ok

    @property
    def status(self) -> str:
        """``ok``, ``FAIL`` or ``not provided``."""
        return "not provided" if not self.provided else "ok" if self.ok else "FAIL"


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
    re_, ce = ref.meta["quantities"][name], cand.meta["quantities"][name]
    for key in ("shape", "unit", "dtype"):
        if ce[key] != re_[key]:
            want, got = (repr(re_[key]), repr(ce[key])) if key == "unit" else (re_[key], ce[key])
            raise InputError(f"{cand.path}: field quantities.{name}.{key}: expected {want}, "
                             f"got {got}")


def reorder(spec: QuantitySpec, arr: np.ndarray, perm: np.ndarray) -> np.ndarray:
    """The candidate's array with its DOF axes in the reference's DOF order."""
    N = perm.shape[0]
    for axis, kind in spec.dof_axes:
        idx = perm if kind == "q" else np.concatenate([perm, perm + N])
        arr = np.take(arr, idx, axis=axis)
    return arr


def scaled_error(diff: np.ndarray, ref: np.ndarray, scale_axes: tuple) -> float:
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
    return scaled_error(c * fac[:, None, :] - r, r, (1, 2))


def _worst_entry(diff: np.ndarray) -> str:
    """Where the largest absolute difference sits (reference index order)."""
    if diff.ndim == 0:
        return ""
    return f"largest difference at index {[int(i) for i in np.unravel_index(np.argmax(np.abs(diff)), diff.shape)]}"


def compare_quantity(spec: QuantitySpec, ref: np.ndarray, cand: np.ndarray,
                     scale: np.ndarray | None = None) -> Check:
    """One quantity's check (candidate already in the reference's DOF order).

    `scale` is the array whose max-abs sets the error scale (default `ref`; for a term, the
    whole quantity it is part of).
    """
    detail = ""
    if spec.compare == "paired":
        err = _paired_error(cand, ref)
    elif spec.compare == "column_scale":
        err = _column_scale_error(cand, ref)
    else:
        diff = cand - ref
        err = scaled_error(diff, ref if scale is None else scale, spec.scale_axes)
        if err > spec.rtol:
            detail = (_worst_entry(diff) if np.any(cand) else
                      "all zeros: leave a quantity out to mark it not provided")
    return Check(spec.stage, spec.name, err, spec.rtol, detail)


def _given_terms(ref: Bundle, cand: Bundle, whole: str) -> list:
    return [q.name for q in QUANTITIES if q.part_of == whole and q.name in ref.arrays
            and q.name in cand.arrays]


def align(ref: Bundle, cand: Bundle) -> dict:
    """The candidate's arrays in the reference's DOF order, with the sum of a split quantity
    derived from its terms when the candidate gives every term but not the sum. Quantities
    the reference does not hold are left out (nothing to compare them with).

    Raises InputError when the names or a quantity's shape, unit or dtype do not fit.
    """
    perm = _check_names(ref, cand)
    unknown = sorted(set(cand.arrays) - set(SPECS))
    if unknown:
        raise InputError(f"{cand.path}: field quantities.{unknown[0]}: not a quantity of the "
                         f"format (a misspelt name would read as not provided)")
    out = {}
    for name in set(cand.arrays) & set(ref.arrays):
        _check_entry(name, ref, cand)
        out[name] = reorder(SPECS[name], cand.arrays[name], perm)
    for whole in {q.part_of for q in QUANTITIES if q.part_of}:
        terms = [q.name for q in QUANTITIES if q.part_of == whole and q.name in ref.arrays]
        if whole not in out and terms and all(t in out for t in terms):
            out[whole] = sum(out[t] for t in terms)
    return out


def compare(ref: Bundle, cand: Bundle, aligned: dict | None = None) -> list[Check]:
    """All checks in stage order, ``not provided`` for what the candidate leaves out.

    Terms of a split quantity are listed only when the candidate gives at least one term of
    it. InputError when the candidate is structurally unusable.
    """
    aligned = align(ref, cand) if aligned is None else aligned
    checks = [compare_parameters(ref.meta["parameters"], cand.meta["parameters"], cand.path)]
    for stage in STAGES[1:]:
        for spec in QUANTITIES:
            if spec.stage != stage or spec.name not in ref.arrays:
                continue
            if spec.part_of and not _given_terms(ref, cand, spec.part_of):
                continue
            if spec.name not in aligned:
                given = _given_terms(ref, cand, spec.name)
                detail = f"only {len(given)} of its terms given" if given else ""
                checks.append(Check(stage, spec.name, math.nan, spec.rtol, detail))
                continue
            scale = ref.arrays[spec.part_of] if spec.part_of else None
            c = compare_quantity(spec, ref.arrays[spec.name], aligned[spec.name], scale)
            if spec.name not in cand.arrays:
                c = Check(c.stage, c.quantity, c.error, c.tolerance,
                          ("sum of your terms; " + c.detail).rstrip("; "))
            checks.append(c)
    return checks


def first_failing_stage(checks: list[Check]) -> str | None:
    """The first stage (in :data:`STAGES` order) with a disagreeing quantity, or None."""
    for stage in STAGES:
        if any(c.failed for c in checks if c.stage == stage):
            return stage
    return None


def missing_required(checks: list[Check], required) -> list[str]:
    """The required stages (or quantities) the candidate does not provide.

    A stage counts as present when at least one of its quantities is provided; a quantity
    named on its own must be provided.
    """
    out = []
    for r in required:
        if r in STAGES:
            if not any(c.provided for c in checks if c.stage == r):
                out.append(r)
        elif not any(c.provided for c in checks if c.quantity == r):
            out.append(r)
    return out


def summary_counts(checks: list[Check]) -> dict:
    """``provided``, ``agreeing`` and ``not_provided`` counts of the checks."""
    return {"provided": sum(c.provided for c in checks), "agreeing": sum(c.ok for c in checks),
            "not_provided": sum(not c.provided for c in checks)}
