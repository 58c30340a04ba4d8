"""Assisted replay: play the assistance phase (or the unassisted baseline) in real time, the
runs' metrics, and the plots over time of Fig. 11 (deviation and child's force in T-N) and
Fig. 9 (the therapist's force in T-N)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import viser

from app.assist.presets import preset_words
from app.assist.reference import reference_for
from app.assist.run_help import faded_from, faded_words, law_short, run_law
from app.assist.waiting import make_controller
from app.console.live import LivePlots, progress_words
from app.console.loop import SPEEDS, RunRequest
from app.console.owner import owned
from app.console.panels.demonstrate import trial_label
from app.console.plots import DISTANCE, FORCE, TimePlot
from app.console.state import BASELINE, MODEL, RUNS, SESSION, TRIALS
from app.kinds import RecordingKind
from app.metrics import flung_words
from app.session import Recording, Session
from app.sim.world import SimRun

if TYPE_CHECKING:
    from app.console.app import Console

SPEED_LABELS = {f"×{s:g}": s for s in SPEEDS}
RUNS_PER_PAGE = 10  # rows of the run table at a time: the newest first
BASELINE_LABEL = "Unassisted baseline"
BASELINE_ROW = "alone"  # the baseline's short name in the run table
OLDER = "*"  # marks a run of an older model in the run table
NONE = "(none)"
PLOT_RATE_HZ = 100.0  # samples drawn per second of a recording
OWN_VALUES = "own values"
LAW_KEYS = "abcdefghijklmnopqrstuvwxyz"  # the law column's keys, explained under the table
# the run table's columns: the units in the headers once, numbers only in the cells
TABLE_HEAD = (
    "| run | k T/N<br>[N/m] | law | to B<br>[s] | along<br>[mm] | across<br>[mm] | peak<br>[N] "
    "| smooth | in tube<br>[%] |",
    "|:--|--:|:-:|--:|--:|--:|--:|--:|--:|",
)
TABLE_KEY = (
    "_k T/N: the help's stiffness along the path (k_T) / across it (k_N). Law: how the help "
    "worked, its key explained above (the moving target; the stiffness across the path; "
    "fading help). To B: when the token was dropped in B (no: never; flung: dropped while "
    "the robot moved faster than a placement, at that speed). Along, across: how far the hand "
    "stayed from the moving target, along and across the path (RMS). Peak: the largest force "
    "the robot pushed the child's hand with (as in Suggest gains). Smooth: closer to 0 is "
    "smoother (SPARC). In tube: share of the run inside the learnt band._"
)


def setting_words(rec: Recording, session: Session | None = None) -> str:
    """The gains of a run in words: a Table 1 setting, 'faded from k_T …, k_N … N/m (run n)'
    for a run of fading help in ``session``, or the sliders' own values."""
    preset = rec.gains.preset if rec.gains is not None else None
    before = faded_from(session, rec) if session is not None else None
    if before is not None:
        return faded_words(before)
    return OWN_VALUES if not preset else preset_words(preset)


def run_label(rec: Recording, session: Session | None = None) -> str:
    """A run as the *Plot run* list names it."""
    if rec.kind is RecordingKind.UNASSISTED:
        return BASELINE_LABEL
    return f"Run {rec.id}: {setting_words(rec, session)}"


def law_keys(shown: list[Recording]) -> dict[str, str]:
    """The law column's key of each law of the runs ``shown`` (short words -> 'a', 'b', …), in
    the order the rows show them."""
    keys: dict[str, str] = {}
    for rec in shown:
        if rec.kind is RecordingKind.ASSISTED:
            words = law_short(run_law(rec))
            keys.setdefault(words, LAW_KEYS[min(len(keys), len(LAW_KEYS) - 1)])
    return keys


def _page_label(first: int, n: int) -> str:
    """The *Runs shown* entry of the page that starts at the ``first``-newest of ``n`` runs."""
    if n == 0:
        return "no runs yet"
    last = min(first + RUNS_PER_PAGE, n)
    return f"newest {first + 1}-{last} of {n}" if first == 0 else f"{first + 1}-{last} of {n}"


# T and N of the moving frame (Figs. 9 and 11): along the learnt path, and across it
TN_LINES = (("along", "red"), ("across", "green"))


