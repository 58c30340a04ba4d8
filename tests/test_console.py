"""The console's callbacks on a real ViserServer (127.0.0.1, port 0), driven without a browser.

Each test calls the panels' named callbacks (or assigns GUI handle values, which fires their
handlers as a client's change would) and checks the core's state, the scene handles and the
session file on disk.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import threading
import time
import zipfile

import numpy as np
import pytest
from viser import UploadedFile
from viser_client import wait_until

from app.assist.presets import preset_words, table1, table1_presets
from app.config import ImpedanceGains
from app.console.panels.gains import CUSTOM
from app.console.scene import HAND_HEIGHT
from app.console.server import check_host, is_loopback, url_of
from app.console.state import ConsoleState
from app.export import COLUMNS
from app.session import Session
from app.sim.therapist import drop_zone_half
from app.store import SessionStore, parse_session


@pytest.fixture
def learnt(console):
    """A console whose session holds 5 scripted demonstrations and a model."""
    console.demonstrate.scripted_demonstrations()
    assert console.preview.wait_idle(10)
    return console


def saved(console):
    """The open session as read back from its file."""
    return console.state.store.load(console.state.session.name)


def errors(console):
    return [m for m in console.messages if m.kind == "error"]


def drag_line(console, start, end, seconds, rate_hz=20.0):
    """Feed drag positions at ~20 Hz along a straight line, as a browser would."""
    n = int(seconds * rate_hz)
    for i in range(1, n + 1):
        u = i / n
        console.demonstrate.drag_to(
            start[0] + u * (end[0] - start[0]), start[1] + u * (end[1] - start[1])
        )
        time.sleep(1.0 / rate_hz)


# --- launch ----------------------------------------------------------------------------------
def every_tenth_and_the_last(n: int) -> list[int]:
    """The samples a plot of a 1 kHz recording shows (100 Hz, and the last one)."""
    return sorted(set(range(0, n, 10)) | {n - 1})


def assert_fits(y0: float, y1: float, values: np.ndarray, decimals: int) -> None:
    """The y range [y0, y1] holds the values (as rounded for the legend) and fits them: at most
    one 1-2-5 step (a fifth to a half of their span) beyond them on each side."""
    v = np.round(np.asarray(values, float), decimals)
    lo, hi = float(v.min()), float(v.max())
    assert y0 <= lo and y1 >= hi, (y0, y1, lo, hi)
    span = max(hi - lo, 10.0 ** (1 - decimals))
    assert lo - y0 <= 0.5 * span + 1e-9 and y1 - hi <= 0.5 * span + 1e-9, (y0, y1, lo, hi)


def test_server_binds_loopback_and_names_a_new_session(console):
    assert console.server.get_host() == "127.0.0.1"
    assert console.server.get_port() > 0
    assert console.state.session.name == "therapy"
    assert console.state.store.names() == ["therapy"]  # saved at once
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.4")


# --- demonstrate -----------------------------------------------------------------------------
def test_dragged_demonstration_is_stored_when_the_token_reaches_b(console):
    field = console.state.scenario.field
    console.demonstrate.start_trial()
    assert console.loop.mode == "demonstration"
    assert console.scene.hand_control.visible
    assert console.demonstrate.finish_button.disabled is False
    drag_line(console, field.box_a.center, field.box_b.center, 2.5)
    assert console.loop.wait_idle(15)
    session = saved(console)
    assert len(session.trials) == 1
    trial = session.trials[0]
    assert trial.metrics.success and trial.drop_time is not None
    # the hand followed the drags to B, and held the slave there (pushing harder against the
    # child's pull: the hand is beyond the handle by F_th / k_c)
    hand = console.demonstrate.hand
    assert np.allclose(hand.drag_position(1e9)[:2], field.box_b.center, atol=1e-6)
    assert np.hypot(*(trial.slave_xy[-1] - np.array(field.box_b.center))) < 0.01
    k_c = console.state.scenario.therapist.coupling_stiffness
    beyond = trial.handle_xy[-1] - trial.slave_xy[-1]
    assert np.allclose(beyond, trial.f_therapist_xy[-1] / k_c, atol=2e-3)
    # one trial cannot be learnt from with K = 6 only if the data is too short; it is learnt
    assert session.model is not None and session.model.trial_ids == [1]
    assert not console.scene.hand_control.visible
    assert "| 1 | in B |" in console.demonstrate.trials_table.content


def test_a_dragged_trial_starts_its_clock_when_the_handle_first_moves(console):
    limit = console.state.scenario.trial.drag_time_limit
    d = console.demonstrate
    d.start_trial()
    time.sleep(0.3)  # finding the handle: the clock stands still
    assert console.loop.waiting and console.loop.sim_time() == 0.0
    assert console.loop.world.time_limit == limit > console.state.scenario.trial.time_limit
    assert "starts when the square moves" in d.status.content and d.clock.value == 0.0
    d.drag_to(-0.099, -0.07)
    assert wait_until(lambda: console.loop.sim_time() > 0.6)
    assert not console.loop.waiting and d.clock.visible
    # the time bar and the time left, redrawn a few times a second
    assert wait_until(lambda: 100 * 0.5 / limit < d.clock.value < 100 * 2.0 / limit)
    assert re.search(rf"(29|30) s left\n\n\*\*Trial running\*\* \({limit:g} s\)", d.status.content)
    assert re.fullmatch("(29|30) s left", console.scene.clock.text)  # the countdown over the table
    d.cancel_trial()
    assert not d.clock.visible


def test_finish_with_the_token_in_b_and_the_coil_off_b_is_refused(console):
    """A stored success ends with the slave over B: Finish is refused while the coil is off
    B's drop zone after the drop, and the trial goes on."""
    d = console.demonstrate
    field = console.state.scenario.field
    (ax, ay), (bx, by) = field.box_a.center, field.box_b.center
    d.start_trial()
    for u in np.linspace(0.05, 1.0, 20):  # A to B in ~1 s
        d.drag_to(ax + u * (bx - ax), ay + u * (by - ay))
        time.sleep(0.05)
    assert wait_until(lambda: console.loop.world.placed_at is not None)
    d.drag_to(bx, by + 0.08)  # on past B, off the box
    zone = drop_zone_half(field)
    assert wait_until(lambda: console.loop.world.slave.position[1] > by + 2 * zone)
    with pytest.raises(ValueError, match="not over B's drop zone"):
        d.finish_trial()
    assert console.loop.mode == "demonstration"  # it goes on
    d.cancel_trial()


