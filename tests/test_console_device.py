"""The console on the emulator (``serve --device emulator:HOST:PORT``): runs go over the link, and
a link cut mid-run holds both robots, is a session event and tells the therapist what to check."""

from __future__ import annotations

import pytest
from viser_client import wait_until

from app.config import Scenario
from app.console.server import build_console
from app.session import Session
from app.store import SessionStore

SHORT = Scenario().model_copy(
    update={"trial": Scenario().trial.model_copy(update={"time_limit": 1.5})}
)


@pytest.fixture
def on_emulator(tmp_path, emulators):
    """A console whose runs drive an emulator process; trials end at 1.5 s."""
    store = SessionStore(tmp_path / "sessions", release=True)
    store.save(Session.new("therapy", SHORT))
    proc, port = emulators.start()
    console = build_console(store, "therapy", port=0, device=f"emulator:127.0.0.1:{port}")
    yield console, proc
    console.close()
    console.server.stop()


def test_a_bad_device_is_refused_before_anything_starts(tmp_path):
    with pytest.raises(ValueError, match="emulator:HOST:PORT"):
        build_console(SessionStore(tmp_path / "s"), "therapy", port=0, device="emulator:nowhere")


def test_a_baseline_over_the_emulator_is_stored_and_a_cut_link_is_a_fault(on_emulator):
    console, proc = on_emulator
    assert "the emulator at 127.0.0.1:" in console.safety.device.content  # what the robots are
    console.replay.play_baseline()
    assert wait_until(lambda: console.state.session.baseline is not None, timeout=15)
    base = console.state.session.baseline
    assert float(base.t[-1]) == pytest.approx(1.5, abs=0.002)  # over the link, to the time limit
    assert not console.state.latch.is_set()

    console.replay.play_baseline()  # again, and the emulator is killed (the cable pulled) in it
    assert wait_until(lambda: console.loop.sim_time() > 0.3, timeout=10)
    proc.kill()
    assert wait_until(lambda: any(e.kind == "device_fault" for e in console.state.session.events),
                      timeout=5)  # fmt: skip
    (fault,) = [e for e in console.state.session.events if e.kind == "device_fault"]
    assert fault.during == "unassisted" and "not stored" in fault.detail
    assert "ms" in fault.detail  # why: the host's watchdog heard nothing for so many ms
    assert console.state.latch.is_set()  # both robots held until a person releases the E-stop
    assert console.state.session.baseline is base  # the interrupted run replaced nothing
    said = [m for m in console.messages if m.title.startswith("Device fault")]
    assert said and "cable" in said[-1].body and said[-1].kind == "error"


def test_after_a_stall_the_release_clears_the_fault_and_the_next_run_is_stored(tmp_path, emulators):
    store = SessionStore(tmp_path / "sessions", release=True)
    store.save(Session.new("therapy", SHORT))
    _, port = emulators.start("--stall-at", "0.8", "--stall-ms", "200")
    console = build_console(store, "therapy", port=0, device=f"emulator:127.0.0.1:{port}")
    try:
        console.replay.play_baseline()  # the emulator stalls 0.8 s after it was activated
        assert wait_until(lambda: console.state.latch.is_set(), timeout=15)
        assert wait_until(lambda: console.loop.wait_idle(0.1), timeout=5)
        assert console.state.session.baseline is None  # the stalled run is not stored
        with pytest.raises(RuntimeError, match="emergency stop is engaged"):
            console.replay.play_baseline()
        console.release_stop()  # a person looked: the fault is cleared, the device connected anew
        console.replay.play_baseline()
        assert wait_until(lambda: console.state.session.baseline is not None, timeout=15)
        assert [e.kind for e in console.state.session.events].count("device_fault") == 1
    finally:
        console.close()
        console.server.stop()


# --- the device picker, the bounds it sets, the state line (issue 21, item 5) ------------------
from app.assist.presets import preset_words, table1_presets  # noqa: E402
from app.config import AssistGains, DeviceConfig, ImpedanceGains, SafetyConfig, bounds  # noqa: E402
from app.console.device_panel import AT_ADDRESS, SIM, STATUS_EVERY_S  # noqa: E402
from app.console.panels.gains import RANGES  # noqa: E402
from app.console.panels.laws import K_N_RANGE  # noqa: E402
from app.console.panels.safety import FORCE_RANGE, MARGIN_RANGE  # noqa: E402
from app.device import make_device  # noqa: E402
from app.device.limits import bound_gains, bound_safety, device_limits  # noqa: E402
from app.device.plant import sim_capabilities  # noqa: E402
from app.device.types import Command  # noqa: E402

SMALL = ("--max-force", "10", "--max-stiffness", "500")  # a smaller master than the simulation's


def pick(console, choice: str, address: str = "") -> None:
    """The therapist's clicks: the robots' list, the address box, Connect."""
    robots = console.safety.robots
    robots.choice.value = choice
    if address:
        robots.address.value = address
    robots.connect.value = True  # a button's click (its callback, as from a browser)


