"""What crosses between the console (or a script) and the loop's process: typed and immutable.

Commands go in, in order, on one pipe; snapshots, the end of a run and faults come out on
another. Everything here is picklable (the process is started with the *spawn* method).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from app.config import AssistGains, Scenario
from app.device.types import Capabilities, Lifecycle
from app.kinds import RecordingKind
from app.learn.trajectory import TrajectoryModel
from app.realtime.timing import LoopTiming
from app.sim.field import TokenState
from app.sim.world import AssistController, HandSource, Pose, SimRun

SPEEDS = (0.5, 1.0, 2.0, 4.0)  # replay speeds a run may play at


class LoopState(Enum):
    """What the real-time loop is doing."""

    IDLE = "idle"  # no run loaded
    RUNNING = "running"
    PAUSED = "paused"  # loaded, simulated time standing still
    STORING = "storing"  # ended; its record is being stored
    HALTED = "halted"  # the emergency stop is engaged: nothing starts until it is released


@dataclass(frozen=True)
class RunRequest:
    """One run of the loop: what to simulate, and what its record is stored as."""

    kind: RecordingKind
    session_name: str  # the session it belongs to (stored there only)
    scenario: Scenario
    speed: float = 1.0
    hand: HandSource | None = None  # demonstrations: the therapist's hand
    controller: AssistController | None = None  # assisted runs: the T-N impedance
    gains: AssistGains | None = None  # assisted runs: the gains it uses
    model: TrajectoryModel | None = None  # assisted runs: the model it follows
    time_limit: float | None = None  # the run's own limit [s] (default: the scenario's)
    start_on_move: bool = False  # the clock waits until the hand has ``moved`` (a drag)


# --- commands (in) ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Start:
    """Reset the world for ``request`` and run it as run number ``run_id``, its samples into
    the shared ring named ``ring`` (made by the console for this run)."""

    run_id: int
    request: RunRequest
    ring: str


@dataclass(frozen=True)
class SetPaused:
    paused: bool


@dataclass(frozen=True)
class SetSpeed:
    speed: float


@dataclass(frozen=True)
class Finish:
    """End the run now; its record is sent back."""


@dataclass(frozen=True)
class Cancel:
    """Drop the run (a halted run is sent back all the same)."""


@dataclass(frozen=True)
class HandAt:
    """A drag position of the therapist's hand [m], stamped with the loop's time on arrival."""

    x: float
    y: float


@dataclass(frozen=True)
class HandReleased:
    """The mouse button is up (the drag's end)."""


@dataclass(frozen=True)
class HandLetGo:
    """The dragging tab vanished: the hand lets go (no force on the slave) until the next drag."""


@dataclass(frozen=True)
class SetDevice:
    """Drive the device ``spec`` names (``app.device.make_device``) from now on: the world is
    built over it at once (connected, configured for ``scenario``, activated) and the answer is
    a :class:`DeviceReady`. Refused while a run is loaded."""

    spec: str
    scenario: Scenario


@dataclass(frozen=True)
class Shutdown:
    """Stop the process (a run still loaded is dropped; a halted one is sent back)."""


Command = (
    Start
    | SetPaused
    | SetSpeed
    | Finish
    | Cancel
    | HandAt
    | HandReleased
    | HandLetGo
    | SetDevice
    | Shutdown
)


# --- what comes out --------------------------------------------------------------------------
@dataclass(frozen=True)
class DeviceStatus:
    """The device as the loop last saw it (in every snapshot: a few bytes)."""

    lifecycle: Lifecycle
    reason: str | None  # why it is in fault (latched until a person clears it), or None
    round_trip: float | None  # mean time from a command sent to the first state that shows it
    # applied (its ``command_seq``), over the run so far [s]; None: no link (in-process) or none yet
    states: int  # states received in this run over the link (0: in-process)

    @classmethod
    def of(cls, device) -> DeviceStatus:
        """The status of ``device`` (an :class:`app.device.types.Device`)."""
        stats = getattr(device, "stats", None)  # a link's (app.device.udp.LinkStats)
        n = getattr(stats, "rtt_n", 0)
        return cls(
            lifecycle=Lifecycle(device.lifecycle),
            reason=device.fault_reason,
            round_trip=stats.rtt_sum / n if n else None,
            states=getattr(stats, "states", 0),
        )


@dataclass(frozen=True)
class DeviceReady:
    """The answer to :class:`SetDevice`: connected (``error`` None, the device's ``capabilities``
    and ``status``), or not (``error`` says why; the device in use before stays in use)."""

    spec: str
    capabilities: Capabilities | None
    status: DeviceStatus | None
    error: str | None = None


@dataclass(frozen=True)
class Snapshot:
    """The loop at one instant of a run (sent at the frame rate, and at every change of state)."""

    run_id: int
    state: LoopState
    pose: Pose
    k: int  # samples recorded so far
    t: float  # simulated time [s]
    time_limit: float  # the run's limit [s]
    placed_at: float | None  # when the token was placed in B [s]
    halted_at: float | None  # when the E-stop halted the run [s]
    token_state: TokenState
    master_velocity: tuple[float, float]  # [m/s]
    slave_velocity: tuple[float, float]  # [m/s]
    waiting: bool  # a dragged trial whose clock waits for the hand's first move
    let_go: bool  # the dragged hand holds no force (its tab vanished)
    speed: float
    worst_lateness: float  # the run's largest lateness so far [s]
    device: DeviceStatus | None = None  # the device's lifecycle, fault and link latency


@dataclass(frozen=True)
class Ended:
    """A run is over: its record (None when cancelled and not halted) and its deadline figures."""

    run_id: int
    record: SimRun | None
    timing: LoopTiming


@dataclass(frozen=True)
class Fault:
    """The simulation raised: both robots were braked and the run was dropped."""

    run_id: int
    message: str
    timing: LoopTiming


@dataclass(frozen=True)
class Refused:
    """A command the loop would not carry out (e.g. a start while the E-stop is engaged)."""

    run_id: int
    message: str
