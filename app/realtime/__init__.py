"""The real-time loop in a process of its own (no viser: scripts and labs use it too).

- :mod:`~app.realtime.process`: the loop, a ``World`` stepped at the control rate against the
  monotonic clock, its deadlines counted per run (:mod:`~app.realtime.timing`);
- :mod:`~app.realtime.messages`: typed commands in, immutable snapshots and records out;
- :mod:`~app.realtime.ring`: the run's samples in shared memory;
- :mod:`~app.realtime.client`: :class:`LoopProcess`, the process seen from its user;
- :mod:`~app.realtime.plant`: the one factory the process builds its world with.
"""
