"""The 3-D scene: the play table with boxes A and B and the token, the master arm in its own area
beside the field with the child's springs, the Phantom-like slave arm over the field, the
therapist's draggable handle, live traces, and the moving target with its T-N frame.

Field coordinates are the task frame of the core (metres, X1 right, X2 away from the child, z up,
table top at z = 0). The master works in the same task coordinates; it is drawn shifted by
``MASTER_OFFSET`` so that it stands beside the field instead of under it.
"""

from __future__ import annotations

import math

import numpy as np
import viser

from app.config import Scenario
from app.console.shapes import lift, link_pose, polyline, spring
from app.kinds import RecordingKind
from app.sim.field import TokenState
from app.sim.slave import phantom_points
from app.sim.therapist import drop_zone_half
from app.sim.world import Pose, World

MASTER_OFFSET = np.array([-0.42, 0.35])  # the master's own area, behind the table to its left [m]
MASTER_AREA = (0.5, 0.5)  # the master's plate (width, depth) [m], from 0.12 m behind its base
HAND_HEIGHT = 0.002  # the therapist's handle and hand: on the table, just above B's floor [m]
# The handle is drei's PivotControls (viser's transform controls) with its plane square only.
# Not ``fixed``, its size is in metres: the square, side HANDLE_SCALE * 0.225, is centred at
# HANDLE_SCALE * 1.7 / 7 along X1 and X2 from the gizmo's origin (drei's PlaneSlider). The gizmo
# sits in a frame shifted back by that much, so the square's centre is the hand: the point a
# therapist presses is the point that goes where they put it, in every view and zoom.
HANDLE_SCALE = 0.1  # [m]: a 22.5 mm square, about the coil's size
SQUARE_SIDE = 0.225 * HANDLE_SCALE  # [m]
SQUARE_OFFSET = HANDLE_SCALE * 1.7 / 7  # the square's centre from the gizmo's origin [m]
HANDLE_OPACITY = 0.75  # the square is see-through: the table under it shows
HAND_RADIUS = 0.005  # the pink "your hand" ball [m]
LINK_RADIUS = 0.012
COIL_HEIGHT = 0.012  # the coil as drawn [m]
TRACE_SPACING = 0.002  # a live trace keeps a point every 2 mm of path
SLAVE_OPACITY = 0.4  # the slave's links and coil are see-through: box B and the token show
BOX_LABEL_SCALE, ROBOT_LABEL_SCALE = 2.0, 1.3  # labels' size, in units of viser's 12 px

WOOD, BOX_A, BOX_B = (235, 218, 190), (160, 110, 70), (60, 170, 90)  # A brown: the handle is blue
TOKEN, METAL, MASTER, SLAVE = (200, 60, 50), (150, 150, 160), (240, 150, 40), (90, 90, 110)
HAND, CHILD, TRACE_M, TRACE_S = (220, 50, 160), (120, 120, 255), (240, 150, 40), (40, 40, 40)
TANGENTIAL, NORMAL, TARGET = (220, 40, 40), (40, 170, 60), (255, 200, 0)
# the handle as the browser draws it: drei's PivotControls' square in the X1-X2 plane in its
# default colour (viser's add_transform_controls has no colour option), yellow under the pointer
HANDLE_SQUARE, HANDLE_HOVERED = (32, 128, 255), (255, 255, 64)
DROP_ZONE = (255, 255, 255)  # the outline in B within which the coil drops the token
CLOCK_LABEL_SCALE = 2.4  # the countdown over the table, in units of viser's 12 px


def to_master_area(xy) -> np.ndarray:
    """Where a task-frame point of the master is drawn."""
    return np.asarray(xy, float) + MASTER_OFFSET


def master_area(scenario: Scenario) -> tuple[float, float, float, float]:
    """The master's plate as drawn: (x0, x1, y0, y1) [m] in the scene."""
    bx, by = to_master_area(scenario.master.base)
    w, d = MASTER_AREA
    return bx - w / 2, bx + w / 2, by + 0.3 - d / 2, by + 0.3 + d / 2


