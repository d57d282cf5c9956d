"""Importing fuzzc.agents.envs registers every environment and stays cheap; the catalog is
import-free."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym

from fuzzc.environments import ACTIONS, ENV_IDS, FEATURES, METRICS

ROOT = Path(__file__).resolve().parents[3]


def test_every_catalogued_environment_is_registered() -> None:
    assert set(ENV_IDS) == set(ACTIONS) == set(METRICS)
    for env_id in ENV_IDS:
        assert env_id in gym.registry
        assert env_id.startswith("fuzzc/")


def test_importing_the_package_imports_no_environment() -> None:
    code = (
        "import sys, fuzzc.agents.envs; "
        "loaded = [m for m in sys.modules "
        "if m.startswith('fuzzc.agents.envs.') or m == 'highway_env']; "
        "assert sorted(loaded) == ['fuzzc.agents.envs.shifts'], loaded"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_catalog_imports_neither_gymnasium_nor_numpy() -> None:
    code = (
        "import importlib.util, sys; "
        "spec = importlib.util.spec_from_file_location('catalog', 'fuzzc/environments.py'); "
        "module = importlib.util.module_from_spec(spec); spec.loader.exec_module(module); "
        "assert 'gymnasium' not in sys.modules and 'numpy' not in sys.modules; "
        "assert module.FEATURES['fuzzc/DriftPendulum-v0'][:2] == ('angle', 'angular_velocity')"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_feature_names_are_unique_identifiers() -> None:
    for env_id, names in FEATURES.items():
        assert len(set(names)) == len(names), env_id
        assert all(name.isidentifier() for name in names)
