"""Symbolic (CasADi) derivation of the KED beam-piezo element and its code generator.

Used only at derivation time (``flexlink codegen``) and by the tests; the runtime model
(:mod:`native_model.element`) imports the generated NumPy code, never CasADi.

Modules
-------
basis
    Shape functions of eq. (1) and exact Gauss--Legendre integration over symbolic spans.
derive
    The energy-derived oracle: T (eqs. 6-7) and W (eqs. 9-10, with the errata), Lagrange's
    equation (11) by symbolic differentiation, element equation (13) and sensor output (15).
appendix
    The named matrices of Appendix A and their composition into eq. (13), errata applied,
    with the printed variants kept for the erratum tests.
codegen
    Generation of the pure-NumPy module in :mod:`native_model._generated` and its check.
sample
    Random test elements fed identically to the oracle, the appendix form and the runtime.
bench
    A small timing helper for the runtime element API.
"""
