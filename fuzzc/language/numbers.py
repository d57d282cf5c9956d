"""Numbers as every fuzzc format writes them, and nothing Python's `float()` accepts besides.

`float()` reads `1_0` as 10, `١٢` (Arabic-Indic digits) as 12 and ` 3 ` as 3: none of these is a
number in .fz, FLL, FIS or FCL, and a typo must not become a value. The syntax is the one
docs/language.md documents: ASCII digits, an optional sign, fraction and exponent (`1`, `-2.5`,
`.5`, `1e-3`), and `inf`, `infinity`, `nan` in any case.
"""

from __future__ import annotations

import math
import re

NUMBER = re.compile(
    r"[+-]?(?:(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|(?i:inf(?:inity)?|nan))"
)


def parse_number(text: str) -> float:
    """`text` as a float; ValueError (naming it) for anything but the documented syntax.

    NaN is always the one positive quiet NaN, so that equal texts give equal bits."""
    if not NUMBER.fullmatch(text):
        raise ValueError(f"not a number: {text[:40]!r}")
    value = float(text)
    return math.nan if math.isnan(value) else value