def test_finish_before_the_handle_moved_stores_nothing(console):
    console.demonstrate.start_trial()
    console.demonstrate.finish_trial()
    assert console.loop.wait_idle(5) and console.state.session.trials == []
    assert "not moved" in errors(console)[-1].body


def test_the_handle_can_be_dragged_over_the_whole_table_in_the_browser(console):
    # the gizmo limits the offset dragged from where it appeared (box A), not the position
    w, d = console.state.scenario.field.table_size
    console.demonstrate.start_trial()
    hand = console.scene.hand_control
    (x0, x1), (y0, y1), (z0, z1) = hand.translation_limits
    ax, ay = console.state.scenario.field.box_a.center
    assert (ax + x0, ax + x1, ay + y0, ay + y1) == pytest.approx((-w / 2, w / 2, -d / 2, d / 2))
    assert (z0, z1) == (0.0, 0.0)
    bx, by = console.state.scenario.field.box_b.center
    assert ax + x0 <= bx <= ax + x1 and ay + y0 <= by <= ay + y1  # box B is within reach
    console.demonstrate.cancel_trial()


def test_learning_uses_only_the_trials_that_reached_b(learnt):
    learnt.demonstrate.start_trial()
    learnt.demonstrate.drag_to(-0.098, -0.07)  # the clock starts when the handle moves
    time.sleep(0.4)
    learnt.demonstrate.finish_trial()  # a failed trial (token still in A)
    assert learnt.loop.wait_idle(10)
    session = saved(learnt)
    assert len(session.trials) == 6 and not session.trials[-1].metrics.success
    assert session.model.trial_ids == [1, 2, 3, 4, 5]
    table = learnt.demonstrate.trials_table.content
    assert "| 6 | **failed** (not in B) |" in table and "| never |" in table
    assert learnt.demonstrate.pick.options[-1] == "Trial 6 (failed: not in B)"
    # said once, plainly, and not as an error of the learning
    (said,) = [m for m in learnt.messages if m.title == "Trial failed"]
    assert "trial 6" in said.body and "nothing is learnt from it" in said.body
    assert errors(learnt) == []
    shown = learnt.learn.diagnostics.content
    assert "Trial 6 did not place the token in B" in shown and "never learnt" in shown
    assert "not learnt from yet" not in shown  # a failed trial is not waiting to be learnt


def test_drag_is_clamped_to_the_table_and_nan_is_refused(console):
    w, d = console.state.scenario.field.table_size
    assert console.demonstrate.drag_to(0.0, 0.0) is None  # no trial: ignored
    console.demonstrate.start_trial()
    assert console.demonstrate.drag_to(5.0, -7.0) == (w / 2, -d / 2)
    assert tuple(console.scene.hand_control.position) == pytest.approx((w / 2, -d / 2, HAND_HEIGHT))
    with pytest.raises(ValueError, match="finite"):
        console.demonstrate.drag_to(math.nan, 0.0)
    console.demonstrate.cancel_trial()
    assert console.state.session.trials == []
    assert saved(console).trials == []


def test_finish_stores_the_trial_early_and_cancel_drops_it(console):
    console.demonstrate.start_trial()
    console.demonstrate.drag_to(-0.098, -0.07)  # the clock starts when the handle moves
    time.sleep(0.5)
    console.demonstrate.finish_trial()
    assert console.loop.wait_idle(5)
    trials = saved(console).trials
    assert len(trials) == 1 and not trials[0].metrics.success
    assert 0.3 < trials[0].t[-1] < 2.0
    console.demonstrate.start_trial()
    time.sleep(0.2)
    console.demonstrate.cancel_trial()
    assert len(saved(console).trials) == 1


def test_a_failed_trial_is_kept_and_not_learnt_from(console):
    console.learn.k.value = 30  # no trials yet: nothing is learnt
    console.demonstrate.start_trial()
    console.demonstrate.drag_to(-0.098, -0.07)
    time.sleep(0.3)
    console.demonstrate.finish_trial()
    assert console.loop.wait_idle(5)
    assert len(saved(console).trials) == 1 and saved(console).model is None
    assert errors(console) == []  # no learning is tried, so no red notice
    assert "only trials that place the token in B" in console.messages[-1].body


def test_buttons_refuse_what_cannot_be_done_with_a_notification(console):
    console.demonstrate.finish_button.value = True  # a click: no trial is running
    console.replay.play_button.value = True  # no model yet
    console.demonstrate.discard_button.value = True  # no trial to discard
    assert [m.body for m in errors(console)] == [
        "no demonstration is running",
        "no model yet: record demonstrations and learn first",
        "pick a trial to discard first",
    ]
    console.demonstrate.start_trial()
    console.demonstrate.start_button.value = True
    assert "a run is in progress" in errors(console)[-1].body
    console.demonstrate.cancel_trial()


def test_scripted_demonstrations_fill_five_trials_and_learn(learnt):
    session = saved(learnt)
    assert [t.id for t in session.trials] == [1, 2, 3, 4, 5]
    assert all(t.metrics.success for t in session.trials)
    assert session.model.trial_ids == [1, 2, 3, 4, 5]
    shown = learnt.learn.diagnostics.content
    assert session.model.converged and "before it settled" not in shown
    assert "Learnt from trials 1, 2, 3, 4 and 5 (5 of 5)" in shown and "never learnt" not in shown
    # the technical figures are in the folder for researchers, not in the therapist's words
    details = learnt.learn.details.content
    assert f"| EM iterations | {session.model.n_iter} (converged) |" in details
    assert f"| Gaussians K of the GMM | {session.model.n_components} |" in details
    assert "log-likelihood" not in shown and "covariance" not in shown


def test_discard_trial_relearns_without_it(learnt):
    learnt.demonstrate.pick.value = "Trial 2"
    learnt.demonstrate.discard_trial()
    session = saved(learnt)
    assert [t.id for t in session.trials] == [1, 3, 4, 5]  # "Trial 2" is the trial of id 2
    assert session.model.trial_ids == [1, 3, 4, 5]
    assert learnt.demonstrate.pick.options == ("Trial 1", "Trial 3", "Trial 4", "Trial 5")


