"""The master's safety layer: bounded force, bounded speed, a workspace wall, and the E-stop.

Not part of the paper's method: it sits between the controllers (direct force reflection,
Fig. 2; the PID tracking x_des, Fig. 5) and the master's actuators, so no gains, child or
therapist can make the robot push harder, or be driven faster or further, than the limits of
:class:`~app.config.SafetyConfig` allow.

- **Commanded position** (assisted runs): x_des is kept inside the workspace and moves at most
  ``master_speed_limit`` per second; the PID then tracks that.
- **Commanded force**, in order: outside the workspace the outward part of the command is
  removed and a spring-damper wall pushes back in; above the speed limit the part of the command
  along the motion is removed and a brake ``brake_damping (|v| - v_max)`` acts against it;
  finally the force is saturated to ``master_force_limit``, so ``|F_m| <= limit`` always holds.
"""

from __future__ import annotations

import math

from app.config import FieldConfig, SafetyConfig


class MasterSafety:
    """Limits the master's commands; one instance per world, reset at every run."""

    def __init__(self, config: SafetyConfig, field: FieldConfig) -> None:
        self.config = config
        self.force_limit = config.master_force_limit
        self.speed_limit = config.master_speed_limit
        w, d = field.table_size
        m = config.workspace_margin
        self.bounds = (-w / 2 - m, w / 2 + m, -d / 2 - m, d / 2 + m)  # x_min, x_max, y_min, y_max
        self._last: tuple[float, float] | None = None

    def reset(self, x: float, y: float) -> None:
        """A new run with the handle at (x, y): the commanded position starts there."""
        self._last = self.clamp_position(x, y)

    def clamp_position(self, x: float, y: float) -> tuple[float, float]:
        """(x, y) moved into the workspace."""
        x0, x1, y0, y1 = self.bounds
        return min(max(x, x0), x1), min(max(y, y0), y1)

    def inside(self, x: float, y: float) -> bool:
        """True if (x, y) lies in the workspace (border included)."""
        x0, x1, y0, y1 = self.bounds
        return x0 <= x <= x1 and y0 <= y <= y1

    def limit_target(
        self, x: float, y: float, vx: float, vy: float, dt: float
    ) -> tuple[float, float, float, float]:
        """The commanded position x_des and its velocity, kept in the workspace and moving at
        most ``speed_limit`` from the last commanded position. A non-finite target holds the
        last commanded position."""
        finite = all(map(math.isfinite, (x, y, vx, vy)))
        if self._last is not None:
            lx, ly = self._last
        else:  # no run started (used on its own): from the target, or the table's centre
            lx, ly = self.clamp_position(x, y) if finite else self.clamp_position(0.0, 0.0)
        if not finite:
            self._last = (lx, ly)
            return lx, ly, 0.0, 0.0
        cx, cy = self.clamp_position(x, y)
        if cx != x:  # held at the border: no velocity across it
            vx = 0.0
        if cy != y:
            vy = 0.0
        sx, sy = cx - lx, cy - ly
        step, step_max = math.hypot(sx, sy), self.speed_limit * dt
        if step > step_max:  # catching up at the limit, towards the target
            dx, dy = _scaled(sx, sy, step, step_max)
            cx, cy = lx + dx, ly + dy
            vx, vy = _scaled(sx, sy, step, self.speed_limit)
        speed = math.hypot(vx, vy)
        if speed > self.speed_limit:
            vx, vy = _scaled(vx, vy, speed, self.speed_limit)
        self._last = (cx, cy)
        return cx, cy, vx, vy

    def limit_force(
        self, fx: float, fy: float, x: float, y: float, vx: float, vy: float
    ) -> tuple[float, float]:
        """The force sent to the actuators for command (fx, fy) at handle state (x, y, v)."""
        cfg = self.config
        x0, x1, y0, y1 = self.bounds
        # workspace wall: per axis, no outward command, a spring-damper pushes back in
        for axis, (pos, lo, hi, vel) in enumerate(((x, x0, x1, vx), (y, y0, y1, vy))):
            depth = pos - hi if pos > hi else pos - lo if pos < lo else 0.0
            if depth == 0.0:
                continue
            f = fx if axis == 0 else fy
            if f * depth > 0.0:  # pointing further out
                f = 0.0
            outward_speed = vel if vel * depth > 0.0 else 0.0
            f -= cfg.wall_stiffness * depth + cfg.wall_damping * outward_speed
            if axis == 0:
                fx = f
            else:
                fy = f
        # speed limit: above it the command may only brake
        speed = math.hypot(vx, vy)
        if speed > self.speed_limit:
            ux, uy = vx / speed, vy / speed
            along = fx * ux + fy * uy
            if along > 0.0:
                fx, fy = fx - along * ux, fy - along * uy
            brake = cfg.brake_damping * (speed - self.speed_limit)
            fx, fy = fx - brake * ux, fy - brake * uy
        # force limit: |F_m| <= master_force_limit, whatever came before
        n = math.hypot(fx, fy)
        if not math.isfinite(n):  # a fault upstream: command nothing rather than anything
            return 0.0, 0.0
        if n > self.force_limit:
            fx, fy = _scaled(fx, fy, n, self.force_limit)
        return fx, fy


def _scaled(x: float, y: float, norm: float, limit: float) -> tuple[float, float]:
    """(x, y) of length ``norm`` shortened to at most ``limit``: the factor first (no overflow
    of x * limit), then one ulp less while rounding leaves it a hair over."""
    s = limit / norm
    while math.hypot(x * s, y * s) > limit:
        s = math.nextafter(s, 0.0)
    return x * s, y * s