def _thin(rec: Recording, *signals: np.ndarray | None) -> tuple[np.ndarray, ...]:
    """Time and signals at PLOT_RATE_HZ (plots need no more; payloads stay small), with the
    last sample, so the plot ends where the recording does."""
    n = len(rec.t)
    step = max(1, int(round(1.0 / (PLOT_RATE_HZ * float(rec.t[1] - rec.t[0]))))) if n > 1 else 1
    keep = np.arange(0, n, step)
    if keep[-1] != n - 1:
        keep = np.append(keep, n - 1)
    out = [np.asarray(rec.t, float)[keep]]
    for s in signals:
        out.append(np.full(len(keep), np.nan) if s is None else np.asarray(s, float)[keep])
    return tuple(out)


def table_row(rec: Recording, current_model: int | None, keys: dict[str, str] | None = None) -> str:
    """One run of the run table: a short name, its gains and the key of its law (in ``keys``,
    :func:`law_keys` of the rows shown), then numbers in the headers' units."""
    m = rec.metrics

    def num(v: float | None, scale: float = 1.0, fmt: str = ".1f") -> str:
        return "–" if v is None else format(v * scale, fmt)

    if rec.kind is RecordingKind.UNASSISTED:
        name = BASELINE_ROW
    else:
        older = rec.kind is RecordingKind.ASSISTED and rec.model_version != current_model
        name = f"{rec.id}{OLDER if older else ''}"
    to_b = num(m.time_to_b, fmt=".2f") if m.success else "no"
    flung = flung_words(m)
    to_b += "" if flung is None else f" ({flung})"
    along, across = num(m.rms_dev_t, 1e3), num(m.rms_dev_n, 1e3)  # m -> mm
    tube = num(m.share_in_tube, 100.0, ".0f")
    run = rec.kind is RecordingKind.ASSISTED
    g = rec.gains if run else None
    k = "–" if g is None else f"{g.tangential.k:.0f}/{g.normal.k:.0f}"
    key = (keys or law_keys([rec])).get(law_short(run_law(rec)), "–") if run else "–"
    cells = (name, k, key, to_b, along, across, num(m.peak_f_master),
             num(m.sparc, fmt=".2f"), tube)  # fmt: skip
    return "| " + " | ".join(cells) + " |"


def settings_legend(
    shown: list[Recording], current_model: int | None, session: Session | None = None
) -> str:
    """The settings of the rows shown, in words, one line per setting ('Runs 7, 5: …'; a run
    of fading help: 'Run 8: faded from … (run 7)'), then one line per law key ('a: target
    the paper's, across the path fixed, fading off')."""
    by_setting: dict[str, list[str]] = {}
    lines = []
    for rec in shown:
        if rec.kind is RecordingKind.UNASSISTED:
            lines.append(f"{BASELINE_ROW}: {BASELINE_LABEL.lower()}, the child without help")
        else:
            by_setting.setdefault(setting_words(rec, session), []).append(str(rec.id))
    for words, ids in by_setting.items():
        lines.append(f"{'Run' if len(ids) == 1 else 'Runs'} {', '.join(ids)}: {words}")
    lines += [f"Law {key}: {words}" for words, key in law_keys(shown).items()]
    if any(r.kind is RecordingKind.ASSISTED and r.model_version != current_model for r in shown):
        lines.append(f"{OLDER} made with an older model")
    return "  \n".join(lines)


