"""The play field: table, boxes A and B with walls, the metal token, and the coil on the slave.

pymunk holds the table edges and box walls (static segments) and the token (a dynamic disc). The
coil is charged when the end-effector is over box A and near the token: the token is lifted out of
the space and moves with the end-effector, adding its mass to the slave's. The coil is discharged
when the end-effector is over box B: the token drops back into the space with the end-effector's
velocity and slides on the box's floor until the floor's kinetic Coulomb friction stops it,
bouncing off the walls (pymunk contacts, with the token's restitution and friction). The fall
from the coil to the floor is not modelled (see docs/method.md, "The token's release"). The
space is stepped only while the token is loose on the table.
"""

from __future__ import annotations

import math
from enum import StrEnum

import pymunk

from app.config import BoxConfig, FieldConfig
from app.sim.slave import SlaveRobot

GRAVITY = 9.81  # standard gravity [m/s^2]: the floor carries the token's weight m g
WALL_CATEGORY = 0b01
TOKEN_CATEGORY = 0b10
_WALL_THICKNESS = 0.002


class TokenState(StrEnum):
    """Where the token is in the pick-and-place game."""

    READY = "ready"  # resting in box A
    CARRIED = "carried"  # held by the charged coil
    PLACED = "placed"  # dropped over box B


def _box_walls(space: pymunk.Space, box: BoxConfig) -> None:
    cx, cy = box.center
    h = box.half_size
    corners = [(cx - h, cy - h), (cx + h, cy - h), (cx + h, cy + h), (cx - h, cy + h)]
    for a, b in zip(corners, corners[1:] + corners[:1], strict=True):
        seg = pymunk.Segment(space.static_body, a, b, _WALL_THICKNESS)
        seg.filter = pymunk.ShapeFilter(categories=WALL_CATEGORY)
        seg.friction = seg.elasticity = 1.0  # pymunk multiplies: the token's values hold
        space.add(seg)


class PlayField:
    """Boxes, table edges and token in a pymunk space; the coil logic runs once per step."""

    def __init__(self, config: FieldConfig, slave: SlaveRobot) -> None:
        self.config = config
        self.space = space = pymunk.Space()
        self._slave = slave
        w, d = config.table_size
        table = [(-w / 2, -d / 2), (w / 2, -d / 2), (w / 2, d / 2), (-w / 2, d / 2)]
        for a, b in zip(table, table[1:] + table[:1], strict=True):
            seg = pymunk.Segment(space.static_body, a, b, _WALL_THICKNESS)
            seg.filter = pymunk.ShapeFilter(categories=WALL_CATEGORY)
            seg.friction = seg.elasticity = 1.0
            space.add(seg)
        _box_walls(space, config.box_a)
        _box_walls(space, config.box_b)
        r = config.token_radius
        self.token = pymunk.Body(
            config.token_mass, pymunk.moment_for_circle(config.token_mass, 0, r)
        )
        self._token_shape = pymunk.Circle(self.token, r)
        # against a wall: Coulomb friction mu and restitution e (pymunk's contact model; the
        # walls' 1.0 make the products these)
        self._token_shape.friction = config.token_floor_friction
        self._token_shape.elasticity = config.token_restitution
        self._token_shape.filter = pymunk.ShapeFilter(categories=TOKEN_CATEGORY, mask=WALL_CATEGORY)
        space.add(self.token, self._token_shape)
        # An optional viscous drag, m v' = -c v: over a step the velocity (and spin) decays by
        # exp(-c/m dt), which is pymunk's space damping raised to dt (the token is the space's
        # only moving body). None by default: the floor's Coulomb friction is _floor_friction.
        space.damping = math.exp(-config.token_friction / config.token_mass)
        self._slide_decel = config.token_floor_friction * GRAVITY  # mu g [m/s^2]
        # a spinning disc on a floor with uniform pressure: friction torque (2/3) mu m g r on
        # I = m r^2 / 2 gives the angular deceleration (4/3) mu g / r [rad/s^2]
        self._spin_decel = 4.0 / 3.0 * self._slide_decel / r
        self.release_speed: float | None = None  # the slave's speed when the coil let go
        self._carried = False
        self._a_zone = (config.box_a.center, config.box_a.half_size - r)
        self._b_zone = (config.box_b.center, config.box_b.half_size - r)
        self.state = TokenState.READY
        self.pick_time: float | None = None
        self.drop_time: float | None = None
        self.reset()

    def reset(self) -> None:
        """Token at rest in the centre of box A, coil discharged."""
        self._release()
        self.token.position = self.config.box_a.center
        self.token.velocity = (0.0, 0.0)
        self.token.angular_velocity = 0.0
        self.state = TokenState.READY
        self.pick_time = None
        self.drop_time = None
        self.release_speed = None

    def _attach(self) -> None:
        self.space.remove(self.token, self._token_shape)
        self._slave.mass = self._slave.config.mass + self.config.token_mass
        self._carried = True

    def _release(self) -> None:
        if not self._carried:
            return
        self._slave.mass = self._slave.config.mass
        self.token.position = self._slave.position
        self.token.velocity = vx, vy = self._slave.velocity
        self.release_speed = math.hypot(vx, vy)
        self.token.angular_velocity = 0.0
        self.space.add(self.token, self._token_shape)
        self._carried = False

    def update_coil(self, x: float, y: float, t: float) -> None:
        """Charge the coil over box A near the token, discharge it over box B."""
        if self.state is TokenState.READY:
            (cx, cy), h = self._a_zone
            if abs(x - cx) <= h and abs(y - cy) <= h:
                tp = self.token.position
                if math.hypot(x - tp.x, y - tp.y) <= self.config.token_radius:
                    self._attach()
                    self.state = TokenState.CARRIED
                    self.pick_time = t
        elif self.state is TokenState.CARRIED:
            (cx, cy), h = self._b_zone
            if abs(x - cx) <= h and abs(y - cy) <= h:
                self._release()
                self.state = TokenState.PLACED
                self.drop_time = t

    @property
    def token_position(self) -> tuple[float, float]:
        """Token centre [m]; a carried token is under the coil."""
        if self._carried:
            return self._slave.position
        p = self.token.position
        return p.x, p.y

    def step(self, dt: float) -> None:
        """Advance the loose token (floor friction, then contacts with the walls)."""
        if not self._carried:
            self._floor_friction(dt)
            self.space.step(dt)

    def _floor_friction(self, dt: float) -> None:
        """Kinetic Coulomb friction of the floor on the sliding token over one step (explicit):
        m dv/dt = -mu m g v/|v|, so |v| falls by mu g dt and stops at zero (then static friction
        holds it); its spin falls likewise by (4/3) mu g / r dt."""
        body = self.token
        vx, vy = body.velocity
        w = body.angular_velocity
        if vx == 0.0 and vy == 0.0 and w == 0.0:
            return
        speed, dv = math.hypot(vx, vy), self._slide_decel * dt
        scale = 0.0 if speed <= dv else (speed - dv) / speed
        body.velocity = vx * scale, vy * scale
        dw = self._spin_decel * dt
        body.angular_velocity = 0.0 if abs(w) <= dw else w - math.copysign(dw, w)

    def token_in_box_b(self) -> bool:
        """True if the token lies within box B's walls."""
        x, y = self.token_position
        return self.config.box_b.contains(x, y, margin=0.0)
