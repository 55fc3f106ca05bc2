"""Road geometry of the driving scenes: lanes in local coordinates, roads and scene states.

Conventions (used by the whole :mod:`cogdata.scene` package)

* World frame: ``x`` east, ``y`` north, ``z`` up, metres; headings in radians,
  counter-clockwise from the ``x`` axis.
* Lane coordinates: ``s`` is the arc length along the lane centreline (m) from the lane's start,
  ``d`` the signed lateral offset from the centreline (m), **positive to the left** of the
  direction of travel. Points before the start or beyond the end get ``s < 0`` or
  ``s > length`` (extrapolated along the end segments).
* A vehicle's ``(x, y)`` is the centre of its footprint on the ground.

Every lane method is vectorised over points, so that the renderer can classify all ground
pixels of a frame in one call per lane.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

#: Kinds of lane boundary line a :class:`Road` can carry.
LINE_TYPES = ("none", "dashed", "solid")
#: Kinds of vehicle in a scene: the lead vehicle the driver follows, or any other vehicle.
VEHICLE_KINDS = ("lead", "other")


def _as_points(xy: np.ndarray) -> tuple[np.ndarray, tuple[int, ...]]:
    """Return ``xy`` as a float ``(N, 2)`` array and the leading shape to restore."""
    pts = np.asarray(xy, dtype=float)
    if pts.shape[-1] != 2:
        raise ValueError(f"points must have shape (..., 2) (x, y in m), got {pts.shape}")
    return pts.reshape(-1, 2), pts.shape[:-1]


class Lane(ABC):
    """A lane: a centreline with a constant width, addressed in ``(s, d)`` coordinates.

    Subclasses implement :meth:`local_coordinates`, :meth:`position` and :meth:`heading_at`,
    and set :attr:`width` and :attr:`length`.
    """

    #: Lane width (m).
    width: float
    #: Length of the centreline (m).
    length: float

    @abstractmethod
    def local_coordinates(
        self, xy: np.ndarray, max_offset_m: float | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Lane coordinates of world points.

        Parameters
        ----------
        xy : numpy.ndarray, shape (..., 2)
            World positions (m).
        max_offset_m : float | None
            If given, points farther than this from the centreline, or whose foot point lies
            beyond the lane's ends, may be returned as ``(nan, nan)`` instead of their exact
            coordinates (faster; the renderer uses it).

        Returns
        -------
        s, d : numpy.ndarray, shape (...)
            Arc length along the lane (m) and signed lateral offset, left positive (m).
        """

    @abstractmethod
    def position(self, s: np.ndarray | float, d: np.ndarray | float = 0.0) -> np.ndarray:
        """World position of lane coordinates.

        Parameters
        ----------
        s, d : array-like, broadcastable
            Arc length (m) and lateral offset, left positive (m).

        Returns
        -------
        numpy.ndarray, shape (..., 2)
            World ``(x, y)`` (m).
        """

    @abstractmethod
    def heading_at(self, s: np.ndarray | float) -> np.ndarray:
        """Heading of the centreline (rad, counter-clockwise from ``x``) at arc length ``s`` (m)."""

    def near_coordinates(
        self, xy: np.ndarray, max_offset_m: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Lane coordinates of the points within ``max_offset_m`` of the centreline.

        Parameters
        ----------
        xy : numpy.ndarray, shape (N, 2)
            World positions (m).
        max_offset_m : float
            Lateral distance (m) beyond which points are left out.

        Returns
        -------
        index : numpy.ndarray of int
            Which points are near, ascending.
        s, d : numpy.ndarray
            Their lane coordinates (m).
        """
        s, d = self.local_coordinates(xy, max_offset_m=max_offset_m)
        s, d = s.reshape(-1), d.reshape(-1)
        with np.errstate(invalid="ignore"):
            index = np.flatnonzero(np.abs(d) <= max_offset_m)
        return index, s[index], d[index]

    def curvature_at(self, s: np.ndarray | float, step_m: float = 1.0) -> np.ndarray:
        """Signed curvature of the centreline (1/m, left turns positive) at ``s`` (m).

        Central difference of :meth:`heading_at` over ``step_m`` either side.
        """
        s = np.asarray(s, dtype=float)
        dh = self.heading_at(s + step_m) - self.heading_at(s - step_m)
        dh = (dh + np.pi) % (2 * np.pi) - np.pi
        return dh / (2 * step_m)

    def on_lane(self, xy: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """Whether world points lie on the lane (within its length and half width + margin)."""
        s, d = self.local_coordinates(xy, max_offset_m=self.width / 2 + margin_m)
        return (s >= 0) & (s <= self.length) & (np.abs(d) <= self.width / 2 + margin_m)


class StraightLane(Lane):
    """A straight lane from ``start`` to ``end``.

    Parameters
    ----------
    start, end : array-like, shape (2,)
        World positions of the centreline's ends (m).
    width : float
        Lane width (m).
    """

    def __init__(self, start: Sequence[float], end: Sequence[float], width: float = 3.5):
        self.start = np.asarray(start, dtype=float).reshape(2)
        self.end = np.asarray(end, dtype=float).reshape(2)
        vec = self.end - self.start
        self.length = float(np.hypot(*vec))
        if not self.length > 0:
            raise ValueError(f"StraightLane needs start != end, got {start} and {end}")
        self.width = float(width)
        self.direction = vec / self.length
        self.normal = np.array([-self.direction[1], self.direction[0]])
        self.heading = float(np.arctan2(self.direction[1], self.direction[0]))

    def __repr__(self) -> str:
        start, end = self.start.tolist(), self.end.tolist()
        return f"StraightLane(start={start}, end={end}, width={self.width})"

    def local_coordinates(
        self, xy: np.ndarray, max_offset_m: float | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        pts, shape = _as_points(xy)
        rel = pts - self.start
        s = rel @ self.direction
        d = rel @ self.normal
        if max_offset_m is not None:
            far = np.abs(d) > max_offset_m
            s[far] = np.nan
            d[far] = np.nan
        return s.reshape(shape), d.reshape(shape)

    def near_coordinates(
        self, xy: np.ndarray, max_offset_m: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pts, _ = _as_points(xy)
        rel_x = pts[:, 0] - self.start[0]
        rel_y = pts[:, 1] - self.start[1]
        ux, uy = self.direction
        d = rel_y * ux - rel_x * uy
        index = np.flatnonzero(np.abs(d) <= max_offset_m)
        return index, rel_x[index] * ux + rel_y[index] * uy, d[index]

    def position(self, s: np.ndarray | float, d: np.ndarray | float = 0.0) -> np.ndarray:
        s, d = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(d, dtype=float))
        return self.start + s[..., None] * self.direction + d[..., None] * self.normal

    def heading_at(self, s: np.ndarray | float) -> np.ndarray:
        return np.full(np.shape(s), self.heading)


class PolylineLane(Lane):
    """A lane whose centreline is a polyline (curves, bends, converted arcs).

    Lane coordinates are those of the nearest centreline segment: ``s`` is the arc length of
    the foot point, ``d`` the signed distance to it (left positive). On the inner side of a
    vertex, within ``|d| * tan(turn angle / 2)`` of it, two segments are equally near and ``s``
    jumps by about ``|d| * turn angle``; sample curves finely (1-2 m) to keep this negligible.

    Parameters
    ----------
    points : array-like, shape (M, 2)
        Centreline vertices in order of travel (m), M >= 2; repeated points are dropped.
    width : float
        Lane width (m).
    cell_m : float
        Cell size (m) of the spatial index used with ``max_offset_m``.
    heading_blend_m : float
        :meth:`heading_at` turns linearly across each vertex over this distance either side
        (at most half of either neighbouring segment): finely sampled curves get a smooth,
        piecewise-linear heading, sharp corners between long segments stay sharp.
    """

    def __init__(
        self,
        points: np.ndarray,
        width: float = 3.5,
        cell_m: float = 2.0,
        heading_blend_m: float = 5.0,
    ):
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"points must have shape (M, 2), got {pts.shape}")
        keep = np.r_[True, np.any(np.diff(pts, axis=0) != 0, axis=1)]
        pts = pts[keep]
        if len(pts) < 2:
            raise ValueError("PolylineLane needs at least two distinct points")
        self.points = pts
        self.width = float(width)
        self._start = pts[:-1]
        vec = np.diff(pts, axis=0)
        self._seg_len = np.hypot(vec[:, 0], vec[:, 1])
        self._dir = vec / self._seg_len[:, None]
        self._normal = np.column_stack([-self._dir[:, 1], self._dir[:, 0]])
        #: Arc length of each vertex (m).
        self.vertex_s = np.r_[0.0, np.cumsum(self._seg_len)]
        self.length = float(self.vertex_s[-1])
        self._seg_s0 = self.vertex_s[:-1]
        self._seg_heading = np.unwrap(np.arctan2(self._dir[:, 1], self._dir[:, 0]))
        # Heading knots: constant along each segment, linear across each vertex over
        # +-min(heading_blend_m, half of either neighbouring segment).
        inner = self.vertex_s[1:-1]
        blend = np.minimum(
            np.minimum(self._seg_len[:-1], self._seg_len[1:]) / 2, float(heading_blend_m)
        )
        knot_s = np.column_stack([inner - blend, inner + blend]).reshape(-1)
        knot_h = np.column_stack([self._seg_heading[:-1], self._seg_heading[1:]]).reshape(-1)
        self._heading_knots = (
            np.r_[0.0, knot_s, self.length],
            np.r_[self._seg_heading[0], knot_h, self._seg_heading[-1]],
        )
        n_seg = len(self._seg_len)
        # Foot-point parameter bounds: the end segments extrapolate beyond the lane's ends.
        self._t_lo = np.zeros(n_seg)
        self._t_hi = np.ones(n_seg)
        self._t_lo[0] = -np.inf
        self._t_hi[-1] = np.inf
        # Contiguous per-segment columns for the inner loop: start x/y, direction x/y,
        # foot-point bounds along the segment (m), arc length at the start (m).
        self._seg_table = (
            self._start[:, 0].copy(), self._start[:, 1].copy(),
            self._dir[:, 0].copy(), self._dir[:, 1].copy(),
            self._t_lo * self._seg_len, self._t_hi * self._seg_len, self._seg_s0.copy(),
        )  # fmt: skip
        self._cell_m = float(cell_m)
        self._heading_blend_m = float(heading_blend_m)
        self._bands: dict[float, tuple] = {}

    def __repr__(self) -> str:
        n = len(self.points)
        return f"PolylineLane({n} points, length={self.length:.1f} m, width={self.width})"

    @classmethod
    def from_curvature(
        cls,
        curvature_per_m: np.ndarray,
        step_m: float,
        start_xy: Sequence[float] = (0.0, 0.0),
        start_heading_rad: float = 0.0,
        width: float = 3.5,
    ) -> PolylineLane:
        """Integrate a curvature profile into a lane (runs of zero curvature become one segment).

        Parameters
        ----------
        curvature_per_m : numpy.ndarray, shape (K,)
            Signed curvature (1/m, left positive) of each of K steps.
        step_m : float
            Arc length of one step (m).
        start_xy, start_heading_rad : sequence of float, float
            Start of the centreline (m) and its heading (rad).
        width : float
            Lane width (m).
        """
        kappa = np.asarray(curvature_per_m, dtype=float)
        # Midpoint rule: each step is a chord along the mean heading of the step.
        heading = start_heading_rad + np.r_[0.0, np.cumsum(kappa * step_m)]
        mid = (heading[:-1] + heading[1:]) / 2
        steps = step_m * np.column_stack([np.cos(mid), np.sin(mid)])
        pts = np.asarray(start_xy, dtype=float) + np.vstack([[0.0, 0.0], np.cumsum(steps, 0)])
        # A vertex between two straight steps is collinear: drop it (long straight segments).
        straight = kappa == 0
        keep = np.r_[True, ~(straight[:-1] & straight[1:]), True]
        return cls(pts[keep], width=width)

    @classmethod
    def arc(
        cls,
        center: Sequence[float],
        radius_m: float,
        start_phase_rad: float,
        end_phase_rad: float,
        width: float = 3.5,
        step_m: float = 1.0,
    ) -> PolylineLane:
        """A circular arc sampled every ~``step_m`` (m); increasing phase is a left turn."""
        n = max(2, int(np.ceil(abs(end_phase_rad - start_phase_rad) * radius_m / step_m)) + 1)
        phase = np.linspace(start_phase_rad, end_phase_rad, n)
        pts = np.asarray(center, dtype=float) + radius_m * np.column_stack(
            [np.cos(phase), np.sin(phase)]
        )
        return cls(pts, width=width)

    def offset(self, d: float, width: float | None = None) -> PolylineLane:
        """A parallel lane whose centreline is this one's shifted by ``d`` (m, left positive)."""
        n_v = np.vstack([self._normal[:1], self._normal[:-1] + self._normal[1:], self._normal[-1:]])
        n_v /= np.linalg.norm(n_v, axis=1, keepdims=True)
        seg_n = np.vstack([self._normal, self._normal[-1:]])
        miter = 1.0 / np.clip(np.sum(n_v * seg_n, axis=1), 0.5, None)
        return PolylineLane(
            self.points + d * miter[:, None] * n_v,
            width=self.width if width is None else width,
            cell_m=self._cell_m,
            heading_blend_m=self._heading_blend_m,
        )

    def _nearest(
        self, pts: np.ndarray, seg: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest foot point of each point on its row of candidate segments.

        ``seg`` is an int array ``(N, K)`` of segment indices (-1: none). Returns the squared
        distance, ``s`` and ``d`` of the nearest, each of shape (N,).
        """
        none = seg < 0
        seg = np.where(none, 0, seg)
        sx, sy, ux, uy, t_lo, t_hi, _ = self._seg_table
        rel_x = pts[:, 0:1] - sx.take(seg)
        rel_y = pts[:, 1:2] - sy.take(seg)
        dx, dy = ux.take(seg), uy.take(seg)
        along = rel_x * dx + rel_y * dy
        across = rel_y * dx - rel_x * dy
        t = np.minimum(np.maximum(along, t_lo.take(seg)), t_hi.take(seg))
        gap = along - t
        dist2 = gap * gap + across * across
        dist2[none] = np.inf
        k = np.argmin(dist2, axis=1)
        rows = np.arange(len(pts))
        best2 = dist2[rows, k]
        s = self._seg_table[6].take(seg[rows, k]) + t[rows, k]
        d = np.copysign(np.sqrt(best2), across[rows, k])
        return best2, s, d

    def local_coordinates(
        self, xy: np.ndarray, max_offset_m: float | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        pts, shape = _as_points(xy)
        n = len(pts)
        s = np.full(n, np.nan)
        d = np.full(n, np.nan)
        n_seg = len(self._seg_len)
        if n == 0:
            return s.reshape(shape), d.reshape(shape)
        if max_offset_m is None:
            # Exact: every segment, in blocks of points to bound memory.
            block = max(1, 1_000_000 // n_seg)
            all_segs = np.arange(n_seg)[None, :]
            for a in range(0, n, block):
                p = pts[a : a + block]
                _, s[a : a + block], d[a : a + block] = self._nearest(
                    p, np.broadcast_to(all_segs, (len(p), n_seg))
                )
            return s.reshape(shape), d.reshape(shape)
        index, s_near, d_near = self.near_coordinates(pts, max_offset_m)
        s[index] = s_near
        d[index] = d_near
        return s.reshape(shape), d.reshape(shape)

    def near_coordinates(
        self, xy: np.ndarray, max_offset_m: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        # Only the segments listed in a point's grid cell (those whose bounding box grown by
        # max_offset_m overlaps the cell) can lie within max_offset_m of it.
        pts, _ = _as_points(xy)
        m = float(max_offset_m)
        g, x0, y0, nx, ny, cell_pos, starts, counts, segs = self._band_index(m)
        ix = ((pts[:, 0] - x0) * (1 / g)).astype(np.int64)  # truncation: checked below
        iy = ((pts[:, 1] - y0) * (1 / g)).astype(np.int64)
        inside = (pts[:, 0] >= x0) & (ix < nx) & (pts[:, 1] >= y0) & (iy < ny)
        idx = np.flatnonzero(inside)
        pos = cell_pos.take(ix[idx] * ny + iy[idx])
        found = pos >= 0
        idx, pos = idx[found], pos[found]
        if len(idx) == 0:
            return idx, np.empty(0), np.empty(0)
        count = counts[pos]
        k = np.arange(int(count.max()))
        listed = k < count[:, None]
        seg = np.where(listed, segs[starts[pos][:, None] + np.minimum(k, count[:, None] - 1)], -1)
        dist2, s_p, d_p = self._nearest(pts[idx], seg)
        near = dist2 <= m * m
        return idx[near], s_p[near], d_p[near]

    def _band_index(self, m: float) -> tuple:
        """Grid index for ``max_offset_m = m``: cell key -> segments that may be within m."""
        if m in self._bands:
            return self._bands[m]
        a, b = self.points[:-1], self.points[1:]
        lo = np.minimum(a, b) - m
        hi = np.maximum(a, b) + m
        x0, y0 = lo.min(axis=0)
        extent = hi.max(axis=0) - (x0, y0)
        g = self._cell_m
        while np.prod(np.floor(extent / g) + 1) > 4e6:  # keep the dense lookup table small
            g *= 2
        c_lo = np.floor((lo - (x0, y0)) / g).astype(np.int64)
        c_hi = np.floor((hi - (x0, y0)) / g).astype(np.int64)
        nx, ny = (c_hi.max(axis=0) + 1).tolist()
        span = c_hi - c_lo + 1
        n_cells = span[:, 0] * span[:, 1]
        seg_id = np.repeat(np.arange(len(a)), n_cells)
        local = np.arange(n_cells.sum()) - np.repeat(np.cumsum(n_cells) - n_cells, n_cells)
        cx = c_lo[seg_id, 0] + local % span[seg_id, 0]
        cy = c_lo[seg_id, 1] + local // span[seg_id, 0]
        key = cx * ny + cy
        order = np.lexsort((seg_id, key))
        key, seg_id = key[order], seg_id[order]
        keys, starts, counts = np.unique(key, return_index=True, return_counts=True)
        cell_pos = np.full(nx * ny, -1, dtype=np.int32)  # cell -> its entry in keys, or -1
        cell_pos[keys] = np.arange(len(keys))
        band = (g, x0, y0, nx, ny, cell_pos, starts, counts, seg_id)
        self._bands[m] = band
        return band

    def _segment_of(self, s: np.ndarray) -> np.ndarray:
        k = np.searchsorted(self._seg_s0, s, side="right") - 1
        return np.clip(k, 0, len(self._seg_len) - 1)

    def position(self, s: np.ndarray | float, d: np.ndarray | float = 0.0) -> np.ndarray:
        s, d = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(d, dtype=float))
        k = self._segment_of(s)
        along = (s - self._seg_s0[k])[..., None]
        return self._start[k] + along * self._dir[k] + d[..., None] * self._normal[k]

    def heading_at(self, s: np.ndarray | float) -> np.ndarray:
        # Segment headings, blended linearly across each vertex (see heading_blend_m).
        return np.interp(np.asarray(s, dtype=float), *self._heading_knots)


@dataclass
class Road:
    """Lanes of a road and the lines painted along their boundaries.

    Parameters
    ----------
    lanes : sequence of Lane
        The lanes. With the default ``line_types`` they are assumed side by side, listed from
        the rightmost to the leftmost (in the direction of their ``s``).
    line_types : sequence of (str, str) | None
        Per lane, the line on its (left, right) boundary: ``"none"``, ``"dashed"`` or
        ``"solid"``. Default: solid at the road's outer edges, dashed between lanes (drawn once,
        as the left line of the lane to the right).
    dash_length_m, dash_period_m : float
        Dash length and dash-to-dash period (m) of dashed lines, measured along ``s``.
    marking_width_m : float
        Width of painted lines (m).
    """

    lanes: list[Lane]
    line_types: list[tuple[str, str]] | None = None
    dash_length_m: float = 3.0
    dash_period_m: float = 9.0
    marking_width_m: float = 0.3

    def __post_init__(self) -> None:
        self.lanes = list(self.lanes)
        if not self.lanes:
            raise ValueError("a Road needs at least one lane")
        n = len(self.lanes)
        if self.line_types is None:
            self.line_types = [
                ("solid" if i == n - 1 else "dashed", "solid" if i == 0 else "none")
                for i in range(n)
            ]
        self.line_types = [tuple(lt) for lt in self.line_types]
        if len(self.line_types) != n:
            raise ValueError(f"line_types has {len(self.line_types)} entries for {n} lanes")
        for lt in self.line_types:
            if len(lt) != 2 or any(t not in LINE_TYPES for t in lt):
                raise ValueError(f"line types must be pairs from {LINE_TYPES}, got {lt}")
        if not 0 < self.dash_length_m <= self.dash_period_m:
            raise ValueError(
                f"need 0 < dash_length_m <= dash_period_m, got {self.dash_length_m}, "
                f"{self.dash_period_m}"
            )


@dataclass(frozen=True)
class VehicleState:
    """A vehicle as the renderer sees it: a box on the ground.

    Parameters
    ----------
    x, y : float
        World position of the footprint's centre (m).
    heading : float
        Heading (rad, counter-clockwise from ``x``).
    speed : float
        Speed along the heading (m/s).
    length, width, height : float
        Box size (m).
    kind : {"lead", "other"}
        Drawn as ``lead_vehicle`` or ``other_vehicle``.
    """

    x: float
    y: float
    heading: float
    speed: float
    length: float = 4.5
    width: float = 1.8
    height: float = 1.5
    kind: str = "lead"

    def __post_init__(self) -> None:
        if self.kind not in VEHICLE_KINDS:
            raise ValueError(f"vehicle kind must be one of {VEHICLE_KINDS}, got {self.kind!r}")


@dataclass(frozen=True)
class SceneState:
    """Everything the renderer needs for one frame: the ego pose, the road and the vehicles.

    Parameters
    ----------
    ego_x, ego_y : float
        World position of the ego vehicle's footprint centre (m).
    ego_heading : float
        Ego heading (rad); the camera looks along it.
    road : Road
        The road.
    vehicles : tuple of VehicleState
        Other vehicles in the scene (not the ego).
    """

    ego_x: float
    ego_y: float
    ego_heading: float
    road: Road
    vehicles: tuple[VehicleState, ...] = field(default_factory=tuple)

    @property
    def lead_index(self) -> int | None:
        """Index of the (first) lead vehicle in :attr:`vehicles`, or None."""
        for i, v in enumerate(self.vehicles):
            if v.kind == "lead":
                return i
        return None
