"""Slave robot: the end-effector of a Phantom-Premium-like arm over the play field.

Its dynamics (2) are those of a planar point mass with viscous friction,
``m_s x_s'' + b_s x_s' = F_s + F_ext,s``, integrated by pymunk together with the token it carries.
Joint angles of a 3-link arm (base yaw, shoulder, elbow) are derived for the 3-D view.
"""

from __future__ import annotations

import math

import pymunk

from app.config import SlaveConfig


class SlaveRobot:
    """The slave end-effector as a pymunk body; forces are applied once per step."""

    def __init__(self, space: pymunk.Space, config: SlaveConfig) -> None:
        self.config = config
        self.body = pymunk.Body(config.mass, math.inf)
        space.add(self.body)
        self._friction = config.friction

    @property
    def position(self) -> tuple[float, float]:
        """End-effector position [m]."""
        p = self.body.position
        return p.x, p.y

    @property
    def velocity(self) -> tuple[float, float]:
        """End-effector velocity [m/s]."""
        v = self.body.velocity
        return v.x, v.y

    def state(self) -> tuple[float, float, float, float]:
        """Position and velocity (x, y, vx, vy) in one read."""
        b = self.body
        p, v = b.position, b.velocity
        return p.x, p.y, v.x, v.y

    def reset_at(self, x: float, y: float) -> None:
        """Place the end-effector at rest."""
        self.body.position = (x, y)
        self.body.velocity = (0.0, 0.0)

    def apply(self, fx: float, fy: float, vx: float, vy: float) -> None:
        """Set this step's actuator plus external force; viscous friction is added here, (2)."""
        self.body.force = (fx - self._friction * vx, fy - self._friction * vy)

    def joint_angles(self) -> tuple[float, float, float]:
        """(yaw, shoulder pitch, elbow) of a Phantom-like arm reaching the coil position [rad]."""
        return phantom_joint_angles(self.config, *self.position)


def phantom_joint_angles(config: SlaveConfig, x: float, y: float) -> tuple[float, float, float]:
    """Inverse kinematics of the display arm: yaw about z, then a 2-link arm in its vertical plane.

    Out-of-reach points give the stretched arm pointing at them.
    """
    bx, by, bz = config.base
    l1, l2 = config.link_lengths
    dx, dy, dz = x - bx, y - by, config.coil_height - bz
    yaw = math.atan2(dy, dx)
    r = math.hypot(dx, dy)
    d = min(math.hypot(r, dz), l1 + l2 - 1e-9)
    c2 = max(-1.0, min(1.0, (d * d - l1 * l1 - l2 * l2) / (2 * l1 * l2)))
    elbow = math.acos(c2)  # elbow bends down (forearm below the upper-arm line)
    shoulder = math.atan2(dz, r) + math.atan2(l2 * math.sin(elbow), l1 + l2 * c2)
    return yaw, shoulder, elbow


def phantom_points(
    config: SlaveConfig, yaw: float, shoulder: float, elbow: float
) -> list[tuple[float, float, float]]:
    """Base, elbow and coil positions in 3-D of the display arm (forward kinematics)."""
    bx, by, bz = config.base
    l1, l2 = config.link_lengths
    cy, sy = math.cos(yaw), math.sin(yaw)
    r1, z1 = l1 * math.cos(shoulder), l1 * math.sin(shoulder)
    r2, z2 = r1 + l2 * math.cos(shoulder - elbow), z1 + l2 * math.sin(shoulder - elbow)
    return [
        (bx, by, bz),
        (bx + r1 * cy, by + r1 * sy, bz + z1),
        (bx + r2 * cy, by + r2 * sy, bz + z2),
    ]
