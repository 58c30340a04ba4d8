"""View: the camera's buttons (the task, the table from above), the colour key of the 3-D view,
and whether the last trial's or run's trace is drawn."""

from __future__ import annotations

from typing import TYPE_CHECKING

import viser

from app.console import camera
from app.console.camera import View
from app.console.layers import COLORS, LAYER_LABELS
from app.console.scene import (
    BOX_A,
    BOX_B,
    CHILD,
    DROP_ZONE,
    HAND,
    HANDLE_HOVERED,
    HANDLE_SQUARE,
    MASTER,
    SLAVE,
    TANGENTIAL,
    TARGET,
    TOKEN,
    TRACE_M,
    TRACE_S,
)
from app.console.state import SESSION

if TYPE_CHECKING:
    from app.console.app import Console

VIEW_BUTTONS = {"Reset view": View.TASK, "Top view": View.TOP}
# what the colour key names, in the colours the scene draws them with
KEY = (
    ("box A (start)", BOX_A),
    ("box B (goal)", BOX_B),
    ("token", TOKEN),
    ("master arm, the child's hand", MASTER),
    ("the child's springs", CHILD),
    ("slave arm over the table (see-through)", SLAVE),
    ("B's drop zone: the token drops as soon as the coil is inside it", DROP_ZONE),
    ("the square you drag: your hand is its middle", HANDLE_SQUARE),
    ("the square under the pointer", HANDLE_HOVERED),
    ("your hand (pink ball, at the square's middle) and its pull on the slave (line)", HAND),
    ("last trace: child's hand", TRACE_M),
    ("last trace: slave", TRACE_S),
    ("moving target", TARGET),
    ("target's direction of travel", TANGENTIAL),
) + tuple((LAYER_LABELS[name], color) for name, color in COLORS.items())


def swatch(color: tuple[int, int, int]) -> str:
    """A small square of ``color`` in the GUI's markdown (inline HTML)."""
    r, g, b = color
    return (
        f'<span style="display:inline-block;width:0.9em;height:0.9em;vertical-align:middle;'
        f'background:rgb({r},{g},{b});border:1px solid #888"></span>'
    )


def colour_key() -> str:
    """The colour key as markdown: one line per colour of the view."""
    return "  \n".join(f"{swatch(color)} {label}" for label, color in KEY)


class ViewPanel:
    """Camera buttons, the colour key and the trace switch."""

    def __init__(self, console: Console) -> None:
        self.console = console
        server = console.server
        gui, cb = server.gui, console.callback
        # the panel docked at the right: the 3-D view is the rest of the window, not under it
        gui.main_panel.dock_right()
        camera.set_initial(server, self.pose(View.TASK))
        self.buttons = gui.add_button_group("View", tuple(VIEW_BUTTONS))
        with gui.add_folder("Colour key", expand_by_default=False):
            self.key = gui.add_markdown(colour_key())
            self.show_trace = gui.add_checkbox(
                "Show the last trace", True, hint="the path of the last trial or run, drawn live"
            )
        self.buttons.on_click(self._clicked)
        self.show_trace.on_update(cb(self.trace_switched))
        server.on_client_connect(self._connected)

    def pose(self, view: View) -> camera.CameraPose:
        return camera.view_of(self.console.state.scenario, view)

    def _connected(self, client: viser.ClientHandle) -> None:
        """A new tab: its zoom is kept around the table (its camera starts at the default)."""
        try:
            camera.limit_zoom(client, self.pose(View.TASK))
        except Exception as e:  # the tab left at once
            self.console.report(e, client, "setting up the view")

    @property
    def own_view_uuids(self) -> set[str]:
        """The buttons that move only the pressing tab's camera (an observer may press them:
        guard.restrict_roles)."""
        return {self.buttons._impl.uuid}

    def _clicked(self, event: viser.GuiEvent) -> None:
        # the camera is the clicking tab's own: nothing shared changes, so not on the owner
        view = VIEW_BUTTONS.get(event.target.value)
        try:
            if view is None:
                raise ValueError(f"no such view: {event.target.value!r}")
            if event.client is None:  # a press with no tab: no camera of its own to move
                raise ValueError("a view button pressed with no tab: no camera moved")
            self.show(view, event.client)  # that tab's camera only, never every tab's
        except Exception as e:
            self.console.report(e, event.client, "view")

    def show(self, view: View, client: viser.ClientHandle | None = None) -> None:
        """Move ``client``'s camera (every tab's when None) to ``view``."""
        clients = [client] if client is not None else self.console.server.get_clients().values()
        for c in list(clients):
            camera.apply(c, self.pose(view), self.pose(View.TASK))

    def trace_switched(self, client: viser.ClientHandle | None = None) -> None:
        self.console.scene.show_traces(bool(self.show_trace.value))

    def refresh(self, what: set[str]) -> None:
        if SESSION in what:  # another table or master: new tabs start framed on it
            camera.set_initial(self.console.server, self.pose(View.TASK))
