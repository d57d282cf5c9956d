"""fuzzc: readable fuzzy rules compiled to differentiable PyTorch modules."""

__version__ = "0.1.0"
