"""uPlot plots over time in seconds, with labelled axes, units and a one-line legend.

uPlot treats its x scale as UNIX time unless told otherwise, and would print "1/1/70 12:00am"
under a run of a few seconds: every plot here sets ``scales.x.time = false``. The top padding
leaves room for the highest y value's label.

The options go to the browser as JSON, so no JavaScript formatter can be given: the units are
in the axis labels and in each series' legend label (``along [N]: 3.45``), and the values sent
are rounded to the resolution the legend should show (uPlot prints up to 3 decimals). An empty
plot holds no drawable point (NaN) and says so in its title, instead of a flat line at zero that
would read as data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import viser

TIME_LABEL = "time [s]"
TIME_LEGEND = "t [s]"  # the legend's entry for the time under the pointer (kept short)
TIME_DECIMALS = 2  # 10 ms
PADDING = (12, 16, 0, 2)  # top, right, bottom, left [px]
AXIS_FONT = "12px sans-serif"
Y_TICK_SPACE = 18  # px at least between two y ticks (uPlot's default, 30, leaves one tick)
ASPECT = 1.5  # width / height of the plot: tall enough for 5-7 y ticks in the panel
NO_DATA = "no run yet"


@dataclass(frozen=True)
class Quantity:
    """What a y axis shows: its label with the unit, the unit, and the rounding of values."""

    label: str  # e.g. "force [N]"
    unit: str  # e.g. "N"
    decimals: int  # the legend shows this many decimals


FORCE = Quantity("force [N]", "N", 2)
DISTANCE = Quantity("distance [mm]", "mm", 1)


def series(label: str, color: str, unit: str) -> dict:
    """One line of a plot: its legend entry with the unit (``along [N]``) and colour."""
    return {"label": f"{label} [{unit}]", "stroke": color, "width": 1.5}


def empty(n_series: int) -> tuple[np.ndarray, ...]:
    """What a plot holds with nothing to plot: 0 to 1 s and no drawable point (NaN), so no
    line is drawn (a flat line at zero would look like data)."""
    return (np.array([0.0, 1.0]),) + (np.full(2, np.nan),) * n_series


def rounded(t: np.ndarray, quantity: Quantity, *values: np.ndarray) -> tuple[np.ndarray, ...]:
    """Time and values rounded to what the legend shows (10 ms; the quantity's decimals)."""
    return (np.round(np.asarray(t, float), TIME_DECIMALS),) + tuple(
        np.round(np.asarray(v, float), quantity.decimals) for v in values
    )


class TimePlot:
    """A plot of lines against time in seconds; ``show`` puts data in, ``clear`` empties it."""

    def __init__(
        self, gui: viser.GuiApi, title: str, quantity: Quantity, lines: tuple[tuple[str, str], ...]
    ) -> None:
        self.title, self.quantity, self.n = title, quantity, len(lines)
        axis = {"font": AXIS_FONT, "labelFont": AXIS_FONT}
        self.handle = gui.add_uplot(
            empty(self.n),
            ({"label": TIME_LEGEND}, *(series(n, c, quantity.unit) for n, c in lines)),
            title=self._title(False),
            scales={"x": {"time": False}},
            axes=(
                {"label": TIME_LABEL, **axis, "size": 30, "labelSize": 18, "labelGap": 0},
                {
                    "label": quantity.label,
                    **axis,
                    "size": 44,
                    "labelSize": 18,
                    "space": Y_TICK_SPACE,
                },
            ),  # fmt: skip
            legend={"show": True, "live": True},
            padding=PADDING,
            aspect=ASPECT,
        )

    def _title(self, has_data: bool) -> str:
        return self.title if has_data else f"{self.title} — {NO_DATA}"

    def show(self, t: np.ndarray, *values: np.ndarray) -> None:
        """Plot ``values`` (one array per line, in the quantity's unit) against ``t`` [s]."""
        self.handle.data = rounded(t, self.quantity, *values)
        self._set_title(True)

    def clear(self) -> None:
        """No line, and the title says there is nothing yet."""
        self.handle.data = empty(self.n)
        self._set_title(False)

    def _set_title(self, has_data: bool) -> None:
        title = self._title(has_data)
        if self.handle.title != title:
            self.handle.title = title

    @property
    def has_data(self) -> bool:
        return bool(np.isfinite(np.concatenate(self.handle.data[1:])).any())