def test_the_discard_button_asks_for_a_second_click(learnt):
    d = learnt.demonstrate
    d.pick.value = "Trial 3"
    d.discard_button.value = True  # a click: nothing is removed yet, the button asks again
    assert len(learnt.state.session.trials) == 5
    assert d.discard_button.label == "Click again to discard Trial 3"
    assert "nothing is removed yet" in learnt.messages[-1].body
    d.pick.value = "Trial 4"  # another trial picked: its first click only asks again
    d.discard_button.value = True
    assert len(learnt.state.session.trials) == 5
    d.discard_button.value = True  # the second click on the same trial discards it
    assert [t.id for t in saved(learnt).trials] == [1, 2, 3, 5]
    assert d.discard_button.label == "Discard trial"


def test_child_profile_applies_to_an_empty_session_and_starts_a_new_one_otherwise(console):
    d = console.demonstrate.child
    d.left.value, d.right.value, d.pseudonym.value = 35.0, 12.5, "lion"
    d.apply()
    assert console.state.session.name == "therapy"
    assert saved(console).scenario.child.stiffness == (35.0, 12.5)
    console.demonstrate.scripted_demonstrations()
    d.left.value = 60.0
    d.apply()
    new = console.state.session
    assert new.name != "therapy" and new.trials == [] and new.scenario.child.stiffness[0] == 60.0
    assert len(console.state.store.load("therapy").trials) == 5  # the old session is kept
    assert new.scenario.child.pseudonym == "lion"


def test_a_child_who_moves_on_their_own_is_set_in_the_profile(console):
    d = console.demonstrate.child
    assert d.effort.value == 0.0 and d.spasticity.value == 0.0  # the paper's child
    d.effort.value, d.pace.value, d.spasticity.value = 8.0, 9.0, 20.0
    d.apply()
    child = console.state.scenario.child
    assert (child.effort.strength, child.effort.pace, child.spasticity.damping) == (8.0, 9.0, 20.0)
    assert child.effort.weakness == 0.0 and child.stiffness == (20.0, 22.0)  # the rest kept
    console.sessions.new_session()  # the same child in a new session: the sliders show it
    said = console.messages[-1]  # the therapist is told whose profile the new session keeps
    assert said.title == "New session" and child.pseudonym in said.body
    assert "another child" in said.body
    d.effort.value = 0.0
    console.sessions.picker.value = console.state.session.name
    console.sessions.open_picked()
    assert d.effort.value == 8.0


def test_a_bad_pseudonym_is_refused_and_nothing_changes(console):
    before = console.state.scenario.child.pseudonym
    console.demonstrate.child.pseudonym.value = ""
    console.demonstrate.child.apply_button.value = True
    assert "pseudonym" in errors(console)[-1].body
    assert console.state.scenario.child.pseudonym == before


# --- learn -----------------------------------------------------------------------------------
def test_learn_layers_show_k_ellipses_the_mean_and_the_tube(learnt):
    k = learnt.state.session.model.n_components
    layers = learnt.layers
    assert all(layers.visible(name) for name in ("ellipses_1", "ellipses_2", "mean", "tube"))
    assert layers.nodes["ellipses_1"].points.shape == (k * 48, 2, 3)
    model = learnt.state.model
    tube = model.tube
    # the mean drawn is the GMR mean on the tube grid, at the table plane
    assert np.allclose(layers.nodes["mean"].points[:, 0, :2], tube.mean[:-1], atol=1e-9)
    # the tube's half width along the normal is n sigma of the GMR covariance
    left, right = learnt.reference.tube_borders(2.0)
    verts = layers.nodes["tube"].vertices
    assert np.allclose(verts[: len(left), :2], left, atol=1e-6)
    learnt.learn.layer_boxes["tube"].value = False
    assert not layers.nodes["tube"].visible and not layers.tube_border.visible
    learnt.learn.layer_boxes["tube"].value = True
    assert layers.nodes["tube"].visible
    learnt.learn.sigma.value = 1.0
    left1, _ = learnt.reference.tube_borders(1.0)
    assert np.allclose(layers.nodes["tube"].vertices[: len(left1), :2], left1, atol=1e-6)


def test_k_slider_relearns_and_an_absurd_k_is_clamped(learnt):
    learnt.learn.k.value = 3
    assert saved(learnt).model.n_components == 3
    learnt.learn.k.value = 1000  # a hostile client: the slider's range is 1..30
    assert saved(learnt).model.n_components == 3  # not used
    assert wait_until(lambda: learnt.learn.k.value == 3)  # and put back after a pause
    assert "1000 is outside 1..30: kept 3" in errors(learnt)[-1].body
    assert learnt.state.session.scenario.learn.n_components == 3


def test_learning_without_trials_says_so(console):
    console.learn.learn_button.value = True
    assert "no demonstration to learn from" in errors(console)[-1].body
    assert console.state.session.model is None


# --- gains -----------------------------------------------------------------------------------
def test_presets_set_all_six_sliders_and_the_readouts(learnt):
    g = learnt.gains
    for name, gains in table1_presets().items():
        g.preset.value = name
        assert learnt.state.gains == gains
        for direction in ("tangential", "normal"):
            values = getattr(gains, direction)
            assert [g.sliders[direction, n].value for n in "mck"] == [values.m, values.c, values.k]
            xi = values.c / (2 * math.sqrt(values.m * values.k))  # (31)
            wn = math.sqrt(values.k / values.m)  # (32)
            shown = g.readouts[direction].content.replace("\u00a0", " ")
            assert f"ξ = {xi:.2f}, ωn = {wn:.2f} rad/s" in shown
            assert f"reacts in about {1 / wn:.1f} s" in shown
            assert ("without overshoot" in shown) == (xi >= 1.0)
        assert g.preset.value == preset_words(name)  # shown in words, stored by name
        assert learnt.state.gains.preset == name


def test_slider_change_updates_the_preview(learnt):
    learnt.gains.preset.value = "T<N ST=1"
    assert learnt.preview.wait_idle(10)
    soft = learnt.layers.preview_xy.copy()
    assert "does **not** reach B" in learnt.gains.preview_md.content  # Fig. 10: ST = 1 fails
    learnt.gains.sliders["tangential", "k"].value = 1200.0
    assert learnt.state.gains.preset is None and learnt.gains.preset.value == CUSTOM
    assert learnt.state.gains.tangential.k == 1200.0
    assert learnt.preview.wait_idle(10)
    stiff = learnt.layers.preview_xy
    assert learnt.preview.last.gains.tangential.k == 1200.0
    assert np.hypot(*(stiff[-1] - soft[-1])) > 0.01  # the new path ends elsewhere (in B)
    assert "**reaches B**" in learnt.gains.preview_md.content


