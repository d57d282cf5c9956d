"""The premise step size over a fit: a cosine schedule, or Jang's step-size rule.

- `cosine_lr`: from `lr` at the first epoch down to `lr * lr_final` at the last epoch of the
  budget; a function of the epoch alone.
- `StepSizeRule` (Jang 1993, ANFIS, section V): the step grows by 10% after four consecutive
  reductions of the training error and shrinks by 10% after two consecutive combinations of
  one increase and one reduction (the error oscillating: the step is too long). A change is
  followed by four epochs in which the rule does not fire again, so that one run of
  reductions counts once. Its state is a function of the training errors seen so far, which a
  checkpoint's history holds: a resumed fit rebuilds it by replaying them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

GROW = 1.1
SHRINK = 0.9
WINDOW = 4  # changes of the error the rule looks at


def cosine_lr(lr: float, lr_final: float, epochs: int, epoch: int) -> float:
    """Cosine from lr (epoch 0) to lr * lr_final (the last epoch of the budget)."""
    progress = epoch / max(epochs - 1, 1)
    return lr * (lr_final + (1 - lr_final) * 0.5 * (1 + math.cos(math.pi * progress)))


class StepSizeRule:
    """Jang's step-size rule on the training error after each epoch (see the module doc)."""

    def __init__(self, lr: float, errors: Iterable[float] = ()) -> None:
        self.lr = lr
        self._recent: list[float] = []
        self._quiet = 0  # epochs the rule stays silent after a change
        for error in errors:
            self.update(error)

    def update(self, error: float) -> float:
        """Take the training error of the epoch just run; return the step for the next one."""
        self._recent = [*self._recent[-WINDOW:], error]
        if self._quiet:
            self._quiet -= 1
        elif len(self._recent) == WINDOW + 1:
            changes = [b - a for a, b in zip(self._recent, self._recent[1:], strict=False)]
            if all(c < 0 for c in changes):
                self.lr *= GROW
                self._quiet = WINDOW - 1
            elif all(a * b < 0 for a, b in zip(changes, changes[1:], strict=False)):
                self.lr *= SHRINK
                self._quiet = WINDOW - 1
        return self.lr
