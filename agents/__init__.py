"""The agents stage, installed as `fuzzc.agents`: environments and controllers built on fuzzc.

envs holds the benchmark environments (registered with Gymnasium as `fuzzc/<Name>-v0`);
controller drives an environment with compiled rules alone. The folder sits at the top of the
repository; it installs under `fuzzc.` so it cannot collide with other distributions' `agents`.
Imports any stage of fuzzc except the command layer; fuzzc imports it only from the CLI.
"""
