"""The run directory: its files, their names, and who reads and writes them.

One module per concern: ``layout`` (file names, status, metrics, the saved config and how a run is
re-run), ``checkpoint`` (checkpoints: written atomically, the latest found, loaded), ``trackers``
(experiment trackers: metrics.jsonl, TensorBoard, W&B).
Import-light: importing the package loads nothing.
"""