def test_keep_xi_and_omega_scales_m_c_k_together(learnt):
    g = learnt.gains
    g.preset.value = "N<T SN=1"
    before = learnt.state.gains.normal
    g.keep.value = True
    assert g.sliders["normal", "m"].disabled and g.scales["normal"].visible
    g.scales["normal"].value = 2.5
    after = learnt.state.gains.normal
    assert after.m == pytest.approx(2.5 * before.m) and after.k == pytest.approx(2.5 * before.k)
    assert after.damping_ratio == pytest.approx(before.damping_ratio)
    assert after.natural_frequency == pytest.approx(before.natural_frequency)
    assert learnt.state.gains.tangential == table1("N<T", 1).tangential
    g.scales["normal"].value = 4.0  # 4 x 100 kg would leave the mass slider's range (600 kg)
    assert learnt.state.gains.normal.k <= 3600.0 and learnt.state.gains.normal.m <= 600.0
    assert learnt.state.gains.normal.damping_ratio == pytest.approx(before.damping_ratio)


def test_hostile_gain_values_are_clamped_or_refused(learnt):
    g = learnt.gains
    m = learnt.state.gains.normal.m
    g.sliders["normal", "m"].value = -5.0  # not used; left in the box for a moment (typing)
    assert learnt.state.gains.normal.m == m and g.sliders["normal", "m"].value == -5.0
    assert wait_until(lambda: g.sliders["normal", "m"].value == m)  # then put back
    assert "is outside" in errors(learnt)[-1].body
    g.sliders["normal", "m"].value = 2.0  # "2" typed on the way to "20": not used...
    g.sliders["normal", "m"].value = 20.0  # ...and "20" is, the box left as typed
    time.sleep(2.0)
    assert learnt.state.gains.normal.m == 20.0 == g.sliders["normal", "m"].value
    g.sliders["normal", "c"].value = float("nan")
    assert math.isfinite(learnt.state.gains.normal.c)
    assert not math.isnan(g.sliders["normal", "c"].value)
    assert "not a number" in errors(learnt)[-1].body
    assert isinstance(learnt.state.gains.normal, ImpedanceGains)


def test_suggest_gains_shows_the_settings_and_the_map_and_applies_the_gentlest_reaching_b(learnt):
    learnt.gains.preset.value = "T<N ST=1"  # this child does not reach B with it
    suggestion = learnt.gains.suggest.suggest()
    box = learnt.gains.suggest
    assert box.last is suggestion and len(suggestion.candidates) in (7, 8)  # + the map's pick
    assert suggestion.map is not None and suggestion.map.size >= 400
    assert box.image.visible and box.image.image.shape[1] > 400  # the map's picture, shown
    table = box.table.content
    n = len(suggestion.candidates)
    assert table.count("\n| ") == n and "✔ pick" in table and "Guide along the path" in table
    pick = suggestion.pick
    assert pick is not None and pick.reaches_b
    assert min(c.peak_force for c in suggestion.candidates if c.reaches_b) == pytest.approx(
        pick.peak_force, abs=0.005
    )
    assert learnt.state.gains == pick.gains  # applied: the sliders and preview follow
    from app.console.panels.gains import CUSTOM

    words = preset_words(pick.gains.preset) if pick.gains.preset else CUSTOM  # a map setting
    assert learnt.gains.preset.value == words
    assert learnt.preview.wait_idle(10)
    assert "**reaches B**" in learnt.gains.preview_md.content
    learnt.sessions.new_session()  # another session: the table no longer applies
    assert box.table.content == "" and box.button.disabled and not box.image.visible


def test_suggest_gains_without_a_model_says_what_to_do(console):
    console.gains.suggest.button.value = True  # as a click
    assert "learn first" in errors(console)[-1].body


# --- replay ----------------------------------------------------------------------------------
def test_play_assisted_animates_and_stores_the_run_with_metrics(learnt):
    r = learnt.replay
    learnt.gains.preset.value = "N<T SN=3"
    r.speed.value = "×4"
    r.play_assisted()
    assert learnt.loop.mode == "assisted" and learnt.scene.target.visible
    time.sleep(0.3)
    r.toggle_pause()
    paused_at = learnt.loop.sim_time()
    time.sleep(0.3)
    assert learnt.loop.sim_time() == paused_at and r.pause_button.label == "Resume"
    assert r.progress.content.startswith(f"**Assisted run paused**: {paused_at:.1f} s of ")
    r.toggle_pause()
    assert learnt.loop.wait_idle(15)
    assert learnt.loop.stats.frames > 20
    run = saved(learnt).runs[0]
    assert run.gains == table1("N<T", 3) and run.metrics.success
    assert run.model_version == saved(learnt).model.version
    # a short row: the run's number, its k T/N and law key, then numbers in the headers' units;
    # the setting and the law in words under the table
    m, g = run.metrics, run.gains
    row = (
        f"| 1 | {g.tangential.k:.0f}/{g.normal.k:.0f} | a | {m.time_to_b:.2f} "
        f"| {m.rms_dev_t * 1e3:.1f} | {m.rms_dev_n * 1e3:.1f} "
        f"| {m.peak_f_master:.1f} | {m.sparc:.2f} | {m.share_in_tube * 100:.0f} |"
    )
    assert row in r.metrics.content
    assert "Run 1: Lead along the path, firm (N<T\u00a0SN=3)" in r.metrics.content
    assert "Law a: target the paper's, across the path fixed, fading off" in r.metrics.content
    assert "to B<br>[s]" in r.metrics.content and "peak<br>[N]" in r.metrics.content
    # the plots hold the run's T-N deviation (mm, to 0.1 mm) and child force at 100 Hz
    t, dev_t, dev_n = r.plot_dev.handle.data
    shown = every_tenth_and_the_last(len(run.t))
    assert np.allclose(t, run.t[shown], rtol=0, atol=0.005 + 1e-9)  # to 10 ms
    assert np.allclose(dev_n, run.dev_tn[shown, 1] * 1e3, rtol=0, atol=0.05 + 1e-9)
    _, f_t, _ = r.plot_force.handle.data
    assert np.allclose(f_t, run.f_child_tn[shown, 0], rtol=0, atol=0.005 + 1e-9)  # to 0.01 N
    # each plot spans the run, 0 to its last sample, and its y range holds every value shown
    for plot, signal, scale in ((r.plot_dev, run.dev_tn, 1e3), (r.plot_force, run.f_child_tn, 1)):
        (x0, x1), (y0, y1) = plot.ranges
        assert (x0, x1) == (0.0, pytest.approx(run.t[-1], abs=0.005))
        assert_fits(y0, y1, signal[shown] * scale, plot.quantity.decimals)
    assert "no run yet" not in r.plot_dev.handle.title
    # the x axis is time in seconds, not a date (uPlot's default); axes labelled with units,
    # the legend entries with units, several y ticks (at most 18 px apart)
    for plot in (r.plot_dev.handle, r.plot_force.handle, r.plot_therapist.handle):
        assert plot.scales["x"]["time"] is False and plot.legend["show"]
        assert plot.axes[0]["label"] == "time [s]" and plot.axes[1]["label"].endswith("]")
        assert plot.series[0]["label"] == "t [s]"
        unit = plot.axes[1]["label"].split("[")[1]
        assert all(line["label"].endswith(f"[{unit}") for line in plot.series[1:])
        assert plot.axes[1]["space"] <= 18
        assert plot.padding[0] > 0  # room for the top y label
    # the live trace followed the master handle
    assert len(learnt.scene._trace_master) > 20
    # a new, empty session: the token is back at A, the target hidden, no trace
    token_end = tuple(learnt.scene.token.position[:2])
    learnt.sessions.new_session()
    ax, ay = learnt.state.scenario.field.box_a.center
    assert tuple(learnt.scene.token.position[:2]) == pytest.approx((ax, ay), abs=0.02)
    assert np.hypot(token_end[0] - ax, token_end[1] - ay) > 0.1
    assert not learnt.scene.target.visible and learnt.scene._trace_master == []
    t, dev_t, _ = r.plot_dev.handle.data
    assert list(t) == [0.0, 1.0] and np.isnan(dev_t).all()  # empty: 0 to 1 s, no line, no date
    assert r.plot_dev.handle.title.endswith("no run yet") and not r.plot_dev.has_data


