"""What a command changed, as the listeners (panels, scene) are told it."""

from __future__ import annotations

from enum import StrEnum


class Changed(StrEnum):
    """What changed, for the listeners."""

    SESSION = "session"  # another session (or its child profile)
    TRIALS = "trials"
    MODEL = "model"
    RUNS = "runs"
    GAINS = "gains"  # the gains in use
    BASELINE = "baseline"
    SETTINGS = "settings"  # the scenario's learning settings (K)
    EVENTS = "events"  # the session's event log
    SAFETY = "safety"  # its safety limits
    ASSISTANCE = "assistance"  # its assistance law (scenario.assistance)
    CONTROLS = "controls"  # what may be started now (a run, a batch or the E-stop changed)
    SAVED = "saved"  # the session reached the disk, or could not
    NOTES = "notes"  # the therapist's notes and goals (Session.notes)
