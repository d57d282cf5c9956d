"""feature_matrix: single-env dicts of floats and vector-env dicts of arrays."""

from __future__ import annotations

import numpy as np
import pytest

from fuzzc.agents.envs.features import feature_matrix


def test_single_environment_features_become_one_row_in_the_order_asked() -> None:
    x = feature_matrix({"a": 1.0, "b": 2.0, "c": 3.0}, ("c", "a"))
    assert x.dtype == np.float32 and x.tolist() == [[3.0, 1.0]]


def test_vector_environment_features_become_one_row_per_sub_environment() -> None:
    x = feature_matrix({"a": np.array([1.0, 2.0]), "b": np.array([5.0, 6.0])}, ("a", "b"))
    assert x.tolist() == [[1.0, 5.0], [2.0, 6.0]]


def test_missing_feature_is_named() -> None:
    with pytest.raises(KeyError, match="speed"):
        feature_matrix({"a": 1.0}, ("a", "speed"))