class ReplayPanel:
    """Play, pause, restart; metrics; deviation and force plots in T-N."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.owner = console.owner
        self._last_start: RecordingKind | None = None
        self._live_shown = False  # a live run was shown in the plots
        gui, cb = console.server.gui, console.callback
        with gui.add_folder("Assisted replay"):
            self.speed = gui.add_dropdown("Speed", tuple(SPEED_LABELS), initial_value="×1")
            self.play_button = gui.add_button("Play assisted", color="green")
            self.baseline_button = gui.add_button("Play unassisted baseline")
            self.pause_button = gui.add_button("Pause", disabled=True)
            self.restart_button = gui.add_button("Restart", disabled=True)
            self.stop_button = gui.add_button(
                "Stop", disabled=True, hint="end the run now; a stopped run is not stored"
            )
            console.safety.add_stop_button()  # within reach while the replay runs
            self.progress = gui.add_markdown("")  # the live run's time and token
            self.pick = gui.add_dropdown("Plot run", (NONE,))
            self.plot_dev = TimePlot(
                gui, "How far the hand is from the moving target", DISTANCE, TN_LINES
            )
            self.plot_force = TimePlot(gui, "The child's force", FORCE, TN_LINES)
            # the table under the plots, newest runs first, a page at a time
            self.page = gui.add_dropdown("Runs shown", (_page_label(0, 0),))
            self.metrics = gui.add_markdown("")
            self.trial_pick = gui.add_dropdown("Therapist force of", (NONE,))
            self.plot_therapist = TimePlot(
                gui, "The therapist's force in the trial", FORCE, TN_LINES
            )
        self.play_button.on_click(cb(self.play_assisted))
        self.baseline_button.on_click(cb(self.play_baseline))
        self.pause_button.on_click(cb(self.toggle_pause))
        self.restart_button.on_click(cb(self.restart))
        self.stop_button.on_click(cb(self.stop))
        self.speed.on_update(cb(self.speed_changed))
        self.pick.on_update(cb(lambda client: self.plot_run()))
        self.page.on_update(cb(lambda client: self._metrics_table()))
        self.trial_pick.on_update(cb(lambda client: self.plot_trial()))
        self.live = LivePlots(self)
        console.loop.on_live = self.live.update

    # --- callbacks (on the owner thread) ------------------------------------------------------
    @owned
    def play_assisted(self, client: viser.ClientHandle | None = None) -> None:
        """The assistance phase with the simulated child and the current gains, in real time."""
        state = self.console.state
        model, gains = state.model, state.gains
        if model is None:
            raise RuntimeError("no model yet: record demonstrations and learn first")
        reference = reference_for(model, state.scenario.control.heading_speed)
        law = state.scenario.assistance  # the paper's, or another (How the help works)
        controller = make_controller(reference, gains, law, state.scenario.control.dt)
        self._start(RecordingKind.ASSISTED, controller=controller,
                    gains=gains, model=model)  # fmt: skip

    @owned
    def play_baseline(self, client: viser.ClientHandle | None = None) -> None:
        """The child alone with the robots' actuators off (Fig. 7), stored as the baseline."""
        self._start(RecordingKind.UNASSISTED)

    def _start(self, kind: RecordingKind, **run) -> None:
        console = self.console
        state = console.state
        request = RunRequest(kind, state.session.name, state.scenario, speed=self._speed(), **run)
        console.start_run(request)
        console.scene.clear_traces()
        console.scene.show_hand(False)
        console.scene.show_assist(kind is RecordingKind.ASSISTED)
        self._last_start = kind

    def _replaying(self) -> bool:
        mode = self.console.loop.mode
        return mode is not None and mode is not RecordingKind.DEMONSTRATION

    @owned
    def toggle_pause(self, client: viser.ClientHandle | None = None) -> None:
        loop = self.console.loop
        if not self._replaying():
            raise RuntimeError("no replay is running")
        loop.set_paused(not loop.paused)
        self.console.refresh_controls()

    @owned
    def restart(self, client: viser.ClientHandle | None = None) -> None:
        """The run in progress again from its start (the current gains for an assisted run);
        the part already played is not stored."""
        if not self._replaying() or self._last_start is None:
            raise RuntimeError("no run to restart: press Play assisted or Play unassisted baseline")
        self.console.loop.cancel()
        if self._last_start is RecordingKind.ASSISTED:
            self.play_assisted(client)
        else:
            self.play_baseline(client)

    @owned
    def stop(self, client: viser.ClientHandle | None = None) -> None:
        """End the replay without storing it."""
        if not self._replaying():
            raise RuntimeError("no replay is running")
        self.console.loop.cancel()
        self.console.scene.show_assist(False)
        self.console.notify("Run stopped", "the run was not stored", client=client)

    @owned
    def speed_changed(self, client: viser.ClientHandle | None = None) -> None:
        if self.speed.value not in SPEED_LABELS:
            self.speed.value = "×1"
            raise ValueError("speed must be one of " + ", ".join(SPEED_LABELS))
        if self._replaying():
            self.console.loop.set_speed(self._speed())

    def _speed(self) -> float:
        return SPEED_LABELS.get(self.speed.value, 1.0)

    # --- view ---------------------------------------------------------------------------------
    @staticmethod
    def summary(record: SimRun) -> str:
        placed = (
            f"token in B at {record.drop_time:.2f} s" if record.token_in_b else "token not in B"
        )
        return f"{placed}, {record.duration:.1f} s"

    def refresh(self, what: set[str]) -> None:
        loop = self.console.loop
        replaying = self._replaying()
        has_model = self.console.state.session.model is not None
        busy = self.console.state.busy
        self.play_button.disabled = busy or loop.stopped or not has_model
        self.baseline_button.disabled = busy or loop.stopped
        self.pause_button.disabled = self.stop_button.disabled = not replaying or loop.stopped
        self.pause_button.label = "Resume" if replaying and loop.paused else "Pause"
        # a restart starts the run in progress again: there is none to restart otherwise
        self.restart_button.disabled = not replaying or self._last_start is None or loop.stopped
        self._progress()
        if what & {SESSION, RUNS, BASELINE, MODEL}:
            self._metrics_table()
            self._runs_list()
        if what & {SESSION, TRIALS, MODEL}:
            self._trials_list()

    def _progress(self) -> None:
        """The live run's progress beside the controls (updated by the live plots while it
        plays; here on a pause and at its end)."""
        loop = self.console.loop
        mode = loop.mode
        words = "" if mode is None else progress_words(
            mode, loop.sim_time(), loop.world.time_limit, loop.world.field.state, loop.paused
        )  # fmt: skip
        if self.progress.content != words:
            self.progress.content = words
        if mode is None and self._live_shown:  # the run ended unstored: its plots go back
            self._live_shown = False
            self.plot_run()
            self.plot_trial()
        self._live_shown = mode is not None

    def _recordings(self) -> list[Recording]:
        s = self.console.state.session
        return ([s.baseline] if s.baseline is not None else []) + list(s.runs)

    def _metrics_table(self) -> None:
        """The baseline, then the runs newest first, ``RUNS_PER_PAGE`` at a time (the page in
        the *Runs shown* list)."""
        session = self.console.state.session
        current = session.model.version if session.model else None
        runs = sorted(session.runs, key=lambda r: r.id, reverse=True)
        pages = tuple(_page_label(i, len(runs)) for i in range(0, max(len(runs), 1), RUNS_PER_PAGE))
        if tuple(self.page.options) != pages:
            self.page.options = pages
        if self.page.value not in pages:
            self.page.value = pages[0]
        first = pages.index(self.page.value) * RUNS_PER_PAGE
        shown = [session.baseline] if session.baseline is not None else []
        shown += runs[first : first + RUNS_PER_PAGE]
        if not shown:
            self.metrics.content = "_No runs yet._"
            return
        keys = law_keys(shown)
        rows = [*TABLE_HEAD, *(table_row(rec, current, keys) for rec in shown)]
        legend = settings_legend(shown, current, session)
        self.metrics.content = "\n".join(rows) + f"\n\n{legend}\n\n{TABLE_KEY}"

    def _runs_list(self) -> None:
        session = self.console.state.session
        labels = tuple(run_label(r, session) for r in self._recordings()) or (NONE,)
        self.pick.options = labels
        self.pick.value = labels[-1]  # the newest run
        self.plot_run()

    def _trials_list(self) -> None:
        labels = tuple(trial_label(t.id) for t in self.console.state.session.trials) or (NONE,)
        old = tuple(self.trial_pick.options)
        self.trial_pick.options = labels
        if self.trial_pick.value not in labels or len(labels) > len(old):
            self.trial_pick.value = labels[-1]  # trials were added: the newest
        self.plot_trial()

    def plot_run(self) -> None:
        """Deviation and child force in T-N of the run picked (Fig. 11)."""
        if self.live.active(self.plot_dev):
            return  # the live run is drawn; the newest run is picked when it is stored
        session = self.console.state.session
        by_label = {run_label(r, session): r for r in self._recordings()}
        rec = by_label.get(self.pick.value)
        if rec is None or rec.dev_tn is None:
            self.plot_dev.clear()
            self.plot_force.clear()
            return
        t, dev, force = _thin(rec, rec.dev_tn, rec.f_child_tn)
        self.plot_dev.show(t, dev[:, 0] * 1e3, dev[:, 1] * 1e3)  # m -> mm
        self.plot_force.show(t, force[:, 0], force[:, 1])

    def plot_trial(self) -> None:
        """The therapist's force in T-N of the trial picked (Fig. 9)."""
        if self.live.active(self.plot_therapist):
            return  # the live trial is drawn
        by_label = {trial_label(t.id): t for t in self.console.state.session.trials}
        rec = by_label.get(self.trial_pick.value)
        if rec is None or rec.f_therapist_tn is None:
            self.plot_therapist.clear()
            return
        t, force = _thin(rec, rec.f_therapist_tn)
        self.plot_therapist.show(t, force[:, 0], force[:, 1])
