"""How the help works (inside the Gains folder): the assistance law beside the paper's, and a
series of runs whose help fades.

The law is the session's ``scenario.assistance`` (changed between runs, recorded as an event;
each run stores the law it ran under). The paper's law is the default: a target that runs with
time and one normal stiffness along the whole path. The options (``docs/assistance.md``): a
target that waits for the child, a normal stiffness from the demonstrations' variability (its
profile drawn against the path's time), and help that fades after each run of a series.

*Play a series* plays N assisted runs one after another in the real-time loop (each stored,
each stoppable by the E-stop); with the fading help on, the gains of each run are those
:func:`app.assist.adapt.next_gains` gives after the one before (the rule and how fast it fades
in the therapist's words). *Find the least help* runs :func:`app.suggest.least_help` (a job) and
uses its pick, so a series can start from it. The trend plot shows the stiffness of every run
of the session and, as points, the time to B of each run that reached it
(:func:`trend_data`).
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import Future
from typing import TYPE_CHECKING

import numpy as np
import viser

from app.assist.adapt import next_gains, series_end_gains
from app.assist.presets import FADE_WORDS, RULE_WORDS, STIFFNESS_WORDS, TARGET_WORDS
from app.assist.reference import reference_for
from app.assist.run_help import AFTER_MISS_WORDS, SERIES_END_WORDS, fading_words, help_words
from app.assist.stiffness import normal_stiffness_profile
from app.config import AssistanceConfig, NormalStiffness, TargetLaw, bounds
from app.config_assist import AdaptConfig, AdaptRule
from app.console.changes import Changed
from app.console.owner import owned
from app.console.plots import (
    AXIS_FONT,
    EMPTY_RANGE,
    empty,
    fitted_range,
    scales,
    series,
    show_ranged,
    x_range,
)
from app.device.limits import DeviceLimits
from app.kinds import RecordingKind
from app.session import Recording
from app.suggest import LeastHelp, least_help

if TYPE_CHECKING:
    from app.console.app import Console
    from app.console.loop import RunRequest

TARGETS = {words: law for law, words in TARGET_WORDS.items()}
STIFFNESSES = {words: law for law, words in STIFFNESS_WORDS.items()}
LEAD_CM = tuple(100.0 * b for b in bounds(AssistanceConfig, "max_lead"))
# the sliders' span: the scenario accepts k_N up to 1e5 N/m (from a file), but a slider that
# wide cannot set the useful range; 10 kN/m is the adaptation's own default ceiling
K_N_RANGE = (5.0, AdaptConfig.model_fields["k_max"].default)
SERIES_MAX = 10
RULES = {words: rule for rule, words in RULE_WORDS.items()}
FADES = {words: speed for speed, words in FADE_WORDS.items()}
AFTER_MISS = {words: choice for choice, words in AFTER_MISS_WORDS.items()}
SERIES_END = {words: choice for choice, words in SERIES_END_WORDS.items()}
ALLOWANCE_S = (1.0, 60.0)  # the slider's span of the time allowed to reach B [s]


def _trend_scales(
    x: tuple[float, float] = EMPTY_RANGE,
    y: tuple[float, float] = EMPTY_RANGE,
    s: tuple[float, float] = EMPTY_RANGE,
) -> dict:
    """The trend plot's ranges: runs, stiffness [N/m] and, on its own axis, time to B [s]."""
    return {**scales(x, y), "s": {"range": s}}


def trend_data(runs: Sequence[Recording]) -> tuple[np.ndarray, ...]:
    """The trend plot's data: run ids, k_T, k_N [N/m] and the time to B [s] (NaN: missed)."""
    ids = np.array([r.id for r in runs], float)
    k_t = np.array([r.gains.tangential.k for r in runs])
    k_n = np.array([r.gains.normal.k for r in runs])
    t_b = np.array([r.metrics.time_to_b if r.metrics.success else np.nan for r in runs], float)
    return ids, np.round(k_t, 1), np.round(k_n, 1), np.round(t_b, 2)


