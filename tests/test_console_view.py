"""The 3-D view without a browser: the robots drawn at rest from the first frame, the camera's
views, the colour key, the trace switch and the carried token."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from app.console import camera
from app.console.camera import View
from app.console.layers import COLORS, LAYER_HINTS, LAYER_LABELS
from app.console.panels.view import KEY, colour_key
from app.console.scene import (
    COIL_HEIGHT,
    DROP_ZONE,
    HAND,
    HAND_HEIGHT,
    HANDLE_SQUARE,
    SQUARE_OFFSET,
    SQUARE_SIDE,
    master_area,
    to_master_area,
)
from app.sim.field import PlayField, TokenState
from app.sim.slave import SlaveRobot
from app.sim.world import World


def node(console, name):
    return console.server.scene._handle_from_node_name[name]


def test_the_robots_are_drawn_at_rest_from_the_first_frame(console):
    scenario = console.state.scenario
    ax, ay = scenario.field.box_a.center
    x0, x1, y0, y1 = master_area(scenario)
    knob = node(console, "/master/knob").position
    assert x0 < knob[0] < x1 and y0 < knob[1] < y1  # the master's handle over its own area
    assert tuple(knob[:2]) == pytest.approx(tuple(to_master_area((ax, ay))))  # the child at A
    rest = World(scenario).pose()
    for i in range(2):  # the links lie along the arm, not standing upright
        assert not np.allclose(node(console, f"/master/link_{i}").wxyz, (1, 0, 0, 0))
    elbow = node(console, "/master/elbow").position
    assert tuple(elbow[:2]) == pytest.approx(tuple(to_master_area(rest.master_elbow)))
    coil = node(console, "/slave/coil").position
    assert tuple(coil[:2]) == pytest.approx((ax, ay), abs=1e-9)  # the slave over box A
    assert tuple(node(console, "/field/token").position[:2]) == pytest.approx((ax, ay))


def test_a_carried_token_is_drawn_on_top_of_the_coil(console):
    scenario = console.state.scenario
    pose = World(scenario).pose()
    carried = type(pose)(**{**pose.__dict__, "token_state": TokenState.CARRIED})
    console.owner.call(console.scene.draw_pose, carried)
    token = node(console, "/field/token").position
    coil = node(console, "/slave/coil").position
    assert token[2] > coil[2] + COIL_HEIGHT / 2  # above the coil's top, so it is seen


def test_the_views_frame_the_table_and_zoom_around_it(console):
    scenario = console.state.scenario
    w, d = scenario.field.table_size
    task, top = camera.view_of(scenario, View.TASK), camera.view_of(scenario, View.TOP)
    # every view orbits a point on the table: zooming moves towards it
    for pose in (task, top):
        x, y, z = pose.look_at
        assert abs(x) <= w / 2 and abs(y) <= d / 2 and z == 0.0
    # the top view looks straight down at the table's centre, the table filling 80 % of it,
    # from high up with a long lens: the slave's upper link is drawn near its true width
    direction = np.subtract(top.look_at, top.position) / top.distance
    assert direction == pytest.approx((0, 0, -1), abs=1e-2)
    assert max(w, d) / (2 * top.distance * math.tan(top.fov / 2)) == pytest.approx(0.8)
    elbow_height = 0.3  # above the slave's elbow at A or B (0.25 m): magnified < 1.3 x
    assert top.distance / (top.distance - elbow_height) < 1.3
    # the task view is from the child's side, above the table, and new tabs start with it
    assert task.position[1] < -d / 2 and task.position[2] > 0
    assert tuple(console.server.initial_camera.look_at) == pytest.approx(task.look_at)
    assert console.server.initial_camera.fov == pytest.approx(task.fov)


def test_the_default_view_frames_the_table_large_with_both_robots(console):
    """In the 3-D area of a 1440x900 window (the panel docked) the play table spans 56 % of
    the width, the master's plate and the slave's arm in view (the pinhole projection checked
    against a hand-made point first)."""
    scenario = console.state.scenario
    task = camera.view_of(scenario, View.TASK)
    width, height = camera.VIEW_PX
    (centre,) = camera.project(task, [task.look_at])
    assert centre == pytest.approx((width / 2, height / 2))  # the orbit point mid-view
    w, d = scenario.field.table_size
    table = camera.project(task, [(x, y, 0) for x in (-w / 2, w / 2) for y in (-d / 2, d / 2)])
    assert np.ptp(table[:, 0]) == pytest.approx(camera.TABLE_SHARE * width, rel=1e-3)
    assert 0.55 <= camera.TABLE_SHARE <= 0.6
    x0, x1, y0, y1 = master_area(scenario)
    plate = [(x, y, 0) for x in (x0, x1) for y in (y0, y1)]
    slave = [node(console, f"/slave/{n}").position for n in ("base", "link_0", "coil")]
    for u, v in camera.project(task, [*plate, *slave]):
        assert 0 < u < width and 0 < v < height
    assert (table >= 0).all() and (table[:, 0] <= width).all() and (table[:, 1] <= height).all()


def test_the_slave_arm_is_see_through_and_the_box_labels_large(console):
    for name in ("link_0", "link_1", "coil"):
        assert node(console, f"/slave/{name}").opacity < 0.6
    for box in ("A", "B"):
        assert node(console, f"/field/box_{box}/label").font_screen_scale >= 2.0


def test_the_words_for_the_handle_are_the_colours_drawn(console):
    """The handle is drei's plane square alone (blue), the hand a pink ball at its middle, the
    drop zone a white outline in B: the key and the trial's words say so, and name no arrows."""
    text = colour_key()
    for color in (HANDLE_SQUARE, HAND, DROP_ZONE):
        r, g, b = color
        assert f"background:rgb({r},{g},{b})" in text
    assert not re.search(r"\barrow", text)
    console.demonstrate.start_trial()
    status = console.demonstrate.status.content
    console.demonstrate.cancel_trial()
    said = [m.body for m in console.messages if m.title == "Trial started"]
    for words in (status, said[-1]):
        assert "blue square" in words and "pink ball at its middle" in words
        assert "drop zone drawn in B" in words and not re.search(r"\barrow", words)


