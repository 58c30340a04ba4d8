"""Learn: K, the Learn button (also automatic after each trial), layers and fit diagnostics."""

from __future__ import annotations

from concurrent.futures import Future
from typing import TYPE_CHECKING

import viser

from app.config import LearnConfig, bounds
from app.console.layers import LAYER_HINTS, LAYER_LABELS, LAYERS
from app.console.owner import owned
from app.console.panels.sessions import md_escape
from app.console.state import MODEL, SESSION, SETTINGS, TRIALS

if TYPE_CHECKING:
    from app.console.app import Console
    from app.learn.trajectory import TrajectoryModel

K_MIN, K_MAX = (int(v) for v in bounds(LearnConfig, "n_components"))  # what the scenario takes
SIGMA_RANGE = (0.5, 3.0)
NBSP = "\u00a0"  # a number and its unit never break apart


class LearnPanel:
    """GMM by EM and GMR: fit on the session's trials and show what was learnt (Fig. 8)."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.owner = console.owner
        gui, cb = console.server.gui, console.callback
        k = console.state.scenario.learn.n_components
        self._syncing = False
        with gui.add_folder("Learn"):
            self.k = gui.add_slider(
                "Detail of the learnt path", K_MIN, K_MAX, 1, k,
                hint="K, the number of Gaussians of the mixture (GMM, fitted by EM): more follow "
                "a winding path more closely",
            )  # fmt: skip
            self.auto = gui.add_checkbox("Learn after each new trial", True)
            self.learn_button = gui.add_button("Learn", color="blue")
            self.diagnostics = gui.add_markdown("")
            with gui.add_folder("Details for researchers", expand_by_default=False):
                self.details = gui.add_markdown("")
            with gui.add_folder("Layers"):
                self.layer_boxes = {
                    name: gui.add_checkbox(LAYER_LABELS[name], True, hint=LAYER_HINTS[name])
                    for name in LAYERS
                }
                self.sigma = gui.add_slider(
                    "Width of the band", *SIGMA_RANGE, 0.5, 2.0,
                    hint="the half-width of the variability band in standard deviations σ of "
                    "the GMR tube, eq. (16)",
                )  # fmt: skip
        self.learn_button.on_click(cb(self.learn_now))
        self.k.on_update(cb(self.k_changed))
        self.sigma.on_update(cb(self.sigma_changed))
        for name, box in self.layer_boxes.items():
            box.on_update(cb(lambda client, name=name: self.toggle_layer(name)))

    @property
    def auto_learn(self) -> bool:
        return bool(self.auto.value)

    # --- callbacks (on the owner thread) ------------------------------------------------------
    @owned
    def learn_now(self, client: viser.ClientHandle | None = None) -> Future:
        """Fit the GMM with the K of the slider on every trial; a notification while it fits."""
        console = self.console
        k = self._read_k(client)
        body = f"learning the path from the trials (detail {k})…"
        learning = console.busy_until(console.state.learn(k), "Learning", body, client)

        def done(finished: Future) -> None:
            session = finished.result()  # a refusal is the caller's
            model = session.model
            settled = "" if model.converged else UNSETTLED
            console.notify(
                "Model learnt", learnt_from(model.trial_ids, len(session.trials)) + settled,
                "success", client,
            )  # fmt: skip

        return self.owner.after(learning, done)

    @owned
    def k_changed(self, client: viser.ClientHandle | None = None) -> Future | None:
        """A new K: kept in the session at once, and re-learnt when learning is automatic and
        there are trials. A slider drag sends several values: only the first that differs from
        the session's K learns."""
        state = self.console.state
        if self._syncing:
            return None
        k = self._read_k(client)
        if k == state.scenario.learn.n_components:
            return None
        state.set_n_components(k)
        if self.auto_learn and state.session.trials:
            return self.learn_now(client)
        return None

    def _read_k(self, client: viser.ClientHandle | None) -> int:
        """K from the slider, clamped to its bounds (the config's). The clamp's own
        correction of the slider fires ``k_changed`` again, which must not learn a second time."""
        self._syncing = True
        try:
            fallback = self.console.state.scenario.learn.n_components
            return int(self.console.clamp_number(self.k, K_MIN, K_MAX, fallback, client))
        finally:
            self._syncing = False

    def sigma_changed(self, client: viser.ClientHandle | None = None) -> None:
        n = self.console.clamp_number(self.sigma, *SIGMA_RANGE, self.console.layers.n_sigma)
        self.console.layers.set_tube_sigma(self.console.reference, n)

    def toggle_layer(self, name: str) -> None:
        self.console.layers.set_visible(name, bool(self.layer_boxes[name].value))

    # --- view ---------------------------------------------------------------------------------
    def refresh(self, what: set[str]) -> None:
        busy = self.console.state.busy  # the model stays as it is while something moves
        self.learn_button.disabled = self.k.disabled = busy
        if not what & {SESSION, MODEL, TRIALS, SETTINGS}:
            return
        session = self.console.state.session
        model = session.model
        if what & {SESSION, SETTINGS}:
            self._syncing = True
            try:
                self.k.value = session.scenario.learn.n_components
            finally:
                self._syncing = False
        if model is None:
            n = len(session.trials)
            self.diagnostics.content = (
                f"_No model yet: {n} trial(s). Record trials, then Learn._"
                if n else "_No model yet: record demonstrations first._"
            )  # fmt: skip
            self.details.content = "_Nothing learnt yet._"
            return
        learnt = set(model.trial_ids)
        waiting = [t.id for t in session.trials if t.id not in learnt and t.metrics.success]
        failed = [t.id for t in session.trials if not t.metrics.success]
        pieces = f"{model.n_components} piece{'s' if model.n_components != 1 else ''}"
        lines = [
            f"**{learnt_from(model.trial_ids, len(session.trials))}**. The learnt movement "
            f"lasts {model.duration:.1f}{NBSP}s, described in {pieces}."
            + ("" if model.converged else UNSETTLED)
        ]
        if waiting:
            lines.append(
                f"\n_{_trials(waiting)} {'is' if len(waiting) == 1 else 'are'} not learnt from "
                "yet: press Learn._"
            )
        if failed:
            lines.append(
                f"\n_{_trials(failed)} did not place the token in B: kept, but never learnt from._"
            )
        lines += [f"\n_Note: {md_escape(note)}._" for note in model.notes]
        self.diagnostics.content = "\n".join(lines)
        self.details.content = research_details(model)


