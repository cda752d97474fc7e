"""Experiment files: typed schema, YAML loading with ``base:``, ``--set`` overrides, ``grid:`` expansion."""