def test_one_name_per_layer_and_the_paper_only_in_the_hints(console):
    boxes = console.learn.layer_boxes
    for name, label in LAYER_LABELS.items():
        assert boxes[name].label == label and boxes[name].hint == LAYER_HINTS[name]
        assert not any(term in label for term in ("GMM", "GMR", "σ"))
    assert any("GMR" in hint for hint in LAYER_HINTS.values())


def test_the_colour_key_names_every_layer_in_its_colour(console):
    text = console.view.key.content
    assert text == colour_key()
    for name, (r, g, b) in COLORS.items():
        line = next(line for line in text.split("\n") if LAYER_LABELS[name] in line)
        assert f"background:rgb({r},{g},{b})" in line
    assert len(text.split("\n")) == len(KEY)


def test_the_last_trace_can_be_hidden_and_stays_hidden(console):
    v = console.view
    assert console.scene.traces.visible
    v.show_trace.value = False  # as a click in the page does
    assert not console.scene.traces.visible and not console.scene.traces_slave.visible
    console.demonstrate.start_trial()
    console.demonstrate.cancel_trial()
    assert not console.scene.traces.visible
    v.show_trace.value = True
    assert console.scene.traces.visible


def test_a_new_session_shows_the_robots_at_rest_and_no_target(console):
    scene = console.scene
    pose = World(console.state.scenario).pose()
    moved = type(pose)(**{**pose.__dict__, "token": (0.1, -0.07), "slave": (0.1, -0.07)})
    console.owner.call(scene.draw_pose, moved)
    console.owner.call(scene.show_assist, True)
    console.sessions.new_session()
    assert tuple(node(console, "/field/token").position[:2]) == pytest.approx(pose.token)
    assert not scene.target.visible


def test_the_handle_is_a_square_whose_middle_is_the_hand(console):
    """drei's PlaneSlider draws the square centred at scale * 1.7 / 7 along X1 and X2 from the
    gizmo's origin; the gizmo's frame is shifted back by as much, so the square's middle (in
    metres, whatever the zoom) is the control's position, which is the hand."""
    hand = console.scene.hand_control
    assert not hand.fixed and hand.disable_axes and not hand.disable_sliders
    assert hand.active_axes == (True, True, False) and hand.disable_rotations
    assert hand.scale * 1.7 / 7 == pytest.approx(SQUARE_OFFSET)
    assert hand.scale * 0.225 == pytest.approx(SQUARE_SIDE)
    frame = node(console, "/therapist/square")
    assert hand.name.startswith("/therapist/square/")
    assert tuple(frame.position) == pytest.approx((-SQUARE_OFFSET, -SQUARE_OFFSET, 0.0))
    assert tuple(frame.wxyz) == pytest.approx((1.0, 0.0, 0.0, 0.0))
    assert hand.position[2] == pytest.approx(HAND_HEIGHT) and HAND_HEIGHT < 0.005  # on the table
    # the pink ball (your hand) is drawn at the square's middle, lying on the table
    console.demonstrate.start_trial()
    knob = node(console, "/therapist/knob")
    assert tuple(knob.position[:2]) == pytest.approx(tuple(hand.position[:2]))
    assert knob.position[2] - knob.radius == pytest.approx(HAND_HEIGHT)
    console.demonstrate.cancel_trial()


def test_the_drop_zone_is_drawn_where_the_coil_drops_the_token(console):
    """The white outline in B is the field's discharge zone: a coil just inside it drops the
    token, one just outside does not (app/sim/field.py decides, not the drawing)."""
    scenario = console.state.scenario
    points = np.asarray(node(console, "/field/box_B/drop_zone").points).reshape(-1, 3)
    (bx, by), eps = scenario.field.box_b.center, 1e-4
    h = float(np.abs(points[:, 0] - bx).max())
    assert np.abs(points[:, 1] - by).max() == pytest.approx(h)
    for inside, dropped in ((h - eps, True), (h + eps, False)):
        field = PlayField(scenario.field, SlaveRobot(scenario.slave))
        field.reset()
        ax, ay = scenario.field.box_a.center
        field.update_coil(ax, ay, 0.0)
        assert field.state is TokenState.CARRIED
        field.update_coil(bx + inside, by - inside, 1.0)
        assert (field.state is TokenState.PLACED) == dropped


def test_the_time_limit_is_set_in_the_console_and_counted_down(console):
    """*Time limit* sets the session's drag_time_limit (saved with its scenario), refuses a
    value out of the config's bounds, and the next trial counts down from it over the table."""
    demo = console.demonstrate
    demo.time_limit.value = 45.0  # as typed in the page
    assert console.state.scenario.trial.drag_time_limit == 45.0
    console.owner.call(console.state.flush)
    assert console.state.store.load("therapy").scenario.trial.drag_time_limit == 45.0
    demo.time_limit.value = 0.5  # the config's bound is exclusive: refused, put back
    assert console.state.scenario.trial.drag_time_limit == 45.0 and demo.time_limit.value == 45.0
    assert any("drag_time_limit" in m.body for m in console.messages if m.title == "Not done")
    demo.start_trial()
    assert console.loop.world.time_limit == 45.0 and demo.time_limit.disabled
    clock = console.scene.clock
    assert clock.visible and clock.text.startswith("45 s")
    assert "45 s" in demo.status.content
    demo.cancel_trial()
