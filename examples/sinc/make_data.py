"""Data for the ANFIS sinc benchmark (Jang 1993, example 1): z = sinc(x) * sinc(y).

Training: the 121 points of an 11 x 11 grid on [-10, 10]^2 (step 2), as in the paper.
Test: a 40 x 40 grid of cell midpoints (step 0.5, from -9.75), none of which is a training point,
so the test error measures interpolation between the training points.

    python examples/sinc/make_data.py [OUT_DIR]     # writes train.csv and test.csv (x,y,z)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def sinc(x: np.ndarray) -> np.ndarray:
    """sin(x) / x with its limit 1 at 0 (unnormalised, unlike numpy's sinc)."""
    return np.sinc(x / np.pi)


def grid(points: np.ndarray) -> np.ndarray:
    """Rows (x, y, z) over the product grid points x points."""
    x, y = np.meshgrid(points, points, indexing="ij")
    x, y = x.ravel(), y.ravel()
    return np.column_stack([x, y, sinc(x) * sinc(y)])


def training_grid() -> np.ndarray:
    return grid(np.linspace(-10.0, 10.0, 11))


def test_grid() -> np.ndarray:
    return grid(np.arange(-9.75, 10.0, 0.5))


def write_csv(path: Path, rows: np.ndarray) -> None:
    # repr-precision floats so the files reproduce the function exactly.
    lines = ["x,y,z", *(",".join(repr(float(v)) for v in row) for row in rows)]
    path.write_text("\n".join(lines) + "\n")


def main(out_dir: str = ".") -> None:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "train.csv", training_grid())
    write_csv(out / "test.csv", test_grid())


if __name__ == "__main__":
    main(*sys.argv[1:2])
