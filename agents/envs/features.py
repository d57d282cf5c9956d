"""Named features as a matrix: what a fuzzy module or an agent batches over.

A single environment's `info["features"]` maps names to floats; a Gymnasium vector
environment's maps names to arrays of one value per sub-environment. Both become an
(N, len(names)) float32 matrix, columns in the order asked for (a system's input order).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np


def feature_matrix(features: Mapping[str, object], names: Sequence[str]) -> np.ndarray:
    missing = [name for name in names if name not in features]
    if missing:
        raise KeyError(f"no feature(s) {', '.join(missing)}; have {', '.join(features)}")
    columns = [np.atleast_1d(np.asarray(features[name], dtype=np.float32)) for name in names]
    return np.stack(columns, axis=1)
