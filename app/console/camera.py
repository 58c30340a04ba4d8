"""Where the 3-D view looks from: the default view of the task, the top view of the play table,
and the zoom range that keeps the table in view.

The views are computed from the table's size, so a larger table is framed as well; the
master's area (drawn behind the table, to the left) stays in the default view. The orbit point
of every view is on the play table, so that zooming (which moves towards the orbit point) keeps
the table in view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import viser

from app.config import Scenario

FOV = math.radians(40.0)  # vertical field of view: a narrower lens than three.js' 75 deg
TOP_FOV = math.radians(15.0)  # the top view's long lens, from high up: the arm stays thin
ZOOM_IN, ZOOM_OUT = 0.35, 2.5  # the orbit distance's range, in units of the default distance
# the default view is fitted for the 3-D area of a 1440x900 window with the panel docked at the
# right (1052x900 px): the play table spans TABLE_SHARE of its width
VIEW_PX = (1052, 900)
TABLE_SHARE = 0.56
AZIMUTH, ELEVATION = math.radians(35.0), math.radians(42.0)  # from the child's side, right


class View(StrEnum):
    """The views a button gives."""

    TASK = "task"  # the default: the play table large, both robots in view
    TOP = "top"  # the play table from above


@dataclass(frozen=True)
class CameraPose:
    """A camera position, the point it looks at (and orbits), its up direction and lens."""

    position: tuple[float, float, float]
    look_at: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov: float = FOV

    @property
    def distance(self) -> float:
        return float(np.linalg.norm(np.subtract(self.position, self.look_at)))


def view_of(scenario: Scenario, view: View) -> CameraPose:
    """The camera of ``view`` for this scenario's table and master area."""
    w, d = scenario.field.table_size
    if view is View.TOP:
        # straight down from high up with a long lens (the slave's upper link, near the camera,
        # would otherwise swell into a column over box B); the table fills ~80 % of the height
        dist = 1.25 * max(w, d) / (2 * math.tan(TOP_FOV / 2))
        return CameraPose((0.0, -1e-3 * dist, dist), (0.0, 0.0, 0.0), fov=TOP_FOV)
    # orbit the middle of the table's edge nearest the master, seen from the child's side and
    # to the right, raised: the master's area lies behind the table to the left. The distance
    # is the one at which the table spans TABLE_SHARE of the view's width.
    look = (-w / 2, 0.0, 0.0)
    corners = [(x, y, 0.0) for x in (-w / 2, w / 2) for y in (-d / 2, d / 2)]

    def at(dist: float) -> CameraPose:
        ground = dist * math.cos(ELEVATION)
        position = (
            look[0] + ground * math.sin(AZIMUTH),
            look[1] - ground * math.cos(AZIMUTH),
            dist * math.sin(ELEVATION),
        )
        return CameraPose(position, look)

    near, far = 0.05, 20.0  # the table's width on screen falls as the camera backs away
    for _ in range(60):
        dist = math.sqrt(near * far)
        u = project(at(dist), corners, VIEW_PX)[:, 0]
        near, far = (dist, far) if u.max() - u.min() > TABLE_SHARE * VIEW_PX[0] else (near, dist)
    return at(far)


def project(pose: CameraPose, points, view_px: tuple[int, int] = VIEW_PX) -> np.ndarray:
    """Pixels (x right, y down) of world ``points`` (n, 3) in a pinhole view of ``view_px``
    (width, height) seen from ``pose`` (``pose.fov`` vertical, as three.js)."""
    position = np.asarray(pose.position, float)
    forward = np.subtract(pose.look_at, position)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, pose.up)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    focal = (view_px[1] / 2) / math.tan(pose.fov / 2)
    rel = np.asarray(points, float).reshape(-1, 3) - position
    depth = rel @ forward
    x = view_px[0] / 2 + focal * (rel @ right) / depth
    y = view_px[1] / 2 - focal * (rel @ up) / depth
    return np.column_stack([x, y])


def set_initial(server: viser.ViserServer, pose: CameraPose) -> None:
    """The camera new tabs start with (and viser's own *Reset view* returns to)."""
    cam = server.initial_camera
    cam.position, cam.look_at, cam.up, cam.fov = pose.position, pose.look_at, pose.up, pose.fov


def apply(client: viser.ClientHandle, pose: CameraPose, zoom_of: CameraPose) -> None:
    """Move ``client``'s camera to ``pose``; its zoom is kept within the range of ``zoom_of``
    (the default view's distance), so the table cannot be zoomed out of sight."""
    cam = client.camera
    with client.atomic():
        limit_zoom(client, zoom_of)
        cam.fov = pose.fov
        cam.up_direction = pose.up
        cam.position = pose.position
        cam.look_at = pose.look_at


def limit_zoom(client: viser.ClientHandle, default: CameraPose) -> None:
    """Zooming in or out stays within a range around the default view's distance."""
    cam = client.camera
    cam.min_orbit_distance = ZOOM_IN * default.distance  # (the client's defaults: 0.01, 1e4 m)
    cam.max_orbit_distance = ZOOM_OUT * default.distance
