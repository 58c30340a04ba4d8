"""uPlot plots over time in seconds, with labelled axes, units and a one-line legend.

uPlot treats its x scale as UNIX time unless told otherwise, and would print "1/1/70 12:00am"
under a run of a few seconds: every plot here sets ``scales.x.time = false``. The top padding
leaves room for the highest y value's label.

The options go to the browser as JSON, so no JavaScript formatter can be given: the units are
in the axis labels and in each series' legend label (``along [N]: 3.45``), and the values sent
are rounded to the resolution the legend should show (uPlot prints up to 3 decimals). An empty
plot holds no drawable point (NaN) and says so in its title, instead of a flat line at zero that
would read as data.

Every plot is sent its x and y ranges with its data (``scales``): uPlot is never left to range
itself. viser 1.1.1's client re-ranges an auto-ranged x axis after a data change in a React
effect that keeps the zoom the chart had relative to its previous data; a title change (the
first data remove *no run yet*) rebuilds the uPlot chart in the same update, and the effect can
then carry the empty plot's 0-1 s onto the new chart. Seen in Chromium on the first assisted
run of a fresh console: all three plots at 0-1 s of a 6.9 s run, and their y axes ranged on
that first second only (uPlot ranges y on the x window shown). An explicit ``range`` is pinned
by the client when it builds the chart and kept through every data update, whatever order the
updates arrive in. A change of range rebuilds the chart in the browser (a few ms), so a live
plot keeps its ranges while it grows (see :mod:`app.console.live`).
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
Y_STEPS = 5  # the y range is a whole number of 1-2-5 steps, at least this many over the data
EMPTY_RANGE = (0.0, 1.0)  # the empty plot's x and y ranges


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


def nice_step(span: float) -> float:
    """The smallest 1, 2 or 5 x 10^k at least ``span / Y_STEPS`` (a tick step of the range)."""
    raw = span / Y_STEPS
    power = 10.0 ** np.floor(np.log10(raw))
    return float(next(m * power for m in (1.0, 2.0, 5.0, 10.0) if m * power >= raw * (1 - 1e-9)))


def fitted_range(*values: np.ndarray, decimals: int = 2) -> tuple[float, float]:
    """A y range that holds every finite value: their min and max rounded out to a 1-2-5 step
    (within one step of the data on each side). A flat line gets a span of ten times the
    legend's resolution; no finite value gives the empty plot's range."""
    finite = np.concatenate([np.ravel(np.asarray(v, float)) for v in values] or [np.empty(0)])
    finite = finite[np.isfinite(finite)]
    if finite.size == 0:
        return EMPTY_RANGE
    lo, hi = float(finite.min()), float(finite.max())
    if hi - lo < 10.0 ** (1 - decimals):  # flat: centre it
        half = 5.0 * 10.0**-decimals
        lo, hi = lo - half, hi + half
    step = nice_step(hi - lo)
    return float(np.floor(lo / step) * step), float(np.ceil(hi / step) * step)


def x_range(t: np.ndarray) -> tuple[float, float]:
    """The time axis of ``t``: its first to its last sample (1 s for a single sample)."""
    if len(t) == 0:
        return EMPTY_RANGE
    t0, t1 = float(t[0]), float(t[-1])
    return (t0, t1) if t1 > t0 else (t0, t0 + 1.0)


def scales(x: tuple[float, float], y: tuple[float, float]) -> dict:
    """uPlot scales with both ranges given (seconds on x, not UNIX time)."""
    return {"x": {"time": False, "range": x}, "y": {"range": y}}


def show_ranged(handle: viser.GuiUplotHandle, data: tuple[np.ndarray, ...],
                x: tuple[float, float], y: tuple[float, float],
                all_scales: dict | None = None) -> None:  # fmt: skip
    """Data and both ranges into a uPlot handle (the ranges only when they change);
    ``all_scales`` for a plot with more scales than x and y (it holds x and y too)."""
    wanted = scales(x, y) if all_scales is None else all_scales
    if handle.scales != wanted:
        handle.scales = wanted
    handle.data = data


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
            scales=scales(EMPTY_RANGE, EMPTY_RANGE),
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

    def show(
        self,
        t: np.ndarray,
        *values: np.ndarray,
        x: tuple[float, float] | None = None,
        y: tuple[float, float] | None = None,
    ) -> None:
        """Plot ``values`` (one array per line, in the quantity's unit) against ``t`` [s], over
        ``x`` (default: the first to the last time) and ``y`` (default: fitted to the values)."""
        data = rounded(t, self.quantity, *values)
        x = x_range(data[0]) if x is None else x
        y = fitted_range(*data[1:], decimals=self.quantity.decimals) if y is None else y
        show_ranged(self.handle, data, x, y)
        self._set_title(True)

    def clear(self) -> None:
        """No line, and the title says there is nothing yet."""
        show_ranged(self.handle, empty(self.n), EMPTY_RANGE, EMPTY_RANGE)
        self._set_title(False)

    @property
    def ranges(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The x and y ranges the plot was last sent."""
        s = self.handle.scales
        return tuple(s["x"]["range"]), tuple(s["y"]["range"])

    def _set_title(self, has_data: bool) -> None:
        title = self._title(has_data)
        if self.handle.title != title:
            self.handle.title = title

    @property
    def has_data(self) -> bool:
        return bool(np.isfinite(np.concatenate(self.handle.data[1:])).any())
