"""Slave robot: the end-effector of a Phantom-Premium-like arm over the play field.

Its dynamics (2) are those of a planar point mass with viscous friction,
``m_s x_s'' + b_s x_s' = F_s + F_ext,s``, integrated with semi-implicit Euler (the scheme pymunk
uses) in plain floats: the end-effector moves above the table and touches nothing, so it needs no
contact solver; the token it carries adds its mass. Joint angles of a 3-link arm (base yaw,
shoulder, elbow) are derived for the 3-D view.
"""

from __future__ import annotations

import math

from app.config import SlaveConfig


class SlaveRobot:
    """The slave end-effector's state and dynamics."""

    def __init__(self, config: SlaveConfig) -> None:
        self.config = config
        self.mass = config.mass
        self.friction = config.friction
        self.x = self.y = self.vx = self.vy = 0.0

    @property
    def position(self) -> tuple[float, float]:
        """End-effector position [m]."""
        return self.x, self.y

    @property
    def velocity(self) -> tuple[float, float]:
        """End-effector velocity [m/s]."""
        return self.vx, self.vy

    def reset_at(self, x: float, y: float) -> None:
        """Place the end-effector at rest, carrying nothing."""
        self.x, self.y, self.vx, self.vy = x, y, 0.0, 0.0
        self.mass = self.config.mass

    def step(self, fx: float, fy: float, dt: float) -> None:
        """Advance one period under actuator plus external force (fx, fy), (2)."""
        inv_m = dt / self.mass
        self.vx += (fx - self.friction * self.vx) * inv_m
        self.vy += (fy - self.friction * self.vy) * inv_m
        self.x += self.vx * dt
        self.y += self.vy * dt

    def joint_angles(self) -> tuple[float, float, float]:
        """(yaw, shoulder pitch, elbow) of a Phantom-like arm reaching the coil position [rad]."""
        return phantom_joint_angles(self.config, self.x, self.y)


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
