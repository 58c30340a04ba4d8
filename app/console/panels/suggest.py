"""*Suggest gains* in the Gains folder: the current setting, Table 1 and a map of k_T x k_N
previewed for this child and model (:func:`app.suggest.suggest_gains` with ``grid``, a job), a
small table, the map's picture (:mod:`app.suggest_map`), and the pick applied.

When the box is built, the batch simulator's compiled kernel is loaded on a thread of its own
(:func:`app.sim.batch.runs.start_warm_up`, once per process; it touches no console state), so
the first Suggest does not wait for numba."""

from __future__ import annotations

from concurrent.futures import Future
from typing import TYPE_CHECKING

import numpy as np
import viser

from app.assist.presets import preset_words, table1_presets
from app.config import Scenario
from app.console.changes import Changed
from app.console.owner import owned
from app.evaluate import end_note
from app.learn.trajectory import TrajectoryModel
from app.sim.batch.runs import start_warm_up
from app.suggest import GRID_N, SEARCHED, Suggestion, suggest_gains
from app.suggest_map import map_rgb

if TYPE_CHECKING:
    from app.console.app import Console
    from app.console.panels.gains import GainsPanel

HINT = (
    f"tries the current setting, the six of the paper's Table 1 and {GRID_N * GRID_N} settings "
    "of the stiffness along and across the path with this child and model (a few seconds), "
    "shows on a map where the child reaches B and how hard the robot pushes, and picks the "
    "gentlest that brings the child to B: the lowest peak force on the child's hand, then the "
    "lowest stiffness"
)
MAP_LABEL = "Where the child reaches B"


class SuggestBox:
    """The button, its table and the last suggestion (created inside the Gains folder)."""

    def __init__(self, console: Console, gains: GainsPanel) -> None:
        self.console = console
        self.owner = console.owner
        self.gains = gains
        self.last: Suggestion | None = None
        gui = console.server.gui
        self.button = gui.add_button("Suggest gains", color="teal", hint=HINT)
        self.table = gui.add_markdown("")
        self.image = gui.add_image(np.zeros((1, 1, 3), np.uint8), label=MAP_LABEL, visible=False)
        self.button.on_click(console.callback(self.suggest))
        start_warm_up()  # the batch kernel loaded meanwhile, off the owner thread

    @owned
    def suggest(self, client: viser.ClientHandle | None = None) -> Future:
        """Preview the settings and draw the map on the job thread; then show them and use
        the pick."""
        state = self.console.state
        model, scenario, current = state.model, state.scenario, state.gains
        if model is None:
            raise RuntimeError("no model yet: record demonstrations and learn first")
        session = state.session.name
        self.button.disabled = True
        self.table.content = f"_Trying {GRID_N * GRID_N + 1 + len(table1_presets())} settings…_"

        def work() -> tuple[Suggestion, np.ndarray]:
            suggestion = suggest_gains(scenario, model, current, grid=True)
            return suggestion, map_rgb(suggestion.map)

        def then(done: Future) -> Suggestion:
            self.button.disabled = False
            if done.exception() is not None:
                self.table.content = ""
                raise done.exception()
            suggestion, picture = done.result()
            if state.session.name != session or state.model is not model:
                self.table.content = ""
                raise RuntimeError(
                    "the session or its model changed while the settings were tried: press "
                    "Suggest gains again"
                )
            verdict = _verdict(suggestion, scenario, model)
            self.table.content = suggestion.table() + "\n\n" + verdict
            self.image.image = picture
            self.image.visible = True
            if suggestion.pick is not None:
                self.gains.set_gains(suggestion.pick.gains)  # the preview follows
            self.last = suggestion  # last: whoever sees it sees the pick in use
            if suggestion.pick is None:
                self.console.notify("No setting found", verdict, "error", client)
            else:
                self.console.notify("Gains suggested", verdict, "success", client)
            return suggestion

        return self.owner.job(work, then)

    def refresh(self, what: set[str]) -> None:
        """A new session or model: the old table no longer applies. Gains changed by hand
        after it: the table stays, saying it was made for other gains."""
        if what & {Changed.SESSION, Changed.MODEL, Changed.ASSISTANCE}:
            self.last = None
            self.table.content = ""
            self.image.visible = False
        elif Changed.GAINS in what and self.last is not None:
            pick = self.last.pick
            if pick is None or self.console.state.gains != pick.gains:
                self.table.content = (
                    "_Tried before the gains were changed by hand: press Suggest gains again to "
                    "try the setting now in use._\n\n" + self.last.table()
                )
        self.button.disabled = self.console.state.model is None


def _verdict(suggestion: Suggestion, scenario: Scenario, model: TrajectoryModel) -> str:
    pick = suggestion.pick
    if pick is None:
        why = end_note(scenario, model)
        return "None of the settings tried brings this child to B. " + (
            f"Why: {why}."
            if why
            else "Try firmer values by hand, or record the demonstrations "
            "again, each ending with the handle held still over the middle of B."
        )
    if pick.gains.preset:
        name = preset_words(pick.gains.preset)
    elif pick.name.startswith(SEARCHED):
        name = f"the map's {pick.name.removeprefix(SEARCHED + ': ')}"
    else:
        name = "the current own values"
    return f"In use now: {name}, the gentlest setting that brings the child to B."
