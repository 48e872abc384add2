# GENERATED FILE -- do not edit. Written by `flexlink codegen`
# (native_model/symbolic/codegen.py) from native_model/symbolic/appendix.py
# with CasADi 3.8.2. Regenerate with `flexlink codegen`; check with
# `flexlink codegen --check`.
"""Generated code of the element (see ``manifest.json``); do not edit."""
