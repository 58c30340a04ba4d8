"""Where the 3-D view looks from: the default view of the task, the top view of the play table,
and the zoom range that keeps the table in view.

The views are computed from the scenario's geometry (the table and the master's area), so a
larger table or another master base is framed as well. The orbit point of every view is on the
play table, so that zooming (which moves towards the orbit point) keeps the table in view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import viser

from app.config import Scenario
from app.console.scene import master_area

FOV = math.radians(40.0)  # vertical field of view: a narrower lens than three.js' 75 deg
ZOOM_IN, ZOOM_OUT = 0.35, 2.5  # the orbit distance's range, in units of the default distance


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
        # the table's larger side fills ~80 % of the view's height
        dist = 1.25 * max(w, d) / (2 * math.tan(FOV / 2))
        return CameraPose((0.0, -1e-3 * dist, dist), (0.0, 0.0, 0.0))
    x0, _, _, y1 = master_area(scenario)
    # orbit the middle of the table's edge nearest the master; seen from the child's side and
    # a little to the right (22 deg), raised 52 deg, from twice as far as the master's far
    # corner: the table is large, the master's area behind it to the left and the slave in view
    look = (-w / 2, 0.0, 0.0)
    azimuth, elevation = math.radians(22.0), math.radians(52.0)
    dist = 2.1 * math.hypot(look[0] - x0, y1 - look[1])
    ground = dist * math.cos(elevation)
    position = (
        look[0] + ground * math.sin(azimuth),
        look[1] - ground * math.cos(azimuth),
        dist * math.sin(elevation),
    )
    return CameraPose(position, look)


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