def watch_plot(console, plot, poll_s: float = 0.01) -> list[tuple[float, float, tuple]]:
    """While a run is loaded: (wall clock [s], simulated time [s], data) at every change of the
    plot's data, read as a client would get it (the handle's props)."""
    seen, last = [], None
    while console.loop.running:
        # the owner thread sends a plot's ranges, then its data: the ranges read on both sides of
        # the data are the data's own only when they agree (else the owner wrote in between,
        # e.g. cleared the plot at the run's end, and the next poll reads it again)
        before = plot.ranges
        data = plot.handle.data
        if data is not last and plot.ranges == before:
            seen.append((time.perf_counter(), console.loop.sim_time(), data, before))
            last = data
        time.sleep(poll_s)
    return seen


def test_the_run_plots_grow_while_an_assisted_run_plays(learnt):
    """At x1 the deviation and force plots change at least 5 times per second of wall clock
    with the samples so far, in the frame of the model the run follows; the progress line
    says how far it got; the stored run then replaces the live data."""
    r, loop = learnt.replay, learnt.loop
    r.speed.value = "×1"
    r.play_assisted()
    start = time.perf_counter()
    seen = watch_plot(learnt, r.plot_dev)
    wall = time.perf_counter() - start
    assert loop.wait_idle(10)
    run = saved(learnt).runs[0]
    live = [s for s in seen if len(s[2][0]) > 1 and s[2][0][-1] < run.t[-1] - 0.05]
    rate = len(live) / wall
    assert rate >= 5.0, (len(live), wall)  # updates per second of wall clock (= simulated, x1)
    assert loop.stats.live_updates >= 5 * wall * 0.9
    limit = loop.world.time_limit
    lengths = [len(s[2][0]) for s in live]
    assert lengths == sorted(lengths) and lengths[-1] > lengths[0] + 100  # it grew
    for _wall, sim, data, ((x0, x1), (y0, y1)) in live:
        t, dev_t, dev_n = data
        assert (x0, x1) == (0.0, limit)  # the run's time limit while it plays
        assert sim - 0.25 <= t[-1] <= sim + 1e-9  # the samples so far (one update behind)
        assert y0 <= np.nanmin([dev_t, dev_n]) and y1 >= np.nanmax([dev_t, dev_n])
    # the live values are the stored run's (22) at the same samples, to the 0.1 mm shown
    t, dev_t, dev_n = live[-1][2]
    k = np.round(t / float(run.t[1] - run.t[0])).astype(int)
    assert np.allclose(dev_t, run.dev_tn[k, 0] * 1e3, rtol=0, atol=0.05 + 1e-4)
    assert np.allclose(dev_n, run.dev_tn[k, 1] * 1e3, rtol=0, atol=0.05 + 1e-4)
    # stored: the plot spans the run, 0 to its end, and the progress line is gone
    assert r.plot_dev.ranges[0] == (0.0, pytest.approx(run.t[-1], abs=0.005))
    assert r.progress.content == ""


def test_a_dragged_demonstration_plots_the_therapists_force_as_it_goes(learnt):
    """With a model, the therapist's force plot of a dragged trial grows while it is dragged;
    the stored trial is then shown (the newest in the list)."""
    r, field = learnt.replay, learnt.state.scenario.field
    learnt.demonstrate.start_trial()
    drag = threading.Thread(
        target=drag_line, args=(learnt, field.box_a.center, field.box_b.center, 2.5)
    )
    drag.start()
    seen = watch_plot(learnt, r.plot_therapist)
    drag.join()
    assert learnt.loop.wait_idle(15)
    trial = saved(learnt).trials[-1]
    live = [s for s in seen if len(s[2][0]) > 1 and s[2][0][-1] < trial.t[-1] - 0.05]
    assert len(live) >= 5 and len(live[-1][2][0]) > len(live[0][2][0])
    assert all(s[3][0] == (0.0, learnt.loop.world.time_limit) for s in live)
    assert r.trial_pick.value == f"Trial {trial.id}"
    assert r.plot_therapist.ranges[0] == (0.0, pytest.approx(trial.t[-1], abs=0.005))


def test_the_progress_line_tells_time_and_token_and_a_baseline_plots_live(learnt):
    r, loop = learnt.replay, learnt.loop
    r.speed.value = "×2"
    r.play_baseline()
    time.sleep(0.6)
    text = r.progress.content
    assert text.startswith("**Baseline playing**") and f"of {loop.world.time_limit:.0f} s" in text
    assert "the token is" in text
    seen = watch_plot(learnt, r.plot_force)
    assert loop.wait_idle(10)
    assert len([s for s in seen if len(s[2][0]) > 1]) >= 5
    assert r.progress.content == ""


