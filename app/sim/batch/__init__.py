"""Many assisted runs at once: the reference :class:`~app.sim.world.World` as arrays.

The batch steps R runs together, each quantity an array over the runs (numpy), with the same
operations in the same order as the reference classes, so that the samples agree with the
reference to rounding (positions within 1e-9 m, forces within 1e-6 N; checked in
tests/test_batch.py). Runs that end early leave the active set (the arrays are compacted), so
they stop costing.

What the batch covers, and what falls back to the reference engine per run with a named reason,
is in :mod:`app.sim.batch.runs` (``fallback_reason``) and docs/sweeps.md.
"""

from enum import StrEnum


class Engine(StrEnum):
    """Which simulator steps the assisted runs (``--engine``)."""

    BATCH = "batch"
    REFERENCE = "reference"
