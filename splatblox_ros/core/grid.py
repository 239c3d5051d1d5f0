"""A 2D metric grid on the ground plane: the shared shape of ESDF slices and costmaps.

``data[row, col]``: row index follows +y, column index follows +x. ``origin`` is the (x, y) of the
centre of cell (0, 0) in the grid's frame, ``resolution`` the cell size in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splatblox_ros.core.checks import check_range


@dataclass
class Grid2D:
    """A metric grid of values.

    Attributes:
        data: [rows, cols] array (float32 distances in metres, NaN unknown, for an ESDF).
        origin: (x, y) of cell (0, 0)'s centre [m].
        resolution: cell size [m].
        z: height of the slice [m] (ESDF slices), 0 where it does not apply.
    """

    data: np.ndarray
    origin: tuple[float, float]
    resolution: float
    z: float = 0.0

    def __post_init__(self) -> None:
        if self.data.ndim != 2:
            raise ValueError(f"grid data must be 2D, got shape {self.data.shape}")
        check_range("resolution", self.resolution, 0, lo_open=True, unit="m", hint="grid cell size")
        self.origin = (float(self.origin[0]), float(self.origin[1]))

    @classmethod
    def centred(cls, centre_xy, size_x: float, size_y: float, resolution: float, fill=np.nan, dtype=np.float32, z: float = 0.0) -> Grid2D:
        """A grid of ``size_x`` x ``size_y`` metres centred on ``centre_xy``, snapped to the cell lattice."""
        cols = int(round(size_x / resolution))
        rows = int(round(size_y / resolution))
        ox = np.floor(centre_xy[0] / resolution - cols / 2.0) * resolution + resolution / 2.0
        oy = np.floor(centre_xy[1] / resolution - rows / 2.0) * resolution + resolution / 2.0
        return cls(np.full((rows, cols), fill, dtype=dtype), (ox, oy), resolution, z)

    @property
    def shape(self) -> tuple[int, int]:
        return self.data.shape

    @property
    def rows(self) -> int:
        return self.data.shape[0]

    @property
    def cols(self) -> int:
        return self.data.shape[1]

    def xs(self) -> np.ndarray:
        """Cell-centre x [cols]."""
        return self.origin[0] + self.resolution * np.arange(self.cols)

    def ys(self) -> np.ndarray:
        """Cell-centre y [rows]."""
        return self.origin[1] + self.resolution * np.arange(self.rows)

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """(X, Y) [rows, cols] cell-centre coordinates."""
        return np.meshgrid(self.xs(), self.ys())

    def index_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest cell (row, col) of points [N, 2] and whether it lies inside the grid."""
        xy = np.asarray(xy, dtype=np.float64)
        col = np.floor((xy[:, 0] - self.origin[0]) / self.resolution + 0.5).astype(np.int64)
        row = np.floor((xy[:, 1] - self.origin[1]) / self.resolution + 0.5).astype(np.int64)
        inside = (row >= 0) & (row < self.rows) & (col >= 0) & (col < self.cols)
        return row, col, inside

    def sample(self, xy: np.ndarray, fill=np.nan) -> np.ndarray:
        """Nearest-cell values at points [N, 2]; ``fill`` outside the grid."""
        row, col, inside = self.index_of(xy)
        out = np.full(len(row), fill, dtype=self.data.dtype if np.isnan(fill) is False else np.float64)
        out = out.astype(np.result_type(self.data.dtype, np.float32)) if self.data.dtype.kind == "f" else out
        out[inside] = self.data[row[inside], col[inside]]
        return out

    def crop(self, centre_xy, size_x: float, size_y: float) -> Grid2D:
        """The part of the grid within a ``size_x`` x ``size_y`` m window centred on ``centre_xy``
        (same lattice, clipped to the grid; a view-free copy)."""
        half_c = int(round(size_x / self.resolution / 2))
        half_r = int(round(size_y / self.resolution / 2))
        row, col, _ = self.index_of(np.asarray([centre_xy[:2]], dtype=np.float64))
        r0, r1 = max(0, int(row[0]) - half_r), min(self.rows, int(row[0]) + half_r)
        c0, c1 = max(0, int(col[0]) - half_c), min(self.cols, int(col[0]) + half_c)
        if r1 <= r0 or c1 <= c0:
            raise ValueError(f"crop window at {tuple(centre_xy[:2])} lies outside the grid")
        origin = (self.origin[0] + c0 * self.resolution, self.origin[1] + r0 * self.resolution)
        return Grid2D(self.data[r0:r1, c0:c1].copy(), origin, self.resolution, self.z)

    def copy(self) -> Grid2D:
        return Grid2D(self.data.copy(), self.origin, self.resolution, self.z)
