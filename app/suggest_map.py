"""The picture of *Suggest gains*' map (:func:`app.suggest.gain_map`): where the child reaches B
and how hard the robot pushes, over k_T x k_N, with Table 1's six, the current setting and the
pick marked. A matplotlib Figure on the Agg canvas (no display), as an RGB array for the console
or PNG bytes for a file.

Drawn for speed (the therapist waits for it after the previews): the panels sit at fixed places
(no layout engine, which took half the drawing) and the logarithmic axes carry fixed ticks at
1, 3 (or 1, 2, 5) x 10^n (no tick search, no minor ticks); bench/batch_bench.py times it.
"""

from __future__ import annotations

import io

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.ticker import FixedLocator, NullLocator

from app.suggest import CURRENT, Candidate, GainMap, design_rule

MISS_COLOUR = "#d9d9d9"  # settings that do not bring the child to B
_SHORT = {"T<N ST=": "ST", "N<T SN=": "SN"}
_PANELS = ((0.085, 0.12, 0.31, 0.74), (0.575, 0.12, 0.31, 0.74))  # [left, bottom, w, h] of 1
_BARS = ((0.405, 0.12, 0.013, 0.74), (0.895, 0.12, 0.013, 0.74))  # their colour bars


def _edges(values: tuple[float, ...]) -> np.ndarray:
    """Cell edges of a geometric grid: the geometric means of neighbours, and one half-step
    beyond each end."""
    v = np.log(np.asarray(values))
    mid = (v[1:] + v[:-1]) / 2
    return np.exp(np.r_[v[0] - (v[1] - v[0]) / 2, mid, v[-1] + (v[-1] - v[-2]) / 2])


def _label(c: Candidate) -> str:
    if c.name == CURRENT:
        return "now"
    for long, short in _SHORT.items():
        if c.name.startswith(long):
            return short + c.name[len(long) :]
    return c.name


def _mark(ax, gmap: GainMap) -> None:
    for c in gmap.marks:
        kt, kn = c.gains.tangential.k, c.gains.normal.k
        style = "s" if c.name == CURRENT else "o"
        ax.plot(kt, kn, style, ms=7, mfc="white" if c.reaches_b else "none", mec="black", mew=1.2)
        ax.annotate(_label(c), (kt, kn), xytext=(5, 4), textcoords="offset points", fontsize=8)
    if gmap.pick is not None:
        p = gmap.pick.gains
        ax.plot(p.tangential.k, p.normal.k, "*", ms=16, mfc="gold", mec="black", mew=1.0)
    ax.set_xscale("log")
    ax.set_yscale("log")
    for axis, values in ((ax.xaxis, gmap.k_t), (ax.yaxis, gmap.k_n)):
        ticks = _ticks(values, (1, 3) if axis is ax.xaxis else (1, 2, 5))
        axis.set_major_locator(FixedLocator(ticks))
        axis.set_minor_locator(NullLocator())
        axis.set_ticks(ticks, labels=[f"{t:g}" for t in ticks])
    ax.set_xlabel("k_T, stiffness along the path [N/m]")
    ax.set_ylabel("k_N, stiffness across the path [N/m]")


def _ticks(values: tuple[float, ...], steps: tuple[int, ...]) -> list[float]:
    """The steps x 10^n within the grid's range."""
    lo, hi = min(values), max(values)
    decades = range(int(np.floor(np.log10(lo))), int(np.ceil(np.log10(hi))) + 1)
    return [m * 10.0**d for d in decades for m in steps if lo <= m * 10.0**d <= hi]


def map_figure(gmap: GainMap) -> Figure:
    """Two panels over k_T x k_N: time to B (grey where B is not reached) and the peak force
    on the child's hand, the reach border drawn on both."""
    fig = Figure(figsize=(10.0, 4.4), dpi=90)
    ex, ey = _edges(gmap.k_t), _edges(gmap.k_n)
    kt, kn = np.meshgrid(gmap.k_t, gmap.k_n)
    reached = gmap.reaches.astype(float)
    panels = (
        ("Time to B [s] (grey: B not reached)", gmap.time_to_b, "viridis_r"),
        ("Peak force on the child's hand [N]", gmap.peak_force, "magma_r"),
    )
    for n, (title, values, cmap) in enumerate(panels, start=1):
        ax = fig.add_axes(_PANELS[n - 1])
        ax.pcolormesh(ex, ey, np.where(gmap.reaches, 0.0, 1.0), cmap=ListedColormap(
            ["none", MISS_COLOUR]), vmin=0, vmax=1, shading="flat")  # fmt: skip
        shown = np.ma.masked_invalid(values if n == 2 else np.where(gmap.reaches, values, np.nan))
        mesh = ax.pcolormesh(ex, ey, shown, cmap=cmap, shading="flat")
        fig.colorbar(mesh, cax=fig.add_axes(_BARS[n - 1]))
        if 0.0 < reached.mean() < 1.0:
            ax.contour(kt, kn, reached, levels=[0.5], colors="black", linewidths=1.2)
        _mark(ax, gmap)
        ax.set_title(title, fontsize=10)
    pick = "none reaches B" if gmap.pick is None else f"★ pick: {_pick_words(gmap.pick)}"
    xi, wn = design_rule()
    fig.suptitle(f"{gmap.size} settings of k_T × k_N (m, c from ξ = {xi:.2g}, ω_n = {wn:.3g} "
                 f"rad/s, as Table 1); ○ Table 1, □ now; {pick}", fontsize=10, y=0.98)  # fmt: skip
    return fig


def _pick_words(c: Candidate) -> str:
    g = c.gains
    return f"k_T {g.tangential.k:.0f}, k_N {g.normal.k:.0f} N/m, {c.peak_force:.1f} N"


def map_rgb(gmap: GainMap) -> np.ndarray:
    """The figure as an (h, w, 3) uint8 image (the console's ``add_image``)."""
    canvas = FigureCanvasAgg(map_figure(gmap))
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def map_png(gmap: GainMap) -> bytes:
    """The figure as PNG bytes."""
    buf = io.BytesIO()
    FigureCanvasAgg(map_figure(gmap)).print_png(buf)
    return buf.getvalue()