UNSETTLED = (
    " Learning stopped before it settled: press *Learn* again, or change *Detail of the "
    "learnt path*."
)


def _and(items: list) -> str:
    """'1', '1 and 2', '1, 2 and 4'."""
    words = [str(i) for i in items]
    return words[0] if len(words) == 1 else f"{', '.join(words[:-1])} and {words[-1]}"


def learnt_from(ids: list[int], n_trials: int) -> str:
    """'Learnt from trials 1, 2, 4 and 5 (4 of 5)'."""
    which = f"trial {ids[0]}" if len(ids) == 1 else f"trials {_and(ids)}"
    return f"Learnt from {which} ({len(ids)} of {n_trials})"


def research_details(model: TrajectoryModel) -> str:
    """The learning's technical figures (the folder *Details for researchers*)."""
    settled = "converged" if model.converged else "not converged"
    rows = [
        "| | |",
        "|---|---|",
        f"| Gaussians K of the GMM | {model.n_components} |",
        f"| trials used | {', '.join(map(str, model.trial_ids))} |",
        f"| log-likelihood (EM) | {model.log_likelihood:.1f} |",
        f"| EM iterations | {model.n_iter} ({settled}) |",
        f"| covariance rule | {model.covariance_rule} |",
        f"| duration of the mean | {model.duration:.2f}{NBSP}s |",
        f"| model version | {model.version} |",
    ]
    return "\n".join(rows)


def _trials(ids: list[int]) -> str:
    """'Trial 3' or 'Trials 1 and 4'."""
    return f"Trial {ids[0]}" if len(ids) == 1 else f"Trials {_and(ids)}"
