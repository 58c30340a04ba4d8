"""Learn: K, the Learn button (also automatic after each trial), layers and fit diagnostics."""

from __future__ import annotations

from concurrent.futures import Future
from typing import TYPE_CHECKING

import viser

from app.config import LearnConfig, bounds
from app.console.layers import LAYER_LABELS, LAYERS
from app.console.owner import owned
from app.console.panels.sessions import md_escape
from app.console.state import MODEL, SESSION, SETTINGS, TRIALS

if TYPE_CHECKING:
    from app.console.app import Console

K_MIN, K_MAX = (int(v) for v in bounds(LearnConfig, "n_components"))  # what the scenario takes
SIGMA_RANGE = (0.5, 3.0)
NBSP = "\u00a0"  # a number and its unit never break apart
# the layers in plain words; the paper's names go to the hints
PLAIN = {
    "trials": ("Your paths", "each demonstration's path of the slave"),
    "ellipses_1": ("Pieces, narrow", "the learnt pieces of the movement: GMM ellipses at 1 σ"),
    "ellipses_2": ("Pieces, wide", "the learnt pieces of the movement: GMM ellipses at 2 σ"),
    "mean": ("Learnt path", "the learnt average path: the GMR mean μ_t (12)"),
    "tube": (
        "Your variability",
        "a band around the learnt path: the GMR tube, ± the width below in σ (16)",
    ),
    "preview": (
        "Child's path",
        "the path the child would follow with the gains (the preview of an assisted run)",
    ),
}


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
            with gui.add_folder("Layers"):
                self.layer_boxes = {
                    name: gui.add_checkbox(*PLAIN.get(name, (LAYER_LABELS[name],))[:1], True,
                                           hint=PLAIN.get(name, ("", None))[1])
                    for name in LAYERS
                }  # fmt: skip
                self.sigma = gui.add_slider(
                    "Width of the band", *SIGMA_RANGE, 0.5, 2.0,
                    hint="the tube's half-width in standard deviations σ of GMR (16)",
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
        learning = console.busy_until(console.state.learn(k), "Learning",
                                      f"fitting K = {k} Gaussians…", client)  # fmt: skip

        def done(finished: Future) -> None:
            model = finished.result().model  # a refusal is the caller's
            console.notify(
                "Model learnt",
                f"K = {model.n_components} from {len(model.trial_ids)} trials, "
                f"{'converged' if model.converged else 'NOT converged'} in {model.n_iter} "
                "iterations",
                "success",
                client,
            )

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
            return
        learnt = set(model.trial_ids)
        waiting = [t.id for t in session.trials if t.id not in learnt and t.metrics.success]
        failed = [t.id for t in session.trials if not t.metrics.success]
        lines = [
            "| what was learnt | |",
            "|---|---|",
            f"| detail (Gaussians K) | {model.n_components} |",
            f"| from trials | {', '.join(map(str, model.trial_ids))} |",
            f"| fit score (higher: closer to the trials) | {model.log_likelihood:.1f} |",
            f"| learning | {'finished' if model.converged else 'stopped before it settled'} "
            f"after {model.n_iter} steps |",
            f"| variability rule | {model.covariance_rule} |",
            f"| learnt movement lasts | {model.duration:.2f}{NBSP}s |",
            f"| model version | {model.version} |",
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


def _trials(ids: list[int]) -> str:
    """'Trial 3' or 'Trials 1, 4'."""
    return f"Trial {ids[0]}" if len(ids) == 1 else f"Trials {', '.join(map(str, ids))}"
