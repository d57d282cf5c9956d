"""A tiny numpy canvas for `render_mode="rgb_array"`: filled shapes and thick lines, no pygame."""

from __future__ import annotations

import numpy as np

Color = tuple[int, int, int]


class Canvas:
    """An RGB image with y pointing up in world units mapped to pixels by `scale` and `origin`."""

    def __init__(
        self,
        width: int,
        height: int,
        scale: float,
        origin: tuple[float, float] = (0.0, 0.0),
        background: Color = (255, 255, 255),
    ) -> None:
        self.width = width
        self.height = height
        self.scale = scale
        self.origin = origin
        self.image = np.empty((height, width, 3), dtype=np.uint8)
        self.image[:] = background
        self._cols = np.arange(width)
        self._rows = np.arange(height)

    def to_pixels(self, x: float, y: float) -> tuple[float, float]:
        col = (x - self.origin[0]) * self.scale
        row = self.height - 1 - (y - self.origin[1]) * self.scale
        return col, row

    def _box(self, c0: float, r0: float, c1: float, r1: float) -> tuple[slice, slice] | None:
        lo_c, hi_c = max(int(np.floor(c0)), 0), min(int(np.ceil(c1)) + 1, self.width)
        lo_r, hi_r = max(int(np.floor(r0)), 0), min(int(np.ceil(r1)) + 1, self.height)
        if lo_c >= hi_c or lo_r >= hi_r:
            return None
        return slice(lo_r, hi_r), slice(lo_c, hi_c)

    def circle(self, x: float, y: float, radius: float, color: Color) -> None:
        c, r = self.to_pixels(x, y)
        rad = radius * self.scale
        box = self._box(c - rad, r - rad, c + rad, r + rad)
        if box is None:
            return
        rows, cols = self._rows[box[0], None], self._cols[None, box[1]]
        mask = (rows - r) ** 2 + (cols - c) ** 2 <= rad**2
        self.image[box][mask] = color

    def rectangle(self, x0: float, y0: float, x1: float, y1: float, color: Color) -> None:
        c0, r1 = self.to_pixels(x0, y0)
        c1, r0 = self.to_pixels(x1, y1)
        box = self._box(min(c0, c1), min(r0, r1), max(c0, c1), max(r0, r1))
        if box is not None:
            self.image[box] = color

    def line(self, x0: float, y0: float, x1: float, y1: float, width: float, color: Color) -> None:
        """A segment `width` world units thick."""
        c0, r0 = self.to_pixels(x0, y0)
        c1, r1 = self.to_pixels(x1, y1)
        half = max(width * self.scale / 2, 0.5)
        box = self._box(
            min(c0, c1) - half, min(r0, r1) - half, max(c0, c1) + half, max(r0, r1) + half
        )
        if box is None:
            return
        rows, cols = self._rows[box[0], None] - r0, self._cols[None, box[1]] - c0
        dc, dr = c1 - c0, r1 - r0
        length2 = dc * dc + dr * dr
        t = np.clip((cols * dc + rows * dr) / length2, 0.0, 1.0) if length2 > 0 else 0.0
        mask = (cols - t * dc) ** 2 + (rows - t * dr) ** 2 <= half**2
        self.image[box][mask] = color