class RobotScene:
    """Scene nodes of the field and both robots, posed from a :class:`Pose`."""

    GROUPS = ("/field", "/master", "/child", "/slave", "/therapist", "/live")

    def __init__(self, server: viser.ViserServer, scenario: Scenario) -> None:
        self.server = server
        self.scenario = scenario
        scene = server.scene
        scene.set_up_direction("+z")
        scene.configure_environment_map(hdri=None)  # software WebGL freezes on the default map
        scene.configure_default_lights(cast_shadow=False)  # shadows cost software WebGL ~10x
        scene.add_light_ambient("/light/ambient", intensity=1.2)
        scene.add_light_directional("/light/sun", intensity=1.5, position=(0.3, -0.5, 1.0))
        scene.add_grid("/ground", width=2.0, height=2.0, plane="xy", position=(0, 0, -0.03))
        self._drag_handler = None
        self._build()

    def _build(self) -> None:
        """Every node that depends on the scenario's geometry."""
        scene = self.server.scene
        for group in self.GROUPS:
            scene.add_frame(group, show_axes=False)
        self._build_field()
        self._build_master()
        self._build_slave()
        self._build_hand()
        self.traces_wanted = getattr(self, "traces_wanted", True)
        self._trace_master: list[np.ndarray] = []
        self._trace_slave: list[np.ndarray] = []
        self.traces = scene.add_line_segments(
            "/live/trace_master", polyline(np.zeros((2, 3))), TRACE_M, thickness=0.0025
        )
        self.traces_slave = scene.add_line_segments(
            "/live/trace_slave", polyline(np.zeros((2, 3))), TRACE_S, thickness=0.0015
        )
        self.target = scene.add_icosphere("/live/target", radius=0.007, color=TARGET)
        self.frame = scene.add_line_segments(
            "/live/tn_frame",
            np.zeros((2, 2, 3)),
            np.array([[TANGENTIAL, TANGENTIAL], [NORMAL, NORMAL]], np.uint8),
            thickness=0.004,
        )
        self.show_assist(False)
        self.show_traces(self.traces_wanted)
        self.draw_rest()

    # --- building -----------------------------------------------------------------------------
    def _build_field(self) -> None:
        scene, f = self.server.scene, self.scenario.field
        w, d = f.table_size
        scene.add_box("/field/table", color=WOOD, dimensions=(w, d, 0.02), position=(0, 0, -0.01))
        for name, box, color in (("A", f.box_a, BOX_A), ("B", f.box_b, BOX_B)):
            cx, cy = box.center
            h = box.half_size
            scene.add_box(
                f"/field/box_{name}/floor", color=color, dimensions=(2 * h, 2 * h, 0.001),
                position=(cx, cy, 0.0005),
            )  # fmt: skip
            for i, (dx, dy, sx, sy) in enumerate(
                ((h, 0, 0.003, 2 * h), (-h, 0, 0.003, 2 * h), (0, h, 2 * h, 0.003),
                 (0, -h, 2 * h, 0.003))
            ):  # fmt: skip
                scene.add_box(
                    f"/field/box_{name}/wall_{i}", color=color, dimensions=(sx, sy, 0.008),
                    position=(cx + dx, cy + dy, 0.004),
                )  # fmt: skip
            scene.add_label(
                f"/field/box_{name}/label", name, position=(cx, cy - h - 0.008, 0.01),
                font_screen_scale=BOX_LABEL_SCALE, anchor="top-center",
            )  # fmt: skip
        (cx, cy), h = f.box_b.center, drop_zone_half(f)
        zone = np.array([(cx - h, cy - h), (cx + h, cy - h), (cx + h, cy + h), (cx - h, cy + h)])
        scene.add_line_segments(
            "/field/box_B/drop_zone", polyline(lift(np.vstack([zone, zone[:1]]), 0.0012)),
            DROP_ZONE, thickness=0.0015,
        )  # fmt: skip
        w, d = f.table_size
        self.clock = scene.add_label(
            "/field/clock", "", position=(0.0, d / 2 + 0.01, 0.02),
            font_screen_scale=CLOCK_LABEL_SCALE, anchor="bottom-center", visible=False,
        )  # fmt: skip
        self.token = scene.add_cylinder(
            "/field/token", radius=f.token_radius, height=0.005, color=TOKEN,
            position=(*f.box_a.center, 0.0025),
        )  # fmt: skip

    def _build_master(self) -> None:
        scene, m = self.server.scene, self.scenario.master
        bx, by = to_master_area(m.base)
        x0, x1, y0, y1 = master_area(self.scenario)
        scene.add_box(
            "/master/plate", color=(225, 225, 230), dimensions=(x1 - x0, y1 - y0, 0.01),
            position=((x0 + x1) / 2, (y0 + y1) / 2, -0.005),
        )  # fmt: skip
        scene.add_cylinder(
            "/master/base", radius=0.04, height=0.04, color=METAL, position=(bx, by, 0.02)
        )
        l1, l2 = m.link_lengths
        self.master_links = [
            scene.add_cylinder(f"/master/link_{i}", radius=LINK_RADIUS, height=length, color=MASTER)
            for i, length in enumerate((l1, l2))
        ]
        self.master_elbow = scene.add_cylinder(
            "/master/elbow", radius=0.018, height=0.03, color=METAL
        )
        self.master_handle = scene.add_cylinder(
            "/master/handle", radius=0.012, height=0.07, color=MASTER
        )
        self.master_knob = scene.add_icosphere("/master/knob", radius=0.02, color=MASTER)
        self.springs = [
            scene.add_line_segments(
                f"/child/spring_{i}", polyline(np.zeros((2, 3))), CHILD, thickness=0.003
            )
            for i in range(2)
        ]
        self.anchors = [
            scene.add_icosphere(f"/child/anchor_{i}", radius=0.01, color=CHILD) for i in range(2)
        ]
        scene.add_label(
            "/master/label", "master (child)", position=(bx, by + 0.55, 0.01),
            font_screen_scale=ROBOT_LABEL_SCALE, anchor="bottom-center",
        )  # fmt: skip
        self._place_anchors()

    def _place_anchors(self) -> None:
        for handle, anchor in zip(self.anchors, self.scenario.child.anchors, strict=True):
            handle.position = (*to_master_area(anchor), 0.05)

    def _build_slave(self) -> None:
        scene, s = self.server.scene, self.scenario.slave
        bx, by, bz = s.base
        scene.add_cylinder(
            "/slave/base", radius=0.05, height=bz, color=SLAVE, position=(bx, by, bz / 2)
        )
        l1, l2 = s.link_lengths
        self.slave_links = [
            scene.add_cylinder(
                f"/slave/link_{i}", radius=0.009, height=length, color=SLAVE, opacity=SLAVE_OPACITY
            )
            for i, length in enumerate((l1, l2))
        ]
        self.coil = scene.add_cylinder(
            "/slave/coil", radius=0.012, height=COIL_HEIGHT, color=METAL, opacity=SLAVE_OPACITY
        )
        scene.add_label(
            "/slave/label", "slave (field)", position=(bx, by, bz + 0.01),
            font_screen_scale=ROBOT_LABEL_SCALE, anchor="bottom-center",
        )  # fmt: skip

    def _build_hand(self) -> None:
        scene, f = self.server.scene, self.scenario.field
        # the gizmo's frame: shifted so that the square's centre is at the control's position
        scene.add_frame(
            "/therapist/square", show_axes=False, position=(-SQUARE_OFFSET, -SQUARE_OFFSET, 0.0)
        )
        self._add_hand_control((*f.box_a.center, HAND_HEIGHT), visible=False)
        self.hand_knob = scene.add_icosphere(
            "/therapist/knob", radius=HAND_RADIUS, color=HAND, visible=False
        )
        self.coupling = scene.add_line_segments(
            "/therapist/coupling", polyline(np.zeros((2, 3))), HAND, thickness=0.002, visible=False
        )

    def _limits_from(self, position) -> tuple[tuple[float, float], ...]:
        """The table as translation limits of a handle shown at ``position``: the browser's
        gizmo limits the offset dragged from where it appeared, not the absolute position."""
        w, d = self.scenario.field.table_size
        x, y = float(position[0]), float(position[1])
        return ((-w / 2 - x, w / 2 - x), (-d / 2 - y, d / 2 - y), (0.0, 0.0))

    def _add_hand_control(self, position: tuple[float, float, float], visible: bool) -> None:
        # the square alone (no arrows, no rings) in the table plane, see-through; depth-tested, so
        # that the pink hand ball at its middle is seen (the see-through arm does not hide it);
        # its position is the hand's (see SQUARE_OFFSET)
        self.hand_control = self.server.scene.add_transform_controls(
            "/therapist/square/hand", scale=HANDLE_SCALE, fixed=False, line_width=3.0,
            active_axes=(True, True, False), disable_axes=True, disable_rotations=True,
            disable_sliders=False, depth_test=True, opacity=HANDLE_OPACITY,
            translation_limits=self._limits_from(position), position=position, visible=visible,
        )  # fmt: skip
        if self._drag_handler is not None:
            self.hand_control.on_update(self._drag_handler)

    # --- updating -----------------------------------------------------------------------------
    def set_drag_handler(self, handler) -> None:
        """The callback of the therapist's handle (kept across rebuilds of the scene)."""
        self._drag_handler = handler
        self.hand_control.on_update(handler)

    def set_scenario(self, scenario: Scenario) -> None:
        """Another session or child profile: the anchors move; a different table, boxes or
        robots rebuild the scene."""
        old, self.scenario = self.scenario, scenario
        if (old.field, old.master, old.slave) != (scenario.field, scenario.master, scenario.slave):
            with self.server.atomic():
                for group in self.GROUPS:
                    self.server.scene.remove_by_name(group)
                self._build()
        else:
            self._place_anchors()

    def place_hand_control(self, position: tuple[float, float, float]) -> None:
        """Put the therapist's handle at ``position``, unrotated (a correction sent to all)."""
        self.hand_control.wxyz = (1.0, 0.0, 0.0, 0.0)
        self.hand_control.position = position

    def reset_hand_control(self, position: tuple[float, float, float]) -> None:
        """A new handle at ``position`` (one a client broke, e.g. with a 2-number position)."""
        visible = self.hand_control.visible
        self.hand_control.remove()
        self._add_hand_control(position, visible)

    def show_hand(self, visible: bool, at: tuple[float, float] | None = None) -> None:
        """Show the therapist's handle (during a demonstration), optionally moved to ``at``."""
        if at is not None:
            self.hand_control.translation_limits = self._limits_from(at)
            self.hand_control.position = (*at, HAND_HEIGHT)
            self.hand_knob.position = (*at, HAND_HEIGHT + HAND_RADIUS)
        for node in (self.hand_control, self.hand_knob, self.coupling, self.clock):
            node.visible = visible

    def show_clock(self, text: str) -> None:
        """The countdown over the table's far edge (shown with the handle)."""
        if self.clock.text != text:
            self.clock.text = text

    def show_assist(self, visible: bool) -> None:
        """Show the moving target and the T-N frame (during an assisted run)."""
        self.target.visible = visible
        self.frame.visible = visible

    def show_traces(self, visible: bool) -> None:
        """Show or hide the live traces of both robots (the last trial's or run's path)."""
        self.traces_wanted = bool(visible)
        self.traces.visible = self.traces_slave.visible = self.traces_wanted

    def draw_rest(self) -> None:
        """Both robots and the token where a trial starts (child and slave at A, token in A):
        drawn when the scene is built, so the first frame is right."""
        with self.server.atomic():
            pose = World(self.scenario).pose()
            self._pose_master(pose)
            self._pose_slave(pose)
            self._pose_token(pose)

    def clear_traces(self) -> None:
        self._trace_master, self._trace_slave = [], []
        self.traces.points = polyline(np.zeros((2, 3)))
        self.traces_slave.points = polyline(np.zeros((2, 3)))

    def draw_pose(self, pose: Pose) -> None:
        """Every moving node at one instant, sent to the clients as one batch."""
        with self.server.atomic():
            self._pose_master(pose)
            self._pose_slave(pose)
            self._pose_token(pose)
            if pose.mode is RecordingKind.DEMONSTRATION:
                hand = (*pose.hand, HAND_HEIGHT + HAND_RADIUS)  # the ball lies on the table
                self.hand_knob.position = hand
                self.coupling.points = polyline(np.array([hand, (*pose.slave, hand[2])]))
            if pose.mode is RecordingKind.ASSISTED:
                self._pose_frame(pose)
            self._extend_traces(pose)

    def _pose_master(self, pose: Pose) -> None:
        base = np.array([*to_master_area(self.scenario.master.base), 0.03])
        elbow = np.array([*to_master_area(pose.master_elbow), 0.03])
        handle = np.array([*to_master_area(pose.handle), 0.03])
        for node, (a, b) in zip(self.master_links, ((base, elbow), (elbow, handle)), strict=True):
            node.position, node.wxyz = link_pose(a, b)
        self.master_elbow.position = elbow
        self.master_handle.position = handle + (0, 0, 0.035)
        self.master_knob.position = handle + (0, 0, 0.075)
        for node, anchor in zip(self.springs, self.scenario.child.anchors, strict=True):
            node.points = spring((*to_master_area(anchor), 0.05), handle + (0, 0, 0.05))

    def _pose_slave(self, pose: Pose) -> None:
        base, elbow, coil = (
            np.array(p) for p in phantom_points(self.scenario.slave, *pose.slave_joints)
        )
        for node, (a, b) in zip(self.slave_links, ((base, elbow), (elbow, coil)), strict=True):
            node.position, node.wxyz = link_pose(a, b)
        self.coil.position = coil

    def _pose_token(self, pose: Pose) -> None:
        z = 0.0025
        if pose.token_state is TokenState.CARRIED:  # drawn on top of the coil, to be seen
            z = self.scenario.slave.coil_height + COIL_HEIGHT / 2 + 0.003
        self.token.position = (*pose.token, z)

    def _pose_frame(self, pose: Pose) -> None:
        tx, ty = pose.target
        c, s = math.cos(pose.heading), math.sin(pose.heading)
        o = np.array([tx, ty, 0.004])
        length = 0.05
        self.target.position = o
        self.frame.points = np.array(
            [[o, o + (length * c, length * s, 0)], [o, o + (-length * s, length * c, 0)]]
        )

    def _extend_traces(self, pose: Pose) -> None:
        for trace, node, xy, z in (
            (self._trace_master, self.traces, to_master_area(pose.handle), 0.031),
            (self._trace_slave, self.traces_slave, np.asarray(pose.slave), 0.002),
        ):
            point = lift(xy, z)[0]
            if trace and np.hypot(*(point[:2] - trace[-1][:2])) < TRACE_SPACING:
                continue
            trace.append(point)
            node.points = polyline(np.array(trace))
