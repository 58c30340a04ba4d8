"""Numbers typed or slid in the GUI: used when within their bounds, never clamped mid-typing."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import viser

if TYPE_CHECKING:
    from app.console.app import Console

TYPING_PAUSE_S = 1.5  # an out-of-range number still in its box after this is put back


def checked_number(
    console: Console,
    handle: Any,
    lo: float,
    hi: float,
    fallback: float,
    client: viser.ClientHandle | None = None,
) -> float:
    """A GUI number kept within [lo, hi]; ``fallback`` is the value in use.

    NaN is refused at once (the box shows the value in use again). An out-of-range number
    is not used either, but the box is left as it is for a moment: typed digit by digit, a
    number passes through values out of range on its way ("2" before "2000"), and writing
    the value in use back at every keystroke would mix it into what is typed. If the box
    still holds that number after ``TYPING_PAUSE_S``, the value in use is put back and the
    sender is told."""
    value = handle.value
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if v != v:  # NaN
        console.notify(
            "Value refused", f"{handle.label}: {value!r} is not a number", "error", client
        )
        handle.value = fallback
        return fallback
    if not lo <= v <= hi:
        _put_back_later(console, handle, value, fallback, f"outside {lo:g}..{hi:g}", client)
        return fallback
    return v


def _put_back_later(
    console: Console,
    handle: Any,
    value: Any,
    fallback: float,
    why: str,
    client: viser.ClientHandle | None,
) -> None:
    def check() -> None:
        if handle.value == value:  # nobody typed on: the value in use goes back in
            handle.value = type(value)(fallback) if isinstance(value, int) else fallback
            console.notify(
                "Value not used",
                f"{handle.label}: {value!r} is {why}: kept {fallback:g}",
                "error",
                client,
            )

    console.owner.later(TYPING_PAUSE_S, check)