class LawsBox:
    """The law's controls, the k_N profile, the series and its trend (in the Gains folder)."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.owner = console.owner
        self._series_left = 0  # runs still to play in the series under way
        self._in_series = False  # a series is under way (its last run too)
        self.k_range = K_N_RANGE  # its top at what the device renders (set_bounds)
        gui, cb = console.server.gui, console.callback
        law = console.state.scenario.assistance
        with gui.add_folder("How the help works", expand_by_default=False):
            self.target = gui.add_dropdown(
                "The moving target", tuple(TARGETS), initial_value=TARGET_WORDS[law.target],
                hint="the paper's target runs on with time whatever the child does; one that "
                "waits slows down when the child falls behind along the path and never runs "
                "ahead by more than the lead below (docs: assistance)",
            )  # fmt: skip
            self.lead = gui.add_slider(
                "Target's lead at most [cm]", *LEAD_CM, 0.5, 100.0 * law.max_lead,
                hint="the waiting target stops this far ahead of the child along the path "
                "(assistance.max_lead)",
            )  # fmt: skip
            self.stiffness = gui.add_dropdown(
                "Across the path, the stiffness is", tuple(STIFFNESSES),
                initial_value=STIFFNESS_WORDS[law.normal_stiffness],
                hint="the paper: the same k_N all along. From your demonstrations: k_N is "
                "higher where your trials agreed and lower where they varied (minimal "
                "intervention), within the range below; damping and heaviness follow, so the "
                "way it settles stays",
            )  # fmt: skip
            self.k_min = gui.add_slider(
                "Softest across the path [N/m]", *K_N_RANGE, 5.0, law.k_normal_min,
                hint="k_N is kept at least this (assistance.k_normal_min)",
            )  # fmt: skip
            self.k_max = gui.add_slider(
                "Firmest across the path [N/m]", *K_N_RANGE, 5.0, law.k_normal_max,
                hint="k_N is kept at most this (assistance.k_normal_max)",
            )  # fmt: skip
            self.profile = gui.add_uplot(
                empty(1), ({"label": "time [s]"}, series("across", "green", "N/m")),
                title="Stiffness across the path along the movement",
                scales=scales(EMPTY_RANGE, EMPTY_RANGE), legend={"show": True},
                axes=({"label": "time along the path [s]", "font": AXIS_FONT},
                      {"label": "k_N [N/m]", "font": AXIS_FONT, "size": 52}),
                aspect=2.0, visible=False,
            )  # fmt: skip
            self.fading = gui.add_checkbox(
                "Help fades as the child succeeds", law.adapt.enabled,
                hint="in a series, after each run in which the child placed the token in time "
                "the stiffness goes down; after a miss it goes up again, never above the "
                "least help that has worked (docs: therapist guide)",
            )  # fmt: skip
            self.rule = gui.add_dropdown(
                "After each run, the help", tuple(RULES), initial_value=RULE_WORDS[law.adapt.rule],
                hint="less after each success (the default) or, the earlier rule, from how far "
                "the child strayed from the path and from the clock",
            )  # fmt: skip
            self.fade = gui.add_dropdown(
                "The help fades", tuple(FADES), initial_value=FADE_WORDS[law.adapt.fade],
                hint="how much of the stiffness is kept after a run that placed the token",
            )  # fmt: skip
            self.allowance = gui.add_slider(
                "Time allowed to reach B [s]", *ALLOWANCE_S, 0.5, self._allowance(law),
                hint="a run counts as a success if the token is in B within this time "
                "(default: the trial's time limit); the child's own pace within it is never "
                "an error",
            )  # fmt: skip
            self.after_miss = gui.add_dropdown(
                "After a miss, the help", tuple(AFTER_MISS),
                initial_value=AFTER_MISS_WORDS[law.adapt.after_miss],
                hint="goes up again for the next run, or stays at the level of the run that "
                "missed (your choice)",
            )  # fmt: skip
            self.series_end = gui.add_dropdown(
                "When a series is over, keep", tuple(SERIES_END),
                initial_value=SERIES_END_WORDS[law.adapt.after_series],
                hint="the help of the series' last run, or that of its last run in which the "
                "child reached B (in time), for the runs that follow",
            )  # fmt: skip
            self.least_button = gui.add_button(
                "Find the least help", hint="tries the gentle family (Guide along the path) at "
                "scales from 1/16 to 4 and uses the gentlest that brings this child to B with "
                "a second to spare; a series then starts from it",
            )  # fmt: skip
            self.apply_button = gui.add_button("Use this help", hint="from the next run on")
            self.law_md = gui.add_markdown("")
            self.n_runs = gui.add_slider("Runs in a series", 1, SERIES_MAX, 1, 5)
            self.series_button = gui.add_button(
                "Play a series", hint="assisted runs one after another, each stored; with the "
                "fading help each starts from what the one before showed",
            )  # fmt: skip
            self.trend = gui.add_uplot(
                empty(3), ({"label": "run"}, series("along", "red", "N/m"),
                            series("across", "green", "N/m"),
                            {**series("time to B", "blue", "s"), "scale": "s", "width": 0,
                             "points": {"show": True, "size": 8}}),
                title="Stiffness and time to B of each run", scales=_trend_scales(),
                legend={"show": True},
                axes=({"label": "run", "font": AXIS_FONT},
                      {"label": "k [N/m]", "font": AXIS_FONT, "size": 52},
                      {"label": "time to B [s]", "font": AXIS_FONT, "scale": "s", "side": 1}),
                aspect=2.0,
            )  # fmt: skip
            self.trend_md = gui.add_markdown("")
        self.apply_button.on_click(cb(self.apply))
        self.series_button.on_click(cb(self.play_series))
        self.least_button.on_click(cb(self.find_least))
        self._series_start = 0  # index in the session's runs of the series' first run
        self.last_least: LeastHelp | None = None
        self._show(law)

    def _allowance(self, law: AssistanceConfig) -> float:
        allowance = law.adapt.time_allowance
        limit = self.console.state.scenario.trial.time_limit
        value = limit if allowance is None else allowance
        return min(max(value, ALLOWANCE_S[0]), ALLOWANCE_S[1])

    def set_bounds(self, limits: DeviceLimits) -> None:
        """(Owner.) The k_N range's sliders end at what the device renders stably."""
        lo, hi = K_N_RANGE
        self.k_range = (lo, max(min(hi, limits.stiffness), lo + 5.0))
        for handle in (self.k_min, self.k_max):
            if handle.max != self.k_range[1]:
                handle.max = self.k_range[1]

    # --- callbacks (on the owner thread) ------------------------------------------------------
    def chosen(self) -> AssistanceConfig:
        """The law the controls describe (not yet in use)."""
        law = self.console.state.scenario.assistance
        target, stiffness = self.target.value, self.stiffness.value
        if target not in TARGETS or stiffness not in STIFFNESSES:
            raise ValueError("pick one of the listed targets and stiffnesses")
        c = self.console.clamp_number
        lead = c(self.lead, *LEAD_CM, 100.0 * law.max_lead) / 100.0
        k_min = c(self.k_min, *self.k_range, law.k_normal_min)
        k_max = c(self.k_max, *self.k_range, law.k_normal_max)
        if k_min > k_max:
            raise ValueError(
                f"the softest stiffness ({k_min:g} N/m) is above the firmest ({k_max:g} N/m)"
            )
        lag_free = min(law.lag_free, lead / 2)
        if self.rule.value not in RULES or self.fade.value not in FADES:
            raise ValueError("pick one of the listed rules and speeds of fading")
        if self.after_miss.value not in AFTER_MISS or self.series_end.value not in SERIES_END:
            raise ValueError("pick one of the listed choices after a miss and after a series")
        limit = self.console.state.scenario.trial.time_limit
        allowance = c(self.allowance, *ALLOWANCE_S, self._allowance(law))
        adapt = law.adapt.model_copy(update={
            "enabled": bool(self.fading.value), "rule": RULES[self.rule.value],
            "fade": FADES[self.fade.value],
            "time_allowance": None if abs(allowance - limit) < 1e-9 else allowance,
            "after_miss": AFTER_MISS[self.after_miss.value],
            "after_series": SERIES_END[self.series_end.value],
        })  # fmt: skip
        return law.model_copy(
            update={
                "target": TARGETS[target], "max_lead": lead, "lag_free": lag_free,
                "normal_stiffness": STIFFNESSES[stiffness], "k_normal_min": k_min,
                "k_normal_max": k_max,
                "adapt": adapt,
            }
        )  # fmt: skip

    @owned
    def apply(self, client: viser.ClientHandle | None = None) -> bool:
        """Use the chosen law from the next run on (refused while something moves)."""
        law = AssistanceConfig.model_validate(self.chosen().model_dump())
        changed = self.console.state.set_assistance(law)
        if changed:
            self.console.notify("Help changed", "from the next run on", "success", client)
        else:
            self.console.notify("Help", "unchanged: nothing to apply", client=client)
        return changed

    @owned
    def play_series(self, client: viser.ClientHandle | None = None) -> None:
        """Play ``Runs in a series`` assisted runs one after another (see the module doc)."""
        n = int(self.console.clamp_number(self.n_runs, 1, SERIES_MAX, 5, client))
        self._series_left = n - 1
        self._series_start = len(self.console.state.session.runs)
        self._in_series = True
        try:
            self.console.replay.play_assisted(client)
        except Exception:
            self._series_left, self._in_series = 0, False
            raise
        self.console.notify("Series", f"run 1 of {n}", client=client)

    def run_over(self, request: RunRequest, stored: bool) -> None:
        """(Owner.) A run of the loop is over: the series goes on with the next run, with the
        gains the fading help gives after this one, unless it was not stored (stopped, E-stop)
        or the session changed. After its last run the gains its law chose to keep are in use
        (:func:`app.assist.adapt.series_end_gains`)."""
        if not self._in_series or request.kind is not RecordingKind.ASSISTED:
            return
        state = self.console.state
        if not stored or state.latch.is_set() or request.session_name != state.session.name:
            self._series_left, self._in_series = 0, False
            self.console.notify("Series ended", "the last run was not stored", "error")
            return
        law = state.scenario.assistance
        done = state.session.runs[self._series_start :]
        if self._series_left <= 0:  # the series' last run
            self._in_series = False
            self._end_series(done)
            return
        self._series_left -= 1
        last = done[-1]
        if law.adapt.enabled and state.model is not None:
            earlier = [(r.gains, r.metrics) for r in done[:-1]]
            gains = next_gains(last.gains, last.metrics, state.model, law.adapt,
                               heading_speed=state.scenario.control.heading_speed,
                               time_limit=state.scenario.trial.time_limit,
                               earlier=earlier)  # fmt: skip
            self.console.gains.set_gains(gains)
        self.owner.submit(self._next_run)  # a command of its own, after this run's end

    @owned
    def find_least(self, client: viser.ClientHandle | None = None) -> Future:
        """Search the least help that brings this child to B (a job); then use its pick."""
        state = self.console.state
        model, scenario, session = state.model, state.scenario, state.session.name
        if model is None:
            raise RuntimeError("no model yet: record demonstrations and learn first")
        self.least_button.disabled = True
        self.trend_md.content = "_Looking for the least help that works…_"

        def then(done: Future) -> LeastHelp:
            self.least_button.disabled = False
            found: LeastHelp = done.result()  # an error is reported by the job's caller
            if state.session.name != session or state.model is not model:
                raise RuntimeError("the session or its model changed: press the button again")
            self.last_least = found
            tried = len(found.tried)
            if found.pick is None:
                self.trend_md.content = f"_None of {tried} settings tried brings the child to B._"
                self.console.notify("No setting found", "even 4 x the gentle family misses B",
                                    "error", client)  # fmt: skip
                return found
            self.console.gains.set_gains(found.pick.gains)
            g = found.pick.gains
            words = (f"the gentle family × {found.scale:.2f} (k along {g.tangential.k:.0f} N/m, "
                     f"across {g.normal.k:.0f} N/m), B in {found.pick.time_to_b:.1f} s; "
                     f"{tried} settings tried")  # fmt: skip
            self.trend_md.content = f"Least help that works: {words}."
            self.console.notify("Least help found", words, "success", client)
            return found

        return self.owner.job(lambda: least_help(scenario, model), then)

    def _end_series(self, done: Sequence[Recording]) -> None:
        """The gains to go on with after the series ``done``, as its law chose."""
        state = self.console.state
        adapt = state.scenario.assistance.adapt
        if not adapt.enabled or not done:
            return
        runs = [(r.gains, r.metrics) for r in done]
        gains = series_end_gains(runs, adapt, state.scenario.trial.time_limit)
        if gains != state.gains:
            self.console.gains.set_gains(gains)
        self.console.notify("Series over", f"in use now: {help_words(gains)}")

    def _next_run(self) -> None:
        try:
            self.console.replay.play_assisted()
        except Exception as e:
            self._series_left, self._in_series = 0, False
            self.console.report(e, None, "the series")

    # --- view ---------------------------------------------------------------------------------
    def refresh(self, what: set[str]) -> None:
        state = self.console.state
        if what & {Changed.SESSION, Changed.ASSISTANCE}:
            self._show(state.scenario.assistance)
        if what & {Changed.SESSION, Changed.ASSISTANCE, Changed.MODEL, Changed.GAINS}:
            self._draw_profile()
        if what & {Changed.SESSION, Changed.RUNS}:
            self._draw_trend()
        busy = state.busy
        self.apply_button.disabled = busy
        self.series_button.disabled = busy or state.model is None or self.console.loop.stopped
        self.least_button.disabled = busy or state.model is None

    def _show(self, law: AssistanceConfig) -> None:
        self.target.value = TARGET_WORDS[law.target]
        self.stiffness.value = STIFFNESS_WORDS[law.normal_stiffness]
        self.lead.value = 100.0 * law.max_lead
        self.k_min.value, self.k_max.value = law.k_normal_min, law.k_normal_max
        self.fading.value = law.adapt.enabled
        self.rule.value = RULE_WORDS[law.adapt.rule]
        self.fade.value = FADE_WORDS[law.adapt.fade]
        self.after_miss.value = AFTER_MISS_WORDS[law.adapt.after_miss]
        self.series_end.value = SERIES_END_WORDS[law.adapt.after_series]
        self.after_miss.visible = self.series_end.visible = law.adapt.enabled
        self.allowance.value = self._allowance(law)
        progressive = law.adapt.rule is AdaptRule.PROGRESSIVE
        self.rule.visible = law.adapt.enabled
        self.fade.visible = self.allowance.visible = law.adapt.enabled and progressive
        self.lead.visible = law.target is TargetLaw.PROGRESS
        variance = law.normal_stiffness is NormalStiffness.VARIANCE
        self.k_min.visible = self.k_max.visible = self.profile.visible = variance
        paper = law.is_paper and not law.adapt.enabled
        self.law_md.content = (
            "In use: **the paper's help**." if paper else
            f"In use: target **{TARGET_WORDS[law.target]}**, stiffness across the path "
            f"**{STIFFNESS_WORDS[law.normal_stiffness]}**"
            + (f", **help fades**: {fading_words(law.adapt)}." if law.adapt.enabled else ".")
        )  # fmt: skip

    def _draw_profile(self) -> None:
        state = self.console.state
        law, model = state.scenario.assistance, state.model
        if law.normal_stiffness is not NormalStiffness.VARIANCE or model is None:
            return
        reference = reference_for(model, state.scenario.control.heading_speed)
        t = model.tube.t
        k = normal_stiffness_profile(reference, state.gains, law, t)
        data = (np.round(t, 2), np.round(k, 1))
        show_ranged(self.profile, data, x_range(data[0]), fitted_range(data[1], decimals=1))

    def _draw_trend(self) -> None:
        runs = self.console.state.session.runs
        if not runs:
            show_ranged(self.trend, empty(3), EMPTY_RANGE, EMPTY_RANGE, _trend_scales())
            self.trend_md.content = "_No runs yet._"
            return
        data = ids, k_t, k_n, t_b = trend_data(runs)
        x, y = x_range(ids), fitted_range(k_t, k_n, decimals=0)
        show_ranged(self.trend, data, x, y, _trend_scales(x, y, fitted_range(t_b, decimals=1)))
        marks = " · ".join(
            f"{r.id} ✔ {r.metrics.time_to_b:.1f}\u00a0s" if r.metrics.success else f"{r.id} ✘"
            for r in runs[-10:]
        )
        self.trend_md.content = f"Reached B (✔, in seconds) or not (✘), the last runs: {marks}"
