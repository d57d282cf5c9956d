"""Data for the ANFIS Mackey-Glass benchmark (Jang 1993, example 3).

The series solves the delay equation dx/dt = 0.2 x(t - tau) / (1 + x(t - tau)^10) - 0.1 x(t),
tau = 17, x(0) = 1.2, x(t) = 0 before the start, the way Jang's own generator does (his C
program of 1992, whose output is the paper's data and MATLAB's `mgdata.dat`): fourth-order
Runge-Kutta with step 0.1, the delayed value held for the whole step and read from a ring of
the last 170 computed steps (so it trails by 16.9 time units), sampled at whole time units.
The series is chaotic: another integrator with the same equation (delayed values interpolated
within the step, say) follows another trajectory after a few hundred time units, and its
train and test halves are not those of the paper.

Rows: x(t-18), x(t-12), x(t-6), x(t) -> x(t+6) for t = 118 ... 1117; the first 500 train, the
last 500 test.

    python examples/mackey_glass/make_data.py [OUT_DIR]     # writes train.csv and test.csv
"""

from __future__ import annotations

import sys
from pathlib import Path

HEADER = ["x_18", "x_12", "x_6", "x_0", "next"]


def series(
    length: int = 1200, tau: float = 17.0, step: float = 0.1, x0: float = 1.2
) -> list[float]:
    """x(0), x(1), ... x(length) at whole time units."""

    def slope(now: float, delayed: float) -> float:
        return 0.2 * delayed / (1 + delayed**10) - 0.1 * now

    ring = [0.0] * int(tau / step)  # the delayed values; zero before the start
    per_unit = round(1 / step)
    x, samples, slot = x0, [x0], 0
    for i in range(1, length * per_unit + 1):
        delayed = ring[slot]
        k1 = step * slope(x, delayed)
        k2 = step * slope(x + 0.5 * k1, delayed)
        k3 = step * slope(x + 0.5 * k2, delayed)
        k4 = step * slope(x + k3, delayed)
        x = x + k1 / 6 + k2 / 3 + k3 / 3 + k4 / 6
        ring[slot] = x
        slot = (slot + 1) % len(ring)
        if i % per_unit == 0:
            samples.append(x)
    return samples


def rows() -> tuple[list[list[float]], list[list[float]]]:
    """(training rows, test rows), 500 each."""
    x = series()
    table = [[x[t - 18], x[t - 12], x[t - 6], x[t], x[t + 6]] for t in range(118, 1118)]
    return table[:500], table[500:]


def write_csv(path: Path, table: list[list[float]]) -> None:
    lines = [",".join(HEADER), *(",".join(repr(v) for v in row) for row in table)]
    path.write_text("\n".join(lines) + "\n")


def main(out_dir: str = ".") -> None:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    train, test = rows()
    write_csv(out / "train.csv", train)
    write_csv(out / "test.csv", test)


if __name__ == "__main__":
    main(*sys.argv[1:2])
