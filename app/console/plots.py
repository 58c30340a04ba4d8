"""uPlot plots over time in seconds, with labelled axes and a legend.

uPlot treats its x scale as UNIX time unless told otherwise, and would print "1/1/70 12:00am"
under a run of a few seconds: every plot here sets ``scales.x.time = false``. The top padding
leaves room for the highest y value's label.
"""

from __future__ import annotations

import numpy as np
import viser

TIME_LABEL = "time [s]"
PADDING = (14, 18, 0, 4)  # top, right, bottom, left [px]
AXIS_FONT = "12px sans-serif"


def series(label: str, color: str) -> dict:
    """One line of a plot: its legend entry and colour."""
    return {"label": label, "stroke": color, "width": 1.5}


def empty(n_series: int) -> tuple[np.ndarray, ...]:
    """What a plot shows with nothing to plot: 0 to 1 s, flat lines at zero."""
    return (np.array([0.0, 1.0]),) + (np.zeros(2),) * n_series


def add_time_plot(
    gui: viser.GuiApi, title: str, y_label: str, lines: tuple[dict, ...], aspect: float = 2.0
) -> viser.GuiUplotHandle:
    """A plot of ``lines`` against time in seconds, the y axis labelled ``y_label``."""
    return gui.add_uplot(
        empty(len(lines)),
        ({"label": TIME_LABEL}, *lines),
        title=title,
        scales={"x": {"time": False}},
        axes=(
            {"label": TIME_LABEL, "font": AXIS_FONT, "labelFont": AXIS_FONT},
            {"label": y_label, "font": AXIS_FONT, "labelFont": AXIS_FONT, "size": 48},
        ),
        legend={"show": True, "live": True},
        padding=PADDING,
        aspect=aspect,
    )
