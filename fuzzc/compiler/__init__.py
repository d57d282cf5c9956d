"""The compiler: a checked IR in, a differentiable `torch.nn.Module` (`FuzzyModule`) out.

membership and norms are the elementwise operations; expression evaluates formulas;
parameters stores and maps term and rule parameters; inference is the exact engine (fuzzylite's
semantics) and smooth the fast log-space one; compile builds the module from either, and saves
and loads artifacts (serialize: IR as plain data). Imports the language, never learning.
"""
