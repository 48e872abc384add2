"""Why a candidate disagrees: one-line diagnoses read from the pattern of the numbers.

``flexlink verify`` prints them under its table. Each looks only at the two bundles:

* :func:`term_diagnoses`: a failing matrix of the element or assembly stage whose difference
  from the reference is, to within its tolerance, plus or minus one of the reference's named
  terms (``element.Kbar[sensor_stiffening]``, ...) or a combination of two, names the term
  ("element.Kbar differs by exactly the sensor-stiffening term: your model omits eq. (4c)").
* :func:`damping_follows_stiffness`: a modal-damping ``C`` that differs only because ``K``
  does.
* :func:`sign_flip_diagnoses`: a quantity that agrees once one actuator's (or sensor's)
  channel is negated.
* :func:`permutation_diagnosis`: assembled (element) matrices that agree after a reordering
  of the DOF that ``mesh.dof_names`` (the stated local order) does not state.
* :func:`solver_diagnosis`: eigenvalues off by more than the assembly's difference can
  explain (the eigen-solver or its balancing), or by about that much (the assembly).
* :func:`normalisation_diagnosis`: gains off while the eigenvalues agree (the eigenvector
  scale).
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.optimize import linear_sum_assignment

from reference_bundle.compare import Check, compare_quantity, scaled_error
from reference_bundle.files import Bundle
from reference_bundle.spec import ASSEMBLY_ROUNDOFF, EIG_AMPLIFICATION, SPECS, TERM_TEXT

#: A fitted term coefficient within this of an integer is that integer: an exact omission
#: gives -1 to ~1e-10 (round-off of the rest of the matrix over the term's size).
COEFFICIENT_TOL = 1e-6
#: An eigenvalue error more than this factor above what the assembly's difference explains
#: (EIG_AMPLIFICATION times it) is not the assembly's: a measured amplification, so a
#: factor 10 keeps the two causes apart.
EXPLAIN_FACTOR = 10.0


def _fit(diff: np.ndarray, terms: list, ref: np.ndarray, axes: tuple, tol: float):
    """The coefficients of the columns of `terms` that best give `diff`, if the rest is
    within `tol` (the quantity's own error measure), else None."""
    T = np.stack([t.ravel() for t in terms], axis=1)
    coef = np.linalg.lstsq(T, diff.ravel(), rcond=None)[0]
    rest = diff - (T @ coef).reshape(diff.shape)
    err = scaled_error(rest, ref, axes)
    return (coef, err) if err <= tol else None


def explain_by_terms(diff: np.ndarray, ref: np.ndarray, terms: dict, axes: tuple, tol: float):
    """``((term, coefficient), ...)`` of one term or two that account for `diff`, or None.

    Single terms are tried first. Among the explanations, whole multiples of terms (an
    omitted, doubled or sign-flipped term) come before scalings, because terms can be
    proportional to each other (the sensor stiffening is a fixed fraction of the sensor
    layers' stiffness); then the smallest remaining error wins.
    """
    usable = {k: v for k, v in terms.items() if np.any(v)}
    for size in (1, 2):
        found = []
        for combo in itertools.combinations(sorted(usable), size):
            got = _fit(diff, [usable[k] for k in combo], ref, axes, tol)
            if got is not None:
                whole = all(_is_whole(c) for c in got[0])
                found.append((not whole, got[1], tuple(zip(combo, (float(c) for c in got[0])))))
        if found:
            return min(found)[2]
    return None


def _is_whole(c: float) -> bool:
    return abs(c - round(c)) <= COEFFICIENT_TOL * max(1.0, abs(c)) and round(c) != 0


def _coefficient_words(term: str, c: float) -> tuple[str, str]:
    """``(amount, verdict)``: how much of the term the difference is, and what that means."""
    label, what = TERM_TEXT[term]
    k = round(c)
    if not _is_whole(c):
        return f"{c:.4g} times the {label} term", f"scales {what} by {1 + c:.4g}"
    return {-1: (f"the {label} term", f"omits {what}"),
            1: (f"the {label} term", f"counts {what} twice"),
            -2: (f"twice the {label} term", f"has {what} with the opposite sign")}.get(
        k, (f"{k:d} times the {label} term", f"scales {what} by {1 + k:d}"))


def _join(items: list) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def term_diagnoses(ref: Bundle, aligned: dict, checks: list[Check]) -> tuple[list, set]:
    """One line per group of failing matrices that one explanation accounts for:
    ``(lines, names of the quantities explained)``."""
    groups = {}
    for c in checks:
        if c.stage not in ("element", "assembly") or not c.failed or c.quantity not in aligned:
            continue
        terms = {k.split("[", 1)[1][:-1]: v for k, v in ref.arrays.items()
                 if k.startswith(c.quantity + "[")}
        if not terms:
            continue
        spec, r = SPECS[c.quantity], ref.arrays[c.quantity]
        found = explain_by_terms(aligned[c.quantity] - r, r, terms, spec.scale_axes, spec.rtol)
        if found is not None:
            key = tuple((t, round(k, 6)) for t, k in found)
            groups.setdefault(key, []).append(c.quantity)
    lines = []
    for found, names in groups.items():
        words = [_coefficient_words(t, k) for t, k in found]
        verb = "differs" if len(names) == 1 else "differ"
        lines.append(f"{_join(names)} {verb} by exactly {_join([w[0] for w in words])}: your "
                     f"model {_join([w[1] for w in words])}")
    return lines, {q for names in groups.values() for q in names}


def damping_follows_stiffness(ref: Bundle, checks: list[Check], explained: set) -> list[str]:
    """Modal damping is built from M and K_structural: an unexplained C difference with a
    differing K and an agreeing M follows from K."""
    status = {c.quantity: c for c in checks}
    C, K, M = (status.get(f"assembly.{k}") for k in "CKM")
    if (ref.meta["settings"]["damping_model"] != "modal" or C is None or not C.failed
            or "assembly.C" in explained or K is None or not K.failed or M is None or not M.ok):
        return []
    return ["assembly.C follows the assembly.K difference: modal damping puts M Phi diag(2 zeta "
            "omega) Phi^T M from the frozen modes of M and K_structural into C; fix K first"]


def sign_flip_diagnoses(ref: Bundle, aligned: dict, checks: list[Check]) -> tuple[list, set]:
    """Quantities that agree once one channel (actuator or sensor) is negated, grouped:
    ``(lines, names of the quantities explained)``."""
    flips = {}
    for c in checks:
        spec = SPECS.get(c.quantity)
        if not c.failed or spec is None or not spec.channel_axis or c.quantity not in aligned:
            continue
        axis, kind = spec.channel_axis
        cand = aligned[c.quantity]
        for k in range(cand.shape[axis]):
            flipped = cand.copy()
            idx = [slice(None)] * cand.ndim
            idx[axis] = k
            flipped[tuple(idx)] *= -1.0
            if compare_quantity(spec, ref.arrays[c.quantity], flipped).ok:
                flips.setdefault((kind, k), []).append(c.quantity)
                break
    lines = []
    for (kind, k), names in flips.items():
        name = ref.meta["mesh"][f"{kind}_names"][k]
        verb = "agrees" if len(names) == 1 else "agree"
        lines.append(f"{_join(names)} {verb} once {kind} {k} ({name}) is negated: your {kind} "
                     f"sign convention is reversed for it (see conventions.piezo_signs)")
    return lines, {q for names in flips.values() for q in names}


def _row_signatures(a: np.ndarray) -> np.ndarray:
    """Per DOF, its row's entries at every angle, sorted (unchanged by any reordering of
    the columns): shape (N, n N)."""
    return np.swapaxes(np.sort(a, axis=2), 0, 1).reshape(a.shape[1], -1)


def _unstated_order(ref: Bundle, aligned: dict, failing: list) -> np.ndarray | None:
    """A reordering ``p`` (reference DOF i = candidate row p[i]) of the square DOF axes 1, 2
    that makes every one of the `failing` quantities agree, or None."""
    r, c = ref.arrays[failing[0]], aligned[failing[0]]
    sr, sc = _row_signatures(r), _row_signatures(c)
    cost = np.abs(sr[:, None, :] - sc[None, :, :]).max(axis=2)
    _, p = linear_sum_assignment(cost)
    if np.all(p == np.arange(len(p))):
        return None
    for name in failing:
        moved = np.take(np.take(aligned[name], p, axis=1), p, axis=2)
        if not compare_quantity(SPECS[name], ref.arrays[name], moved).ok:
            return None
    return p


#: The square matrices searched for an unstated DOF order, per stage: the quantities, where
#: the candidate's order is stated, and what to do about it.
_ORDERED = (
    (("assembly.M", "assembly.C", "assembly.K"), "mesh.dof_names",
     "list your DOF in mesh.dof_names in the order of your arrays"),
    (("element.Mbar", "element.Cbar", "element.Kbar"), "settings.element_state.local_dof_order",
     "write the element matrices in that local order"),
)


def permutation_diagnosis(ref: Bundle, aligned: dict, checks: list[Check]) -> list[str]:
    """Name an unstated DOF reordering when it makes the failing square matrices agree
    (global DOF at the assembly, local DOF at the element stage)."""
    lines = []
    for quantities, where, advice in _ORDERED:
        failing = [c.quantity for c in checks if c.failed and c.quantity in quantities]
        p = _unstated_order(ref, aligned, failing) if failing else None
        if p is None:
            continue
        names = (ref.meta["mesh"]["dof_names"] if where == "mesh.dof_names"
                 else ref.meta["settings"]["element_state"]["local_dof_order"])
        wrong = [i for i in range(len(p)) if p[i] != i]
        examples = "; ".join(f"the row you name {names[p[i]]} holds {names[i]}" for i in wrong[:2])
        more = f" (and {len(wrong) - 2} more)" if len(wrong) > 2 else ""
        lines.append(f"{_join(failing)} agree after reordering {len(wrong)} DOF that {where} "
                     f"does not state: {examples}{more}; {advice}")
    return lines


def _worst(checks: list[Check], stage: str) -> float | None:
    errs = [c.error for c in checks if c.stage == stage and c.provided]
    return max(errs) if errs else None


def solver_diagnosis(checks: list[Check]) -> list[str]:
    """Eigenvalues off by more than the assembly's difference explains (the solver) or by
    about that much (the assembly); later stages off on an assembly above round-off."""
    asm = _worst(checks, "assembly")
    eig_bad = [c.stage for c in checks if c.failed and c.stage in ("frozen_modes", "complex_modes")]
    if asm is None:
        return [f"{eig_bad[0]} is off and the assembly stage is not provided: give it too, so "
                f"that a model difference can be told from a solver one"] if eig_bad else []
    if any(c.failed for c in checks if c.stage == "assembly"):
        return []
    lines = []
    for stage, how in (("frozen_modes", "a symmetric-definite solver (eigh(K, M))"),
                       ("complex_modes", "a balancing solver (eig(-A^-1 B), LAPACK geev) or "
                                         "DOF-scaled matrices; unbalanced QZ on (B, A) misses "
                                         "the eigenvalues by up to 1.5e-6")):
        bad = [c for c in checks if c.stage == stage and c.failed]
        if not bad:
            continue
        err = max(c.error for c in bad)
        if err > EXPLAIN_FACTOR * EIG_AMPLIFICATION * max(asm, ASSEMBLY_ROUNDOFF):
            lines.append(f"{stage} is off by {err:.1e} while your assembled matrices agree to "
                         f"{asm:.1e}, which moves the eigenvalues by at most ~"
                         f"{EIG_AMPLIFICATION * max(asm, ASSEMBLY_ROUNDOFF):.0e}: the eigen-solver "
                         f"is the cause, not the model; use {how}")
        else:
            lines.append(f"{stage} is off by {err:.1e} and your assembled matrices differ by "
                         f"{asm:.1e} of their norm (round-off is {ASSEMBLY_ROUNDOFF:.0e}); the "
                         f"modes amplify that ~{EIG_AMPLIFICATION:.0e} times, so look at the "
                         f"assembly first")
    later = [c for c in checks if c.failed and c.stage in ("controller", "responses")]
    if not lines and later and asm > ASSEMBLY_ROUNDOFF:
        lines.append(f"{later[0].stage} is off while your assembled matrices differ by {asm:.1e} "
                     f"of their norm (round-off is {ASSEMBLY_ROUNDOFF:.0e}); the gains and "
                     f"responses amplify that ~1e4-1e5 times, so look at the assembly first")
    return lines


def normalisation_diagnosis(checks: list[Check], explained: set) -> list[str]:
    """Gains off while the complex eigenvalues agree: the eigenvector scale."""
    eig = [c for c in checks if c.quantity == "complex_modes.eigenvalues" and c.provided]
    bad = [c.quantity for c in checks if c.stage == "controller" and c.failed
           and c.quantity not in explained]
    if not eig or not eig[0].ok or not bad:
        return []
    return [f"{_join(bad)} off while the eigenvalues agree: check the eigenvector "
            f"normalisation (conventions.controller_gains). The gains do not depend on each "
            f"eigenvector's phase but do depend on its scale (the least-squares weighting): "
            f"displacement part of unit norm, largest entry real positive, a_r = 1"]


def diagnoses(ref: Bundle, aligned: dict, checks: list[Check]) -> list[str]:
    """Every diagnosis that the numbers support, most specific first.

    Parameters
    ----------
    ref : Bundle
        The reference (its term arrays are the candidate explanations).
    aligned : dict
        The candidate's arrays in the reference's DOF order (:func:`~reference_bundle.compare.align`).
    checks : list of Check
        From :func:`~reference_bundle.compare.compare`.
    """
    terms, by_terms = term_diagnoses(ref, aligned, checks)
    flips, by_flips = sign_flip_diagnoses(ref, aligned, checks)
    return (terms + damping_follows_stiffness(ref, checks, by_terms)
            + permutation_diagnosis(ref, aligned, checks) + flips + solver_diagnosis(checks)
            + normalisation_diagnosis(checks, by_flips))
