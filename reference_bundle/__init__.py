"""The reference bundle: a model's every stage at stated states, for other implementations.

:mod:`~reference_bundle.spec` is the format (stages, quantities, tolerances),
:mod:`~reference_bundle.files` writes, reads and validates the two files,
:mod:`~reference_bundle.compare` checks a candidate against a reference. None of them needs
the model; the paper example's bundle is computed by :mod:`native_model.reference_export`.
"""
