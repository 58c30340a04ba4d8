"""The three kinds of recording, one name each (the values are those stored in session files)."""

from __future__ import annotations

from enum import StrEnum


class RecordingKind(StrEnum):
    """What a recording is: the unassisted baseline (Fig. 7), a demonstration (Fig. 2, 8, 9) or
    an assisted run (Fig. 5, 10, 11). Also the mode the simulated world runs in."""

    UNASSISTED = "unassisted"
    DEMONSTRATION = "demonstration"
    ASSISTED = "assisted"

    @property
    def label(self) -> str:
        """How people call one: ``baseline``, ``trial`` or ``run``."""
        return _LABELS[self]

    @property
    def noun(self) -> str:
        """What one is called in a sentence: ``baseline``, ``demonstration``, ``assisted run``."""
        return _NOUNS[self]

    @property
    def phase(self) -> str:
        """The method's phase it belongs to, as exported (``baseline``, ``demonstration``,
        ``assisted``)."""
        return _PHASES[self]


_LABELS = {
    RecordingKind.UNASSISTED: "baseline",
    RecordingKind.DEMONSTRATION: "trial",
    RecordingKind.ASSISTED: "run",
}
_PHASES = {
    RecordingKind.UNASSISTED: "baseline",
    RecordingKind.DEMONSTRATION: "demonstration",
    RecordingKind.ASSISTED: "assisted",
}
_NOUNS = {
    RecordingKind.UNASSISTED: "baseline",
    RecordingKind.DEMONSTRATION: "demonstration",
    RecordingKind.ASSISTED: "assisted run",
}
