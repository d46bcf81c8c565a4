"""Multi-stage jobs built from the CLI's own entry points (demo, benchmarks, cross-validation)."""
