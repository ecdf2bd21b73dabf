"""The type of JSON payloads, shared by the modules that read or write them."""

from __future__ import annotations

from typing import Any

__all__ = ["JsonDict"]

JsonDict = dict[str, Any]
"""A JSON object: str keys, JSON values (dict, list, str, int, float, bool, None) of a
shape that is not fixed (metrics, metadata, report payloads)."""
