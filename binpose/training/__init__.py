"""Training: the loop, resume, DDP, metrics logs and multi-head runs.

Submodules are imported on use (torch inside). Checkpoints (saving, loading, the
``Checkpoint`` object) live in the core, :mod:`binpose.checkpoint`, so that inference
(the Predictor, the service) never imports training.
"""