def slider_tops(console) -> dict[str, float]:
    g, s, laws = console.gains.sliders, console.safety, console.gains.laws
    return {"k_T": g["tangential", "k"].max, "k_N": g["normal", "k"].max,
            "force": s.force.max, "margin": s.margin.max, "k_N range": laws.k_max.max}  # fmt: skip


def test_the_simulated_robots_keep_todays_slider_ranges(console):
    # the simulation reports the config's upper bounds (or more) as its capabilities
    caps = sim_capabilities(console.state.scenario)
    assert caps.master.max_force == bounds(SafetyConfig, "master_force_limit")[1]
    assert caps.master.max_stiffness > RANGES["k"][1]
    assert slider_tops(console) == {
        "k_T": RANGES["k"][1], "k_N": RANGES["k"][1], "force": FORCE_RANGE[1],
        "margin": MARGIN_RANGE[1], "k_N range": K_N_RANGE[1],
    }  # fmt: skip
    line = console.safety.device.content
    assert "the simulated robots" in line and "**active**" in line and "no link" in line


def test_a_real_devices_workspace_bounds_the_margin_and_its_stiffness_the_gains():
    sc = Scenario()
    w, d = sc.field.table_size
    caps = sim_capabilities(sc)
    room = 0.02  # the device reaches 2 cm past the table on its nearest side
    ws = (-w / 2 - 0.05, w / 2 + room, -d / 2 - 0.1, d / 2 + 0.1)
    real = caps.model_copy(update={
        "emulated": False,
        "master": caps.master.model_copy(update={"workspace": ws, "max_stiffness": 600.0,
                                                 "max_force": 12.0}),
    })  # fmt: skip
    limits = device_limits(real, sc, "a robot")
    assert limits.margin == pytest.approx(room, abs=1e-12)
    assert (limits.stiffness, limits.force) == (600.0, 12.0)
    # a simulator's workspace (the table it draws) does not bound the margin
    assert device_limits(caps, sc, "sim").margin == bounds(SafetyConfig, "workspace_margin")[1]
    gains = AssistGains(tangential=ImpedanceGains(m=100, c=280, k=400),
                        normal=ImpedanceGains(m=200, c=560, k=900), preset="T<N ST=2")  # fmt: skip
    lowered, said = bound_gains(gains, limits)
    assert lowered.normal.k == 600.0 and lowered.tangential == gains.tangential
    assert lowered.preset is None and said == ["stiffness across the path 900 → 600\u00a0N/m"]
    safety, said = bound_safety(SafetyConfig(), limits)
    assert safety.master_force_limit == 12.0
    assert safety.workspace_margin == pytest.approx(room)
    assert len(said) == 2
    assert bound_safety(safety, limits) == (safety, [])  # within: unchanged, nothing said


def test_the_emulators_smaller_master_is_reported_and_clamped_to(emulators, capsys):
    from app.cli import main as cli_main

    for option in ("--max-force", "--max-stiffness"):
        assert cli_main(["emulator", "--port", "0", option, "0"]) == 1
        assert f"{option} must be a positive number" in capsys.readouterr().err
    _, port = emulators.start(*SMALL)
    # this checks the clamp, not the watchdog (tests/test_devices.py does): the test's own host
    # thread runs at normal priority, and a loaded machine may hold it past the 10 ms default
    device = make_device(f"emulator:127.0.0.1:{port}", DeviceConfig(host_watchdog=0.5))
    try:
        device.configure(SHORT)
        assert device.capabilities.master.max_force == 10.0
        assert device.capabilities.master.max_stiffness == 500.0
        assert device.capabilities.slave == sim_capabilities(SHORT).slave  # the slave is as it was
        device.activate()
        device.reset(*SHORT.field.box_a.center)
        states = [device.exchange(Command(k, 0.0, (30.0, 0.0), (0.0, 0.0))) for k in range(50)]
        # (a loaded machine may hold a period back: then the device's watchdog applies zero)
        applied = [st.f_master_applied for st in states]
        assert max(abs(fx) + abs(fy) for fx, fy in applied) <= 10.0 + 1e-9  # never more
        assert any(st.clamped and st.f_master_applied == pytest.approx((10.0, 0.0), abs=1e-9)
                   for st in states)  # fmt: skip
    finally:
        device.close()