def test_a_stopped_run_gives_the_plots_back_to_the_stored_run(learnt):
    r, loop = learnt.replay, learnt.loop
    r.speed.value = "×4"
    r.play_assisted()
    assert loop.wait_idle(15)
    stored = r.plot_dev.handle.data
    r.play_assisted()
    assert wait_until(lambda: r.live.updates >= 3, 5)
    assert r.plot_dev.handle.data[0][-1] < stored[0][-1]  # the live run, shorter so far
    r.stop()
    learnt.owner.call(lambda: None)
    t, dev_t, _ = r.plot_dev.handle.data
    assert np.array_equal(t, stored[0]) and np.array_equal(dev_t, stored[1], equal_nan=True)
    assert r.plot_dev.ranges[0] == (0.0, pytest.approx(stored[0][-1]))


def test_restart_and_stop_drop_the_replay(learnt):
    r = learnt.replay
    r.speed.value = "×2"
    r.play_assisted()
    time.sleep(0.2)
    assert not r.restart_button.disabled  # a run in progress can be restarted
    r.restart()
    assert learnt.loop.running and learnt.loop.sim_time() < 0.3
    r.stop()
    assert not learnt.loop.running and saved(learnt).runs == []
    assert r.restart_button.disabled  # nothing to restart any more
    with pytest.raises(RuntimeError, match="no run to restart"):
        r.restart()


def test_baseline_replay_is_stored_as_the_baseline(console):
    console.replay.speed.value = "×4"
    console.replay.play_baseline()
    assert console.loop.wait_idle(20)
    baseline = saved(console).baseline
    assert baseline is not None and not baseline.metrics.success  # Fig. 7: the child misses B
    content = console.replay.metrics.content
    assert "| alone | – | – | no |" in content and "alone: unassisted baseline" in content


def test_therapist_force_plot_of_a_chosen_trial(learnt):
    r = learnt.replay
    r.trial_pick.value = "Trial 3"
    trial = learnt.state.session.trials[2]
    t, f_t, f_n = r.plot_therapist.handle.data
    shown = every_tenth_and_the_last(len(trial.t))
    assert np.allclose(f_t, trial.f_therapist_tn[shown, 0], rtol=0, atol=0.005 + 1e-9)
    assert t[-1] == pytest.approx(trial.t[-1], abs=0.005)  # the plot ends where the trial does
    (x0, x1), (y0, y1) = r.plot_therapist.ranges
    assert (x0, x1) == (0.0, pytest.approx(trial.t[-1], abs=0.005))
    assert_fits(y0, y1, trial.f_therapist_tn[shown], 2)
    r.trial_pick.value = "Trial 1"  # another trial: the plot spans that one
    first = learnt.state.session.trials[0]
    assert r.plot_therapist.ranges[0] == (0.0, pytest.approx(first.t[-1], abs=0.005))
    assert r.plot_therapist.handle.data[0][-1] == pytest.approx(first.t[-1], abs=0.005)


# --- sessions --------------------------------------------------------------------------------
def test_reports_and_exports_are_downloads_of_the_open_session(learnt, tmp_path):
    from html.parser import HTMLParser

    learnt.replay.play_assisted()
    assert learnt.loop.wait_idle(30)
    session = learnt.state.session
    name, data = learnt.exports.report()
    assert name == "therapy-report.html" and data.startswith(b"<!DOCTYPE html>")
    images = []

    class Images(HTMLParser):
        def handle_starttag(self, tag, attrs):
            if tag == "img":
                images.append(dict(attrs)["src"])

    Images().feed(data.decode())
    assert len(images) >= 5 and all(src.startswith("data:image/png;base64,") for src in images)
    name, data = learnt.exports.metrics()
    rows = list(csv.reader(io.StringIO(data.decode())))
    assert session.baseline is None
    assert len(rows) - 1 == len(session.trials) + len(session.runs) == 6  # one per recording
    assert rows[1][:2] == ["demonstration", "1"] and rows[-1][:2] == ["assisted", "1"]
    sparc = rows[0].index("sparc")
    run = session.runs[-1]
    assert float(rows[-1][sparc]) == pytest.approx(run.metrics.sparc)  # the stored value
    name, data = learnt.exports.bids()
    archive = zipfile.ZipFile(io.BytesIO(data))
    names = archive.namelist()
    assert "therapy/dataset_description.json" in names
    motion = [n for n in names if n.endswith("_motion.tsv")]
    assert len(motion) == len(session.trials) + len(session.runs)
    assert "SPARC" in learnt.replay.metrics.content and "[%]" in learnt.replay.metrics.content


def test_export_json_round_trips_and_csv_has_one_row_per_sample(learnt, tmp_path):
    name, data = learnt.sessions.export_json()
    assert name == "therapy.json"
    assert parse_session(data).model_dump_json() == learnt.state.session.model_dump_json()
    path = learnt.sessions.export_csv(directory=tmp_path)
    assert path.name == "therapy-samples.zip"
    with zipfile.ZipFile(path) as archive:
        assert archive.namelist() == ["therapy.csv"]
        text = archive.read("therapy.csv").decode()
    rows = list(csv.reader(io.StringIO(text)))
    assert tuple(rows[0]) == COLUMNS
    trials = learnt.state.session.trials
    assert len(rows) - 1 == sum(len(t.t) for t in trials)
    first = rows[1]
    assert first[:2] == ["demonstration", "1"]  # the id the console shows
    assert float(first[COLUMNS.index("master_x_m")]) == pytest.approx(trials[0].master_xy[0, 0])
    assert first[COLUMNS.index("target_x_m")] == ""  # demonstrations have no moving target


def test_import_good_and_bad_files(learnt, tmp_path):
    _, data = learnt.sessions.export_json()
    learnt.sessions.new_session()
    empty = learnt.state.session.name
    # a good file whose name is taken is opened under a free name
    name = learnt.sessions.import_file("therapy.json", data)
    assert name == "therapy-2" and len(learnt.state.session.trials) == 5
    assert set(learnt.state.store.names()) == {"therapy", "therapy-2", empty}
    # bad files, uploaded as a client would: a notification each, the current session stays
    bad = json.loads(data)
    bad["trials"][0]["t"] = (
        bad["trials"][0]["t"][:10] if isinstance(bad["trials"][0]["t"], list) else "AAAA"
    )
    for content in (
        b"{not json",
        b"[]",
        json.dumps(bad).encode(),
        b"\xff\xfe",
        b"x" * (51 * 2**20),
    ):
        before = len(errors(learnt))
        learnt.sessions.uploaded(UploadedFile("x.json", content))
        assert len(errors(learnt)) == before + 1
        assert errors(learnt)[-1].body.startswith("x.json")
    assert learnt.state.session.name == "therapy-2" and len(learnt.state.session.trials) == 5
    assert set(learnt.state.store.names()) == {"therapy", "therapy-2", empty}


