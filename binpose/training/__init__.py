"""Training: the loop, checkpoints, resume, DDP, metrics logs and multi-head runs.

Submodules are imported on use (torch inside), e.g.
``from binpose.training.checkpoint import load_checkpoint``.
"""