def test_picking_the_emulator_connects_bounds_the_sliders_and_shows_the_link(tmp_path, emulators):
    store = SessionStore(tmp_path / "sessions", release=True)
    store.save(Session.new("therapy", SHORT))
    _, port = emulators.start(*SMALL)
    console = build_console(store, "therapy", port=0)
    try:
        before = console.state.scenario.safety
        k_n = console.state.gains.normal.k
        assert k_n > 500.0 and before.master_force_limit > 10.0  # both above the small master's
        pick(console, AT_ADDRESS, "127.0.0.1:")  # no port: refused, says what is wrong
        said = console.messages[-1]
        assert said.kind == "error" and "is not HOST:PORT" in said.body
        assert console.device == "sim" and console.state.scenario.safety == before  # nothing lost
        assert not any(e.kind == "device_changed" for e in console.state.session.events)

        pick(console, AT_ADDRESS, f"127.0.0.1:{port}")
        caps = console.safety.robots.capabilities
        assert (caps.master.max_force, caps.master.max_stiffness) == (10.0, 500.0)  # its own
        assert console.device == f"emulator:127.0.0.1:{port}"
        line = console.safety.device.content
        assert f"the emulator at 127.0.0.1:{port}" in line and "**active**" in line
        (event,) = [e for e in console.state.session.events if e.kind == "device_changed"]
        assert "the simulated robots →" in event.detail and f"127.0.0.1:{port}" in event.detail
        # the sliders end at what it allows (read from its capabilities); today's elsewhere
        tops = slider_tops(console)
        assert tops == {"k_T": caps.master.max_stiffness, "k_N": caps.master.max_stiffness,
                        "force": caps.master.max_force, "margin": MARGIN_RANGE[1],
                        "k_N range": caps.master.max_stiffness}  # fmt: skip
        # what was above it was lowered, said, and the limits' change recorded
        assert console.state.gains.normal.k == 500.0
        assert console.gains.sliders["normal", "k"].value == 500.0
        assert console.state.scenario.safety.master_force_limit == 10.0
        assert console.safety.force.value == 10.0
        lowered = [m for m in console.messages if m.title == "Settings lowered for these robots"]
        assert lowered and f"{k_n:g} → 500" in lowered[-1].body and "25 → 10" in lowered[-1].body
        assert any(e.kind == "limits_changed" and "25 -> 10" in e.detail
                   for e in console.state.session.events)  # fmt: skip
        # a value beyond the bound, as a hostile client would send it, is not used
        console.gains.sliders["normal", "k"].value = 900.0
        assert console.state.gains.normal.k == 500.0
        # a Table 1 setting stiffer than the device is used lowered to it, and said
        name, firm = max(table1_presets().items(), key=lambda p: p[1].normal.k)
        assert firm.normal.k > 500.0
        console.gains.preset.value = preset_words(name)
        assert console.state.gains.normal.k == 500.0
        assert console.state.gains.normal.m == firm.normal.m  # only the stiffness is bounded
        assert console.messages[-1].title == "Gains lowered for these robots"

        console.replay.play_baseline()  # a run over the link: the round trip is shown
        assert wait_until(lambda: console.state.session.baseline is not None, timeout=15)
        assert wait_until(lambda: "ms round trip" in console.safety.device.content, timeout=5)
        rtt = float(console.safety.device.content.split("link: ")[1].split("\u00a0ms")[0])
        assert 0.0 < rtt < 50.0  # a loopback link and one 1 ms period at most, with slack

        pick(console, SIM)  # back: today's ranges again (the lowered values stay lowered)
        assert console.device == "sim" and slider_tops(console)["force"] == FORCE_RANGE[1]
        assert "no link" in console.safety.device.content
        assert console.state.scenario.safety.master_force_limit == 10.0
    finally:
        console.close()
        console.server.stop()


def test_the_robots_do_not_change_during_a_run_nor_to_a_silent_address(console):
    console.replay.play_baseline()
    assert wait_until(lambda: console.loop.running, timeout=5)
    pick(console, AT_ADDRESS, "127.0.0.1:9")  # (discard: nothing answers there)
    said = console.messages[-1]
    assert said.kind == "error" and "in progress" in said.body
    assert console.device == "sim"
    console.replay.stop()
    assert console.loop.wait_idle(10)
    pick(console, AT_ADDRESS, "127.0.0.1:9")
    said = console.messages[-1]
    assert said.title == "Robots not connected" and "still drive the simulated robots" in said.body
    assert console.device == "sim" and "did not connect" in console.safety.device.content
    console.replay.play_baseline()  # the runs still drive the simulated robots
    assert wait_until(lambda: console.loop.sim_time() > 0.1, timeout=10)
    console.replay.stop()


def test_the_state_line_says_fault_and_why_once_the_emulator_is_killed(on_emulator):
    console, proc = on_emulator
    assert wait_until(lambda: "**active**" in console.safety.device.content, timeout=10)
    line = console.safety.robots.line
    shown = []

    class Counted:  # counts what the panel writes into the line
        @property
        def content(self):
            return line.content

        @content.setter
        def content(self, text):
            shown.append(text)
            line.content = text

    console.safety.robots.line = Counted()
    console.replay.play_baseline()
    assert wait_until(lambda: console.state.session.baseline is not None, timeout=15)
    # paced: not one line per snapshot (50 a second over 1.5 s)
    assert len(shown) <= 1.5 / STATUS_EVERY_S + 4, shown
    console.replay.play_baseline()
    assert wait_until(lambda: console.loop.sim_time() > 0.3, timeout=10)
    proc.kill()
    assert wait_until(lambda: "FAULT" in line.content, timeout=5)
    assert "no state from the device" in line.content and "ms" in line.content  # and why
    assert "release the emergency stop" in line.content
    console.release_stop()
    assert wait_until(lambda: "released: the next run" in line.content, timeout=5)
