"""Version counters that stay true after fused optimiser steps.

A compiled module caches what depends only on its parameters (the stacked plan, the one-row
plan, mapped rule weights) and keys the cache on the parameters' version counters, which every
in-place operation bumps. Fused optimiser kernels (`torch.optim.Adam(fused=True)`, SGD, AdamW)
write the parameters without bumping them (torch 2.13), so a module stepped by one kept acting
on its old parameters wherever no graph was built: rollouts, evaluation, `fuzzc run` of a module
in memory. One global post-step hook bumps the counters of what a fused optimiser stepped; other
optimisers bump them themselves and are left alone.
"""

from __future__ import annotations

from typing import Any

import torch
from torch.optim.optimizer import register_optimizer_step_post_hook

_HANDLE: Any = None


def _bump_after_fused_step(optimizer: torch.optim.Optimizer, args: Any, kwargs: Any) -> None:
    stepped = [
        p
        for group in optimizer.param_groups
        if group.get("fused")
        for p in group["params"]
        if p.grad is not None
    ]
    if stepped:
        torch.autograd.graph.increment_version(stepped)


def install() -> None:
    """Register the hook once per process (idempotent)."""
    global _HANDLE
    if _HANDLE is None:
        _HANDLE = register_optimizer_step_post_hook(_bump_after_fused_step)
