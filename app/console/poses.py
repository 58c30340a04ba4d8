"""The :class:`~app.sim.world.Pose` of a stored sample, for replaying a recording in the scene."""

from __future__ import annotations

import numpy as np

from app.assist.reference import ReferenceTrajectory
from app.config import Scenario
from app.evaluate import model_time
from app.session import Recording
from app.sim.field import TokenState
from app.sim.master import PlanarArm
from app.sim.slave import phantom_joint_angles
from app.sim.world import Pose


def pose_at(
    scenario: Scenario, rec: Recording, i: int, reference: ReferenceTrajectory | None = None
) -> Pose:
    """The :class:`Pose` of sample i of a stored recording, for replays.

    Joint angles come from the recorded positions by inverse kinematics, the token's state from
    the pick and drop times, the T-N frame from ``reference`` (the model's) if given.
    """
    t = float(rec.t[i])
    handle = tuple(map(float, rec.master_xy[i]))
    arm = PlanarArm(scenario.master)
    q = arm.inverse_kinematics(*handle)
    arm.q1, arm.q2 = q
    slave = tuple(map(float, rec.slave_xy[i]))
    if rec.drop_time is not None and t >= rec.drop_time:
        state = TokenState.PLACED
    elif rec.pick_time is not None and t >= rec.pick_time:
        state = TokenState.CARRIED
    else:
        state = TokenState.READY

    def pair(signal: np.ndarray | None, default: tuple[float, float]) -> tuple[float, float]:
        return default if signal is None else (float(signal[i, 0]), float(signal[i, 1]))

    heading = 0.0
    if reference is not None:
        tm = model_time(rec.kind, rec.t, reference.model)[i]
        heading = float(reference.heading_at(np.array([tm]))[0])
    return Pose(
        t=t,
        mode=rec.kind,
        master_joints=q,
        master_elbow=arm.elbow_position(),
        handle=handle,
        slave_joints=phantom_joint_angles(scenario.slave, *slave),
        slave=slave,
        token=pair(rec.token_xy, slave),
        token_state=state,
        hand=pair(rec.handle_xy, slave),
        target=pair(rec.target_xy, handle),
        heading=heading,
        x_des=pair(rec.x_des_xy, handle),
        f_child=pair(rec.f_child_xy, (0.0, 0.0)),
        f_therapist=pair(rec.f_therapist_xy, (0.0, 0.0)),
        f_master=pair(rec.f_master_xy, (0.0, 0.0)),
    )
