"""Semantic segmentation frames of the driver's view, rendered from a :class:`SceneState`.

The camera is a pinhole at the driver's eye looking along the ego heading. Pixels whose ray
points above the horizon are ``sky``; the others are intersected with the ground plane (the
rays are computed once per camera) and classified ``road`` / ``lane_marking`` / ``terrain``
from the lanes' vectorised local coordinates; vehicles are boxes whose projected corners'
screen-space bounding box is filled, far to near. The renderer depends on nothing but the
:class:`~cogdata.scene.geometry.SceneState`, so that the dataset's frames and a reinforcement
learning agent's observations share one image space.

Pixel coordinates ``(u, v)`` are continuous: ``u`` from the left edge, ``v`` from the top edge
of the frame, so pixel ``(row r, column c)`` covers ``[c, c + 1) x [r, r + 1)`` and its centre
is ``(c + 0.5, r + 0.5)``. :func:`frame_to_display` scales them to display pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..layout import DISPLAY_SIZE, FRAME_SHAPE, SEMANTIC_CLASSES
from .geometry import SceneState

SKY = SEMANTIC_CLASSES["sky"]
TERRAIN = SEMANTIC_CLASSES["terrain"]
ROAD = SEMANTIC_CLASSES["road"]
LANE_MARKING = SEMANTIC_CLASSES["lane_marking"]
OTHER_VEHICLE = SEMANTIC_CLASSES["other_vehicle"]
LEAD_VEHICLE = SEMANTIC_CLASSES["lead_vehicle"]

# Corners of a unit box as bit patterns (x: bit 2, y: bit 1, z: bit 0) and its 12 edges.
_CORNER_BITS = np.array([[(i >> 2) & 1, (i >> 1) & 1, i & 1] for i in range(8)], dtype=float)
_EDGES = np.array([(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1])


@dataclass(frozen=True)
class Camera:
    """The driver's eye as a pinhole camera, fixed to the ego vehicle.

    Parameters
    ----------
    frame_shape : tuple of int
        ``(height, width)`` of the frame (pixels).
    hfov_deg : float
        Horizontal field of view (deg).
    height_m : float
        Eye height above the ground (m); 1.2 m is a sedan driver's eye.
    pitch_deg : float
        Downward tilt of the optical axis (deg); the horizon lies ``focal_px * tan(pitch)``
        pixels above the frame centre. 2 deg gives the ground a few more rows.
    eye_forward_m, eye_left_m : float
        Eye position relative to the ego footprint centre (m); default: above the centre,
        2.25 m behind the front bumper of a 4.5 m car.
    near_m : float
        Near clipping distance (m): nothing nearer, or behind the eye, is drawn.
    max_range_m : float
        Ground beyond this horizontal distance (m) is drawn as terrain.
    """

    frame_shape: tuple[int, int] = FRAME_SHAPE
    hfov_deg: float = 70.0
    height_m: float = 1.2
    pitch_deg: float = 2.0
    eye_forward_m: float = 0.0
    eye_left_m: float = 0.0
    near_m: float = 0.1
    max_range_m: float = 200.0

    @property
    def focal_px(self) -> float:
        """Focal length (frame pixels); square pixels, so it holds for both axes."""
        return (self.frame_shape[1] / 2) / np.tan(np.deg2rad(self.hfov_deg) / 2)

    @property
    def principal_point(self) -> tuple[float, float]:
        """Optical centre ``(u, v)`` (frame pixels): the middle of the frame."""
        return self.frame_shape[1] / 2, self.frame_shape[0] / 2

    @property
    def horizon_v(self) -> float:
        """Row coordinate ``v`` of the horizon (frame pixels, from the top)."""
        return self.principal_point[1] - self.focal_px * np.tan(np.deg2rad(self.pitch_deg))


def frame_to_display(
    u: np.ndarray | float,
    v: np.ndarray | float,
    frame_shape: tuple[int, int] = FRAME_SHAPE,
    display_size: tuple[int, int] = DISPLAY_SIZE,
) -> tuple[np.ndarray, np.ndarray]:
    """Scale frame pixel coordinates to display pixels (origin top-left).

    The frame is shown full-screen: ``x = u * 1920 / 80``, ``y = v * 1080 / 45`` (24 both ways
    with the study's sizes).

    Parameters
    ----------
    u, v : array-like
        Frame pixel coordinates (see the module docstring).
    frame_shape : tuple of int
        ``(height, width)`` of the frame (pixels).
    display_size : tuple of int
        ``(width, height)`` of the display (pixels).

    Returns
    -------
    x, y : numpy.ndarray
        Display pixel coordinates.
    """
    sx = display_size[0] / frame_shape[1]
    sy = display_size[1] / frame_shape[0]
    return np.asarray(u, dtype=float) * sx, np.asarray(v, dtype=float) * sy


class SemanticRenderer:
    """Render single-channel semantic segmentation frames of the driver's view.

    Parameters
    ----------
    camera : Camera | None
        The camera (default: :class:`Camera`).
    min_marking_px : float
        Painted lines are drawn at least this many pixels wide (at their distance), so that
        they do not vanish between pixel centres far away; 0 draws them at their true width.
    """

    def __init__(self, camera: Camera | None = None, min_marking_px: float = 0.5):
        self.camera = camera or Camera()
        self.min_marking_px = float(min_marking_px)
        cam = self.camera
        h, w = cam.frame_shape
        f = cam.focal_px
        cx, cy = cam.principal_point
        theta = np.deg2rad(cam.pitch_deg)
        self._cos_p, self._sin_p = np.cos(theta), np.sin(theta)
        # Per-pixel rays in the ego frame (forward a, left b, up c), optical axis component 1.
        vv, uu = np.mgrid[0:h, 0:w] + 0.5
        xn = (uu - cx) / f
        yn = (vv - cy) / f
        ray_a = self._cos_p - yn * self._sin_p
        ray_b = -xn
        ray_c = -self._sin_p - yn * self._cos_p
        ground = ray_c < 0
        t = np.where(ground, cam.height_m / np.where(ground, -ray_c, 1.0), np.inf)
        ga, gb = t * ray_a, t * ray_b
        in_range = ground & (np.hypot(ga, gb) <= cam.max_range_m)
        self._background = np.where(ground, TERRAIN, SKY).astype(np.uint8)
        self._ground_index = np.flatnonzero(in_range)
        #: Ground points of the in-range ground pixels, relative to the eye (forward, left) (m).
        self._ground_ab = np.column_stack([ga[in_range], gb[in_range]])
        #: Metres per pixel across the ray at the ground point (depth along the axis / focal).
        self._footprint_m = t[in_range] / f

    # -- projection ---------------------------------------------------------------------------

    def _eye_world(self, ego_x, ego_y, ego_heading):
        cam = self.camera
        c, s = np.cos(ego_heading), np.sin(ego_heading)
        ex = ego_x + c * cam.eye_forward_m - s * cam.eye_left_m
        ey = ego_y + s * cam.eye_forward_m + c * cam.eye_left_m
        return ex, ey, c, s

    def _camera_from_ego(self, a, b, c):
        """Camera coordinates (X right, Y down, Z forward) of eye-relative ego-frame offsets."""
        x_cam = -b
        y_cam = -a * self._sin_p - c * self._cos_p
        z_cam = a * self._cos_p - c * self._sin_p
        return x_cam, y_cam, z_cam

    def _camera_from_world(self, px, py, pz, ego_x, ego_y, ego_heading):
        ex, ey, c, s = self._eye_world(ego_x, ego_y, ego_heading)
        rx, ry = px - ex, py - ey
        a = rx * c + ry * s
        b = -rx * s + ry * c
        return self._camera_from_ego(a, b, pz - self.camera.height_m)

    def _to_pixels(self, x_cam, y_cam, z_cam):
        f = self.camera.focal_px
        cx, cy = self.camera.principal_point
        with np.errstate(divide="ignore", invalid="ignore"):
            return cx + f * x_cam / z_cam, cy + f * y_cam / z_cam

    def project(
        self, points: np.ndarray, scene: SceneState | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Project 3-D points to frame pixels.

        Parameters
        ----------
        points : numpy.ndarray, shape (N, 3) or (N, 2)
            With ``scene``: world ``(x, y, z)`` (m). Without: ego-frame ``(forward, left, up)``
            relative to the ego footprint centre (m). A missing third column means ``z = 0``.
        scene : SceneState | None
            Gives the ego pose for world points.

        Returns
        -------
        u, v : numpy.ndarray, shape (N,)
            Frame pixel coordinates (nan for points not in front of the near plane).
        visible : numpy.ndarray of bool, shape (N,)
            In front of the near plane and inside the frame.
        """
        pts = np.asarray(points, dtype=float)
        if pts.ndim == 1:
            pts = pts[None]
        if pts.shape[1] == 2:
            pts = np.column_stack([pts, np.zeros(len(pts))])
        if pts.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 2) or (N, 3), got {pts.shape}")
        cam = self.camera
        if scene is None:
            xyz = self._camera_from_ego(
                pts[:, 0] - cam.eye_forward_m, pts[:, 1] - cam.eye_left_m, pts[:, 2] - cam.height_m
            )
        else:
            xyz = self._camera_from_world(
                pts[:, 0], pts[:, 1], pts[:, 2], scene.ego_x, scene.ego_y, scene.ego_heading
            )
        front = xyz[2] > cam.near_m
        u, v = self._to_pixels(*xyz)
        u = np.where(front, u, np.nan)
        v = np.where(front, v, np.nan)
        h, w = cam.frame_shape
        with np.errstate(invalid="ignore"):
            visible = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        return u, v, visible

    def box_bboxes(
        self,
        ego_x: np.ndarray,
        ego_y: np.ndarray,
        ego_heading: np.ndarray,
        x: np.ndarray,
        y: np.ndarray,
        heading: np.ndarray,
        length: np.ndarray | float = 4.5,
        width: np.ndarray | float = 1.8,
        height: np.ndarray | float = 1.5,
    ) -> np.ndarray:
        """Screen bounding boxes of vehicle boxes, vectorised over ego poses and boxes.

        All arguments broadcast to one shape ``(T,)``: e.g. one vehicle over a whole drive.
        The box is clipped at the near plane before projection, and the bounding box at the
        frame's edges.

        Returns
        -------
        numpy.ndarray, shape (T, 4)
            ``(u0, v0, u1, v1)`` in frame pixels; rows of nan where the box is not in view.
        """
        args = np.broadcast_arrays(
            *[np.atleast_1d(np.asarray(a, dtype=float)) for a in
              (ego_x, ego_y, ego_heading, x, y, heading, length, width, height)]
        )  # fmt: skip
        ego_x, ego_y, ego_heading, x, y, heading, length, width, height = args
        lx = (_CORNER_BITS[:, 0] - 0.5) * length[:, None]
        ly = (_CORNER_BITS[:, 1] - 0.5) * width[:, None]
        lz = _CORNER_BITS[:, 2] * height[:, None]
        c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
        wx = x[:, None] + c * lx - s * ly
        wy = y[:, None] + s * lx + c * ly
        xc, yc, zc = self._camera_from_world(
            wx, wy, lz, ego_x[:, None], ego_y[:, None], ego_heading[:, None]
        )
        near = self.camera.near_m
        # Edge crossings of the near plane stand in for the corners behind it.
        i, j = _EDGES[:, 0], _EDGES[:, 1]
        zi, zj = zc[:, i], zc[:, j]
        crosses = (zi - near) * (zj - near) < 0
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(crosses, (near - zi) / (zj - zi), 0.0)
        ex = xc[:, i] + frac * (xc[:, j] - xc[:, i])
        ey = yc[:, i] + frac * (yc[:, j] - yc[:, i])
        px = np.concatenate([xc, ex], axis=1)
        py = np.concatenate([yc, ey], axis=1)
        pz = np.concatenate([zc, np.full_like(ex, near)], axis=1)
        valid = np.concatenate([zc >= near, crosses], axis=1)
        u, v = self._to_pixels(px, py, np.where(valid, pz, 1.0))
        big = np.inf
        u0 = np.where(valid, u, big).min(axis=1)
        u1 = np.where(valid, u, -big).max(axis=1)
        v0 = np.where(valid, v, big).min(axis=1)
        v1 = np.where(valid, v, -big).max(axis=1)
        h, w = self.camera.frame_shape
        box = np.column_stack(
            [np.clip(u0, 0, w), np.clip(v0, 0, h), np.clip(u1, 0, w), np.clip(v1, 0, h)]
        )
        empty = ~valid.any(axis=1) | (box[:, 0] >= box[:, 2]) | (box[:, 1] >= box[:, 3])
        box[empty] = np.nan
        return box

    def vehicle_bbox(
        self, scene: SceneState, index: int
    ) -> tuple[float, float, float, float] | None:
        """Screen bounding box ``(u0, v0, u1, v1)`` (frame pixels) of ``scene.vehicles[index]``.

        Returns None when the vehicle is not in view (behind the eye or outside the frame).
        Occlusion by nearer vehicles is not considered.
        """
        veh = scene.vehicles[index]
        box = self.box_bboxes(
            scene.ego_x, scene.ego_y, scene.ego_heading, veh.x, veh.y, veh.heading,
            veh.length, veh.width, veh.height,
        )[0]  # fmt: skip
        if np.isnan(box[0]):
            return None
        return tuple(float(b) for b in box)

    # -- rendering ----------------------------------------------------------------------------

    def _classify_ground(self, scene: SceneState) -> np.ndarray:
        ex, ey, c, s = self._eye_world(scene.ego_x, scene.ego_y, scene.ego_heading)
        a, b = self._ground_ab[:, 0], self._ground_ab[:, 1]
        pts = np.column_stack([ex + c * a - s * b, ey + s * a + c * b])
        road = scene.road
        half_mark = np.maximum(
            road.marking_width_m / 2, 0.5 * self.min_marking_px * self._footprint_m
        )
        max_half_mark = float(half_mark.max())
        road_index, mark_index = [], []
        for lane, (left, right) in zip(road.lanes, road.line_types, strict=True):
            half = lane.width / 2
            index, s_l, d_l = lane.near_coordinates(pts, max_offset_m=half + max_half_mark)
            along = (s_l >= 0) & (s_l <= lane.length)
            abs_d = np.abs(d_l)
            road_index.append(index[along & (abs_d <= half)])
            hm = half_mark[index]
            for side, kind in ((1.0, left), (-1.0, right)):
                if kind == "none":
                    continue
                line = along & (np.abs(d_l - side * half) <= hm)
                if kind == "dashed":
                    line &= np.mod(s_l, road.dash_period_m) < road.dash_length_m
                mark_index.append(index[line])
        cls = np.full(len(pts), TERRAIN, dtype=np.uint8)
        for index in road_index:
            cls[index] = ROAD
        for index in mark_index:
            cls[index] = LANE_MARKING
        return cls

    def render(self, scene: SceneState) -> np.ndarray:
        """Render one frame.

        Parameters
        ----------
        scene : SceneState
            Ego pose, road and vehicles.

        Returns
        -------
        numpy.ndarray of uint8, shape (H, W)
            Gray levels of :data:`cogdata.layout.SEMANTIC_CLASSES`.
        """
        img = self._background.copy()
        img.flat[self._ground_index] = self._classify_ground(scene)
        if scene.vehicles:
            vehicles = scene.vehicles
            arr = np.array([(v.x, v.y, v.heading, v.length, v.width, v.height) for v in vehicles])
            boxes = self.box_bboxes(
                scene.ego_x, scene.ego_y, scene.ego_heading,
                arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], arr[:, 4], arr[:, 5],
            )  # fmt: skip
            ex, ey, _, _ = self._eye_world(scene.ego_x, scene.ego_y, scene.ego_heading)
            distance = np.hypot(arr[:, 0] - ex, arr[:, 1] - ey)
            h, w = self.camera.frame_shape
            for k in np.argsort(-distance, kind="stable"):  # painter's order: far to near
                if np.isnan(boxes[k, 0]):
                    continue
                r0, r1 = _pixel_span(boxes[k, 1], boxes[k, 3], h)
                c0, c1 = _pixel_span(boxes[k, 0], boxes[k, 2], w)
                img[r0:r1, c0:c1] = LEAD_VEHICLE if vehicles[k].kind == "lead" else OTHER_VEHICLE
        return img


def _pixel_span(lo: float, hi: float, n: int) -> tuple[int, int]:
    """Pixels whose centres lie in ``[lo, hi)``; at least the one pixel under the middle."""
    a = int(np.ceil(lo - 0.5))
    b = int(np.ceil(hi - 0.5))
    if b <= a:
        a = int(np.clip(np.floor((lo + hi) / 2), 0, n - 1))
        b = a + 1
    return max(a, 0), min(b, n)
