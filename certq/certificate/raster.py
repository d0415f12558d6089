"""What the figures draw of a set of cells: the plane of the first two states as an image.

A uniform grid is drawn cell for cell. A partition's leaves have several sizes, so its plane
is drawn on a uniform image of pixels: the base grid refined as far as its finest leaves, or
to about PIXELS pixels an axis. A pixel shows the leaf that holds its centre, so leaves wider
than a pixel are drawn at their size and shape; in the projection of :func:`plane` a leaf
paints every pixel whose centre it holds (at least the pixel of its lower corner).
"""

from __future__ import annotations

import numpy as np

from certq.abstraction import Grid, Partition

PIXELS = 1024
"""About the most pixels an axis of a partition's image has."""


def image_grid(cells: Grid | Partition) -> Grid:
    """The uniform grid of an image's pixels: the grid itself, or a partition's base grid
    refined per axis 2^l times, l the finest leaf level along it (at most about PIXELS)."""
    if isinstance(cells, Grid):
        return cells
    base = cells.base
    finest = cells.levels[cells.leaf_nodes].max(axis=0).astype(int)
    counts = []
    for k, count in enumerate(base.shape):
        room = max(0, int(np.floor(np.log2(max(1.0, PIXELS / count)))))
        counts.append(count << min(int(finest[k]), room))
    return Grid(base.lo, base.hi, counts)


def slice_ids(cells: Grid | Partition) -> tuple[np.ndarray, np.ndarray]:
    """Cell ids of the drawn plane shaped (K_y, K_x) for imshow (one row for a 1-D state),
    and the point of the other states it is drawn at (their middle cell's centre)."""
    pixels = image_grid(cells)
    shape = pixels.shape
    centre = np.array([c[s // 2] for c, s in zip(pixels.centres, shape)])
    if len(shape) == 1:
        points = pixels.centres[0][:, None]
        rows = 1
    else:
        xs, ys = np.meshgrid(pixels.centres[0], pixels.centres[1], indexing="xy")
        points = np.tile(centre, (xs.size, 1))
        points[:, 0], points[:, 1] = xs.reshape(-1), ys.reshape(-1)
        rows = shape[1]
    return cells.cell_of(points).reshape(rows, -1), centre[2:]


def plane(cells: Grid | Partition, mask: np.ndarray) -> np.ndarray:
    """(K_y, K_x) bool: some cell of ``mask`` lies over the pixel, for some value of the other
    states (the projection onto the first two)."""
    mask = np.asarray(mask, bool)
    if isinstance(cells, Grid):
        won = mask.reshape(cells.shape)
        return won.reshape(won.shape[:2] + (-1,)).any(axis=2).T
    pixels = image_grid(cells)
    lo, hi = cells.bounds(np.flatnonzero(mask))
    first, last = [], []
    for k in range(2):
        c, e = pixels.centres[k], pixels.edges[k]
        f = np.searchsorted(c, lo[:, k], side="left")
        top = np.searchsorted(c, hi[:, k], side="left") - 1
        top = np.where(hi[:, k] == cells.hi[k], c.size - 1, top)
        corner = np.clip(np.searchsorted(e, lo[:, k], side="right") - 1, 0, c.size - 1)
        empty = top < f
        first.append(np.where(empty, corner, f))
        last.append(np.where(empty, corner, top))
    kx, ky = pixels.shape[0], pixels.shape[1]
    marks = np.zeros((kx + 1, ky + 1), np.int64)
    for di, dj, sign in ((0, 0, 1), (1, 0, -1), (0, 1, -1), (1, 1, 1)):
        i = last[0] + 1 if di else first[0]
        j = last[1] + 1 if dj else first[1]
        np.add.at(marks, (i, j), sign)
    covered = marks.cumsum(axis=0).cumsum(axis=1)[:kx, :ky] > 0
    return covered.T
