"""Cross-check of the native model against Exudyn, and the ``flexlink`` command line."""