def test_session_picker_opens_a_saved_session(learnt):
    learnt.sessions.new_session()
    assert learnt.state.session.trials == []
    child = learnt.state.scenario.child.pseudonym
    options = learnt.sessions.picker.options
    assert f"therapy · child {child}" in options  # listed with the child's pseudonym
    assert all(f"· child {child}" in o for o in options)
    learnt.sessions.picker.value = f"therapy · child {child}"
    learnt.sessions.open_picked()
    assert len(learnt.state.session.trials) == 5
    assert learnt.layers.visible("mean")
    learnt.sessions.picker.value = "therapy"  # a script may give the name alone
    learnt.sessions.open_picked()


def test_a_session_goes_on_with_its_last_runs_gains_and_a_new_child_with_the_default(learnt):
    firm = table1("N<T", 3)
    learnt.gains.set_gains(firm)
    learnt.replay.speed.value = "×4"
    learnt.replay.play_assisted()
    assert learnt.loop.wait_idle(30)
    learnt.gains.set_gains(table1("T<N", 1))  # changed after the run, never played
    learnt.demonstrate.child.left.value = 30.0
    learnt.demonstrate.child.apply()  # a new child: a new session, the paper's default
    assert learnt.state.gains == table1("T<N", 2)
    assert learnt.gains.sliders["tangential", "k"].value == table1("T<N", 2).tangential.k
    learnt.sessions.picker.value = "therapy"
    learnt.sessions.open_picked()  # back to the first child: its last run's gains
    assert learnt.state.gains == firm
    assert learnt.gains.sliders["normal", "k"].value == firm.normal.k


def test_a_new_child_profile_says_it_continues_in_a_new_session(learnt):
    learnt.demonstrate.child.left.value = 30.0
    learnt.demonstrate.child.pseudonym.value = "lion"
    learnt.demonstrate.child.apply()
    new = learnt.state.session
    assert new.name != "therapy" and new.scenario.child.pseudonym == "lion"
    info = learnt.sessions.info.content
    assert "new session for the new child profile" in info and "therapy" in info
    assert learnt.sessions.picker.value == f"{new.name} · child lion"
    learnt.sessions.new_session()  # not a change of child: the line goes
    assert "new child profile" not in learnt.sessions.info.content


