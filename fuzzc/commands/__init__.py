"""The command layer: CLI command groups, each module with `register(app)`.

The only stage that may import every other one, `fuzzc.agents` included; it holds no logic the
Python API (`fuzzc.api`) lacks.
"""
