"""What the learning draws on the play table (Fig. 8): the demonstrated paths, the GMM ellipses
(X1-X2 projection, 1 and 2 sigma), the GMR mean and its tube, and the assisted-path preview.

Each layer is one scene node that can be shown or hidden; an empty layer is a hidden node.
Nothing non-finite is sent to the scene: a path is cut where a sample is NaN or infinite, a
segment or tube cross-section with such a point is dropped (with a log warning), and a layer
left with nothing drawable is hidden.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
import viser

from app.assist.reference import ReferenceTrajectory
from app.console.shapes import (
    closed_outlines,
    decimate,
    finite_runs,
    finite_segments,
    lift,
    polyline,
    ribbon,
)
from app.session import Recording

log = logging.getLogger(__name__)

LAYERS = ("trials", "ellipses_1", "ellipses_2", "mean", "tube", "preview")
# one name per layer, in a therapist's words, used by the colour key, the layer switches, the
# gains sentence and the guide; the paper's terms (GMM, GMR, sigma) only in the hints
LAYER_LABELS = {
    "trials": "Your demonstrations",
    "ellipses_1": "Learnt pieces, narrow",
    "ellipses_2": "Learnt pieces, wide",
    "mean": "Learnt path",
    "tube": "Variability band",
    "preview": "Child's path (preview)",
}
LAYER_HINTS = {
    "trials": "the path of each demonstration (Fig. 8a)",
    "ellipses_1": "the pieces of the movement the computer learnt: the GMM's Gaussians as "
    "ellipses at 1 σ (Fig. 8b)",
    "ellipses_2": "the pieces of the movement the computer learnt: the GMM's Gaussians as "
    "ellipses at 2 σ (Fig. 8b)",
    "mean": "the learnt average path: the GMR mean μ_t, eq. (12) (Fig. 8c)",
    "tube": "how much your demonstrations varied around the learnt path: the GMR tube, "
    "± the band's width in σ of eq. (16)",
    "preview": "the path the child would follow with the gains in use: a preview of an "
    "assisted run (purple)",
}
Z = {"trials": 0.001, "ellipses_1": 0.0015, "ellipses_2": 0.0014, "mean": 0.002, "tube": 0.0008}
Z_PREVIEW = 0.0025
COLORS = {  # each reads on the pale wood of the table (and differs from the others)
    "trials": (90, 90, 90),
    "ellipses_1": (30, 90, 200),
    "ellipses_2": (120, 160, 230),
    "mean": (20, 20, 160),
    "tube": (0, 170, 190),
    "preview": (140, 60, 220),
}
TUBE_OPACITY = 0.45
EMPTY = np.zeros((1, 2, 3))
EMPTY_MESH = (np.zeros((3, 3), np.float32), np.array([[0, 1, 2]], np.uint32))


def _path_segments(layer: str, paths: Sequence[np.ndarray], spacing: float | None, z: float):
    """(n, 2) paths as segments at height z, each cut where it is not finite (None if empty)."""
    parts, cut = [], 0
    for path in paths:
        runs = finite_runs(path)
        if sum(len(r) for r in runs) != len(np.asarray(path).reshape(-1, 2)):
            cut += 1
        for run in runs:
            parts.append(polyline(lift(run if spacing is None else decimate(run, spacing), z)))
    if cut:
        log.warning("%s: %d path(s) hold non-finite points; those points are not drawn", layer, cut)
    return np.concatenate(parts) if parts else None


class ModelLayers:
    """Scene nodes of the learnt model and the preview, with one visibility switch per layer."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        scene = server.scene
        self.wanted = dict.fromkeys(LAYERS, True)
        self.has = dict.fromkeys(LAYERS, False)
        self.nodes: dict[str, object] = {}
        for name in ("trials", "ellipses_1", "ellipses_2", "mean", "preview"):
            thick = {"mean": 0.003, "preview": 0.003}.get(name, 0.0015)
            self.nodes[name] = scene.add_line_segments(
                f"/model/{name}", EMPTY, COLORS[name], thickness=thick, visible=False
            )
        self.tube_border = scene.add_line_segments(
            "/model/tube_border", EMPTY, COLORS["tube"], thickness=0.0015, visible=False
        )
        self.nodes["tube"] = scene.add_mesh_simple(
            "/model/tube", *EMPTY_MESH, color=COLORS["tube"], opacity=TUBE_OPACITY, side="double",
            visible=False,
        )  # fmt: skip
        self.n_sigma = 2.0
        self.preview_xy: np.ndarray | None = None

    def set_visible(self, layer: str, visible: bool) -> None:
        """The user's switch for one layer (an empty layer stays hidden)."""
        if layer not in self.wanted:
            raise ValueError(f"unknown layer {layer!r}: one of {LAYERS}")
        self.wanted[layer] = bool(visible)
        self._show(layer)

    def visible(self, layer: str) -> bool:
        return self.wanted[layer] and self.has[layer]

    def _show(self, layer: str) -> None:
        on = self.visible(layer)
        self.nodes[layer].visible = on
        if layer == "tube":
            self.tube_border.visible = on

    def _set_lines(self, layer: str, segments: np.ndarray | None) -> None:
        if segments is not None:
            segments, dropped = finite_segments(segments)
            if dropped:
                log.warning("%s: %d segment(s) with non-finite points not drawn", layer, dropped)
        self.has[layer] = segments is not None and len(segments) > 0
        self.nodes[layer].points = segments if self.has[layer] else EMPTY
        self._show(layer)

    def draw_trials(self, trials: list[Recording]) -> None:
        """The master path of every demonstration (Fig. 8a)."""
        paths = [r.master_xy for r in trials]
        self._set_lines("trials", _path_segments("trials", paths, 0.002, Z["trials"]))

    def draw_model(self, reference: ReferenceTrajectory | None) -> None:
        """Ellipses, mean and tube of the learnt model (Fig. 8b, 8c); None clears them."""
        with self.server.atomic():
            if reference is None:
                for layer in ("ellipses_1", "ellipses_2", "mean"):
                    self._set_lines(layer, None)
                self.has["tube"] = False
                self._show("tube")
                return
            model = reference.model
            for layer, n in (("ellipses_1", 1.0), ("ellipses_2", 2.0)):
                self._set_lines(layer, closed_outlines(model.ellipses(n, 48), Z[layer]))
            tube = model.tube
            self._set_lines("mean", _path_segments("mean", [tube.mean], None, Z["mean"]))
            self._draw_tube(reference)

    def set_tube_sigma(self, reference: ReferenceTrajectory | None, n_sigma: float) -> None:
        self.n_sigma = float(n_sigma)
        if reference is not None:
            self._draw_tube(reference)

    def _draw_tube(self, reference: ReferenceTrajectory) -> None:
        left, right = reference.tube_borders(self.n_sigma)
        vertices, faces = ribbon(left, right, Z["tube"])
        borders = _path_segments("tube", [left, right], None, Z["tube"])
        self.has["tube"] = len(faces) > 0 and borders is not None
        if not self.has["tube"]:
            log.warning("tube: no finite cross-section to draw; the layer is hidden")
            vertices, faces = EMPTY_MESH
        node = self.nodes["tube"]
        node.vertices, node.faces = vertices, faces
        self.tube_border.points = borders if self.has["tube"] else EMPTY
        self._show("tube")

    def draw_preview(self, master_xy: np.ndarray | None) -> None:
        """The master path of the assisted run the current gains would give."""
        self.preview_xy = master_xy
        segments = (
            None if master_xy is None else _path_segments("preview", [master_xy], 0.002, Z_PREVIEW)
        )
        self._set_lines("preview", segments)
