"""Analyses of compiled rule systems, above the compiler stage.

- `explain`: why a system gave its outputs for one input: memberships, rules that fired with
  their strength, text and line, each rule's share of each output, defaults, safety constraints
  that acted (`fuzzc explain`); `report` renders such explanations as one self-contained HTML page.
- `verify`: sound bounds on what a system can output, and proofs or counterexamples of its safety
  and monotonicity properties (`fuzzc verify`).
"""