# --- races and edge cases found in review -----------------------------------------------------
def test_two_start_clicks_at_once_give_one_trial_whose_drags_count(console):
    outcomes = []
    barrier = threading.Barrier(2)

    def click():
        barrier.wait()
        try:
            console.demonstrate.start_trial()
            outcomes.append("started")
        except RuntimeError:
            outcomes.append("refused")

    threads = [threading.Thread(target=click) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(outcomes) == ["refused", "started"]
    assert console.demonstrate.drag_to(-0.05, -0.06) == (-0.05, -0.06)
    hand = console.loop.world.hand_source
    assert hand.drag_position(10.0)[:2] == (-0.05, -0.06)  # the world's hand got the drag
    console.demonstrate.cancel_trial()


def test_a_finish_right_after_start_is_refused_cleanly(console):
    console.demonstrate.start_trial()
    console.demonstrate.finish_trial()
    assert console.loop.wait_idle(5)
    assert console.state.session.trials == []
    assert errors(console)[-1].title == "Trial not stored"


def test_a_run_keeps_the_model_it_followed_when_the_model_changes_meanwhile(learnt):
    version = learnt.state.session.model.version
    learnt.replay.speed.value = "×4"
    learnt.replay.play_assisted()
    assert learnt.state.session.model.version == version
    learnt.learn.learn_now()  # a re-learning while the run plays
    assert learnt.loop.wait_idle(15)
    session = saved(learnt)
    assert session.model.version == version + 1
    assert session.runs[0].model_version == version
    content = learnt.replay.metrics.content
    assert "| 1* |" in content and "* made with an older model" in content


def test_buttons_follow_the_loop_in_every_panel(learnt):
    learnt.replay.play_assisted()
    assert learnt.demonstrate.start_button.disabled and learnt.sessions.open_button.disabled
    assert learnt.replay.stop_button.disabled is False
    learnt.replay.stop()
    assert not learnt.demonstrate.start_button.disabled
    assert learnt.messages[-1].title == "Run stopped" and "not stored" in learnt.messages[-1].body
    assert saved(learnt).runs == []
    learnt.demonstrate.start_trial()
    assert learnt.replay.play_button.disabled and learnt.sessions.new_button.disabled
    learnt.demonstrate.cancel_trial()
    assert not learnt.replay.play_button.disabled


def test_scripted_demonstrations_twice_at_once_record_one_batch(console):
    outcomes = []

    def click():
        try:
            console.demonstrate.scripted_demonstrations()
            outcomes.append("done")
        except RuntimeError as e:
            outcomes.append(str(e))

    threads = [threading.Thread(target=click) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(outcomes) == ["done", "scripted demonstrations are already being recorded"]
    assert len(saved(console).trials) == 5


def test_a_k_slider_drag_relearns_once(learnt):
    before = learnt.state.session.models_learnt
    learnt.learn.k.value = 4
    for _ in range(5):  # the same drag's other messages, handled after the first
        learnt.learn.k_changed()
    assert learnt.state.session.models_learnt == before + 1


def test_opening_a_session_keeps_its_k(console):
    console.demonstrate.scripted_demonstrations()
    console.learn.k.value = 20
    version = saved(console).model.version
    console.sessions.new_session()
    console.sessions.picker.value = "therapy"
    console.sessions.open_picked()
    assert console.learn.k.value == 20
    assert saved(console).model.version == version and saved(console).model.n_components == 20


def test_an_unchanged_child_profile_keeps_the_session(learnt):
    learnt.demonstrate.child.apply()
    assert learnt.state.session.name == "therapy"


def test_a_session_with_another_table_rebuilds_the_scene(console, scenario):
    field = scenario.field.model_copy(update={"table_size": (0.5, 0.4)})
    field = type(field).model_validate(
        {**field.model_dump(), "box_b": {"center": (0.18, 0.05), "half_size": 0.03}}
    )
    wide = type(scenario).model_validate({**scenario.model_dump(), "field": field.model_dump()})
    other = Session.new("wide", wide)
    console.sessions.import_file("wide.json", other.model_dump_json().encode())
    assert console.state.session.name == "wide"
    nodes = console.server.scene._handle_from_node_name
    assert tuple(nodes["/field/box_B/floor"].position[:2]) == pytest.approx((0.18, 0.05))
    assert tuple(nodes["/field/table"].dimensions[:2]) == pytest.approx((0.5, 0.4))
    hand = console.scene.hand_control
    x, y = hand.position[:2]  # the browser limits the offset from where the handle appeared
    limits = hand.translation_limits
    assert (x + limits[0][0], x + limits[0][1]) == pytest.approx((-0.25, 0.25))
    assert (y + limits[1][0], y + limits[1][1]) == pytest.approx((-0.2, 0.2))
    console.demonstrate.start_trial()  # the new handle still drives the trial
    assert console.demonstrate.drag_to(0.24, 0.19) == (0.24, 0.19)
    console.demonstrate.cancel_trial()


def test_a_host_that_is_not_this_machine_is_refused_at_once():
    with pytest.raises(OSError, match="not a known address|cannot listen"):
        check_host("nonexistent.invalid")
    with pytest.raises(OSError, match="cannot listen"):
        check_host("192.0.2.1")  # TEST-NET-1: never an address of this machine
    assert url_of("::1", 8080) == "http://[::1]:8080"
    assert url_of("0.0.0.0", 8080) == "http://127.0.0.1:8080"


def test_without_a_name_the_latest_session_is_opened(tmp_path):
    store = SessionStore(tmp_path)
    first = ConsoleState.open(store, "older")
    time.sleep(0.01)
    ConsoleState.open(store, "newer")
    assert ConsoleState.open(store).session.name == "newer"
    assert first.session.name == "older"
    empty = ConsoleState.open(SessionStore(tmp_path / "empty"))
    assert empty.session.name.startswith("session-")


def test_buttons_come_back_after_a_run_ends_by_itself(console):
    console.replay.speed.value = "×4"
    console.replay.play_baseline()
    assert console.demonstrate.start_button.disabled
    assert console.loop.wait_idle(20)
    buttons = (
        console.demonstrate.start_button, console.replay.baseline_button,
        console.sessions.new_button, console.sessions.open_button,
    )  # fmt: skip
    assert wait_until(lambda: not any(b.disabled for b in buttons))


def test_a_gain_change_during_a_session_change_does_not_deadlock(learnt):
    learnt.learn.k.value = 30  # a slower fit holds the session's lock a while
    jobs = [
        lambda: learnt.learn.learn_now(),
        lambda: learnt.sessions.new_session(),
        lambda: setattr(learnt.gains.sliders["tangential", "k"], "value", 777.0),
    ]
    threads = [threading.Thread(target=job, daemon=True) for job in jobs]
    for t in threads:
        t.start()
        time.sleep(0.05)
    for t in threads:
        t.join(20)
    assert not any(t.is_alive() for t in threads)


def test_a_broken_handle_orientation_is_refused_and_reset(console):
    console.demonstrate.start_trial()
    console.demonstrate.dragged((0.0, 0.0, HAND_HEIGHT), (1.0, 0.0))
    assert "orientation" in errors(console)[-1].body
    hand = console.scene.hand_control
    assert len(hand.wxyz) == 4 and tuple(hand.wxyz) == pytest.approx((1.0, 0.0, 0.0, 0.0))
    console.demonstrate.dragged((0.01, -0.05, 0.3), (0.0, 1.0, 0.0, 0.0))  # lifted and turned
    assert tuple(hand.position) == pytest.approx((0.01, -0.05, HAND_HEIGHT))
    assert tuple(hand.wxyz) == pytest.approx((1.0, 0.0, 0.0, 0.0))
    console.demonstrate.cancel_trial()


def test_an_out_of_range_k_learns_nothing_and_goes_back_once(learnt):
    before, k = learnt.state.session.models_learnt, learnt.learn.k.value
    learnt.learn.k.value = 99
    assert wait_until(lambda: learnt.learn.k.value == k)  # put back after the pause
    time.sleep(0.3)
    assert learnt.state.session.models_learnt == before  # no fit for 99, none for the put-back
    assert learnt.state.session.model.n_components == k


def test_an_unreadable_newest_file_is_skipped_when_no_name_is_given(tmp_path):
    store = SessionStore(tmp_path)
    ConsoleState.open(store, "good")
    time.sleep(0.01)
    (tmp_path / "notes.json").write_text("{}")
    assert ConsoleState.open(store).session.name == "good"


def test_the_session_folder_shows_the_size_and_warns_near_the_limit(learnt, monkeypatch):
    from app.storage import files

    assert learnt.loop.wait_idle(10)
    learnt.owner.call(learnt.refresh, {"saved"})
    info = learnt.sessions.info.content
    assert "5 recordings" in info and "MB of the 256 MB limit" in info and "near" not in info
    monkeypatch.setattr(files, "MAX_FILE_BYTES", 2 * 2**20)  # a session near the limit (~1.9 MB)
    learnt.owner.call(learnt.refresh, {"saved"})
    info = learnt.sessions.info.content
    assert "near the limit" in info and "split" in info


def test_the_run_table_pages_newest_first_under_the_plots(learnt):
    from app.pipeline import record_assisted

    state = learnt.state
    record = record_assisted(state.scenario, state.model, state.gains)
    for _ in range(25):
        state.add_run(record, state.gains)
    replay = learnt.replay
    assert replay.page.options == ("newest 1-10 of 25", "11-20 of 25", "21-25 of 25")
    assert replay.page.value == "newest 1-10 of 25"
    content = replay.metrics.content
    assert "| 25 |" in content and "| 16 |" in content and "| 15 |" not in content
    assert content.index("| 25 |") < content.index("| 16 |")  # newest first
    replay.page.value = "21-25 of 25"  # as a click in the list does
    content = replay.metrics.content
    assert "| 5 |" in content and "| 1 |" in content and "| 6 |" not in content
    assert "Runs 5, 4, 3, 2, 1:" in content  # one line per setting under the table
    plots = (replay.plot_dev.handle, replay.plot_force.handle)
    order = [h.order for h in (replay.pick, *plots, replay.metrics)]
    assert order == sorted(order)  # the plots above the table
