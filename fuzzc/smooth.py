"""Smooth inference (placeholder until the fast differentiable form lands)."""

from __future__ import annotations

from fuzzc import ir
from fuzzc.errors import FuzzcError


class SmoothInference:
    def __init__(self, system: ir.FuzzySystem, clamp: bool = True) -> None:
        raise FuzzcError("smooth mode is not available yet; use mode='exact'")
