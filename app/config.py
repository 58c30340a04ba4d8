"""Scenario configuration: the one schema for every tunable of the method.

All quantities are SI (m, s, kg, N, rad) unless a description says otherwise. Positions are in the
task frame: the play-field table is centred at the origin, X1 to the right, X2 away from the child.
The master handle and the slave end-effector share this frame, as in (30) ``x_des,s = x_m``.
"""

from __future__ import annotations

import math
import re
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Literal, get_args

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from app.config_assist import (  # noqa: F401 - re-exported: import them from app.config
    AdaptConfig,
    AssistanceConfig,
    EffortConfig,
    NormalStiffness,
    SpasticityConfig,
    TargetLaw,
)

MAX_FORCE_LIMIT = 100.0  # the master's force limit may be set up to this [N]
PSEUDONYM = re.compile(r"[A-Za-z0-9][A-Za-z0-9 _.-]{0,39}")
Vec2 = tuple[float, float]  # finite: every model sets allow_inf_nan=False


def Pair(**bounds: float):  # noqa: N802 - used as a type
    """Two floats, each within ``bounds`` (gt, ge, lt, le): errors name the entry and the bound."""
    item = Annotated[float, Field(allow_inf_nan=False, **bounds)]
    return tuple[item, item]


def bounds(model: type[BaseModel], name: str) -> tuple[float | None, float | None]:
    """The (lower, upper) bounds a config model's field accepts (None where it has none), for
    sliders and messages that must not restate them."""
    field = model.model_fields[name]
    metadata = list(field.metadata)
    args = get_args(field.annotation)
    if not metadata and args:  # a Pair: the bounds of its entries
        for info in get_args(args[0])[1:]:
            metadata += getattr(info, "metadata", [])
    lo = hi = None
    for item in metadata:
        lo = getattr(item, "ge", getattr(item, "gt", lo))
        hi = getattr(item, "le", getattr(item, "lt", hi))
    return lo, hi


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class BoxConfig(_Model):
    """A square box (tray) on the table."""

    center: Vec2 = Field(description="centre of the box in the task frame [m]")
    half_size: float = Field(gt=0.005, le=0.1, description="half the side of the square box [m]")

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        """True if (x, y) lies inside the box shrunk by ``margin`` on every side."""
        h = self.half_size - margin
        return abs(x - self.center[0]) <= h and abs(y - self.center[1]) <= h


class FieldConfig(_Model):
    """The 2-D play field: a table with boxes A (pick) and B (place) and a metal token."""

    table_size: Pair(ge=0.05, le=2.0) = Field(
        default=(0.30, 0.30), description="table width (X1) and depth (X2), centred at 0 [m]"
    )
    box_a: BoxConfig = Field(default=BoxConfig(center=(-0.10, -0.07), half_size=0.02))
    box_b: BoxConfig = Field(default=BoxConfig(center=(0.10, -0.07), half_size=0.02))
    token_radius: float = Field(default=0.008, gt=0.001, le=0.05, description="token radius [m]")
    token_mass: float = Field(default=0.01, gt=0.0, le=1.0, description="token mass [kg]")
    token_friction: float = Field(
        default=0.0,
        ge=0.0,
        le=1e4,
        description="viscous drag on a loose token, beyond the floor's Coulomb friction (none on "
        "a dry floor; 20 before the floor had friction) [N s/m]",
    )
    token_floor_friction: float = Field(
        default=0.4,
        ge=0.0,
        le=2.0,
        description="kinetic Coulomb friction coefficient of the steel token on the box's floor "
        "(and against its walls), mu: a sliding token decelerates by mu g [-]",
    )
    token_restitution: float = Field(
        default=0.3,
        ge=0.0,
        le=1.0,
        description="coefficient of restitution of the token against the box walls: the share "
        "of its normal speed it keeps when it hits one [-]",
    )

    @model_validator(mode="after")
    def _boxes_fit(self) -> FieldConfig:
        w, d = self.table_size
        for name in ("box_a", "box_b"):
            box: BoxConfig = getattr(self, name)
            cx, cy = box.center
            if abs(cx) + box.half_size > w / 2 or abs(cy) + box.half_size > d / 2:
                raise ValueError(
                    f"{name}: the box (centre {box.center}, half size {box.half_size} m) lies "
                    f"off the table (|x| <= {w / 2}, |y| <= {d / 2} m)"
                )
            if self.token_radius >= box.half_size:
                raise ValueError(
                    f"token_radius {self.token_radius} m must be smaller than {name}.half_size"
                )
        a, b = self.box_a, self.box_b
        gap = max(abs(a.center[0] - b.center[0]), abs(a.center[1] - b.center[1]))
        if gap < a.half_size + b.half_size:
            raise ValueError("box_a and box_b overlap: move them apart")
        return self


class MasterConfig(_Model):
    """Master robot: a planar 2-link arm (Quanser-Rehab-like) whose handle the child holds, (1)."""

    base: Vec2 = Field(default=(0.0, -0.42), description="shoulder joint in the task frame [m]")
    link_lengths: Pair(ge=0.05, le=1.5) = Field(
        default=(0.32, 0.30), description="link lengths l1, l2 [m]"
    )
    link_masses: Pair(gt=0.0, le=50.0) = Field(
        default=(1.0, 0.6), description="link masses m1, m2 [kg]"
    )
    joint_friction: Pair(ge=0.0, le=50.0) = Field(
        default=(0.25, 0.25), description="viscous joint friction b1, b2 [N m s/rad]"
    )
    elbow: Literal["left", "right"] = Field(
        default="right", description="elbow side of the initial inverse-kinematics solution"
    )


class SlaveConfig(_Model):
    """Slave robot: a Phantom-Premium-like arm over the field; end-effector dynamics (2)."""

    mass: float = Field(default=0.25, gt=0.0, le=20.0, description="end-effector mass [kg]")
    friction: float = Field(
        default=2.0, ge=0.0, le=500.0, description="viscous friction of the end-effector [N s/m]"
    )
    base: tuple[float, float, float] = Field(
        default=(0.0, 0.30, 0.05), description="base (yaw axis) position for the 3-D view [m]"
    )
    link_lengths: Pair(ge=0.05, le=1.5) = Field(
        default=(0.28, 0.30), description="upper-arm and forearm lengths for the 3-D view [m]"
    )
    coil_height: float = Field(
        default=0.02, ge=0.0, le=0.2, description="height of the coil above the table [m]"
    )


class Side(StrEnum):
    """A side of the play table as the child sits at it (X1 to the right)."""

    LEFT = "left"
    RIGHT = "right"

    @property
    def other(self) -> Side:
        return Side.RIGHT if self is Side.LEFT else Side.LEFT


class ChildConfig(_Model):
    """The simulated child: a two-spring array on the master handle (Fig. 6c), plus tremor; and,
    beyond the paper, a voluntary effort and spasticity (both off by default).

    Sides: spring i pulls towards ``anchors[i]``; the anchor with the smaller X1 is the left
    one (with the default anchors spring 1, K1, pulls to the left and spring 2, K2, to the
    right). The *stiff side* is the side whose spring pulls harder (the paper's child: the
    right, 22 against 20 N/m); :meth:`with_pulls` sets K1 and K2 from the pulls towards the left
    and the right, so a scenario's ``stiffness`` and the console's profile say the same.
    """

    pseudonym: str = Field(
        default="child-1",
        description="a code for the child (e.g. otter-07), never a real name: 1-40 "
        "letters, digits, spaces, '_', '.' or '-' (no e-mail addresses, no markup); the "
        "console gives a new child a generated code (app.pseudonyms)",
    )
    stiffness: Pair(ge=0.0, le=2000.0) = Field(
        default=(20.0, 22.0),
        description="spring stiffnesses K1, K2 (spring i pulls towards anchors[i]; the stiff "
        "side is the side of the larger) [N/m]",
    )
    anchors: tuple[Vec2, Vec2] = Field(
        default=((-0.21, 0.07), (0.24, 0.03)), description="fixed spring anchors [m]"
    )
    rest_lengths: Pair(ge=0.0, le=2.0) = Field(
        default=(0.12, 0.14), description="spring rest lengths [m]"
    )
    tremor_hz: float = Field(default=0.0, ge=0.0, le=20.0, description="tremor frequency [Hz]")
    tremor_amplitude: float = Field(
        default=0.0, ge=0.0, le=10.0, description="tremor force amplitude [N]"
    )
    tremor_direction: float = Field(
        default=0.0, ge=-math.pi, le=math.pi, description="tremor force direction [rad]"
    )
    effort: EffortConfig = Field(default_factory=EffortConfig)
    spasticity: SpasticityConfig = Field(default_factory=SpasticityConfig)

    @property
    def active(self) -> bool:
        """The child moves on its own or resists motion (not the paper's passive child)."""
        return self.effort.strength > 0 or self.spasticity.damping > 0

    @property
    def anchor_sides(self) -> tuple[Side, Side]:
        """The side each spring's anchor lies on (the one with the smaller X1 is the left)."""
        left_first = self.anchors[0][0] <= self.anchors[1][0]
        return (Side.LEFT, Side.RIGHT) if left_first else (Side.RIGHT, Side.LEFT)

    def pull(self, side: Side) -> float:
        """The stiffness of the spring that pulls towards ``side`` [N/m]."""
        return self.stiffness[self.anchor_sides.index(Side(side))]

    @property
    def stiff_side(self) -> Side | None:
        """The side whose spring pulls harder; None when both pull alike."""
        left, right = self.pull(Side.LEFT), self.pull(Side.RIGHT)
        return None if left == right else (Side.LEFT if left > right else Side.RIGHT)

    def with_pulls(self, left: float, right: float) -> ChildConfig:
        """This child with the pulls ``left`` and ``right`` [N/m] (K1 and K2 placed by their
        anchors' sides), validated."""
        pulls = {Side.LEFT: left, Side.RIGHT: right}
        k = tuple(pulls[side] for side in self.anchor_sides)
        return ChildConfig.model_validate({**self.model_dump(), "stiffness": k})

    def same_child(self, other: ChildConfig) -> bool:
        """The same profile, whatever effort the session has already asked of the child."""
        return self.model_dump(exclude={"effort": {"prior_effort"}}) == other.model_dump(
            exclude={"effort": {"prior_effort"}}
        )

    @field_validator("pseudonym")
    @classmethod
    def _pseudonym(cls, v: str) -> str:
        if not PSEUDONYM.fullmatch(v):
            raise ValueError(
                f"{v!r} is not allowed: a pseudonym is a code such as child-07 or lion, 1-40 "
                "letters, digits, spaces, '_', '.' or '-', starting with a letter or digit; "
                "never the child's real name"
            )
        return v

    @model_validator(mode="after")
    def _springs(self) -> ChildConfig:
        if sum(self.stiffness) <= 0 and self.effort.strength <= 0:
            raise ValueError("stiffness: at least one spring must have K > 0")
        return self


class TherapistConfig(_Model):
    """The therapist's hand coupled to the slave by a virtual spring-damper; its force is F_th."""

    coupling_stiffness: float = Field(default=400.0, gt=0.0, le=1e4, description="[N/m]")
    coupling_damping: float = Field(default=12.0, ge=0.0, le=1e3, description="[N s/m]")
    force_limit: float = Field(
        default=20.0, gt=0.0, le=200.0, description="largest force a hand applies [N]"
    )
    drag_correction_time: float = Field(
        default=0.5,
        gt=0.01,
        le=10.0,
        description="time constant with which a hand dragged in the console pushes harder "
        "until the slave is where the handle is (the child's pull held back) [s]",
    )
    drag_speed_limit: float = Field(
        default=2.8,
        gt=0.0,
        le=20.0,
        description="fastest a hand dragged in the console moves: a human hand's fastest reach in "
        "the task, a minimum-jerk reach (peak speed 1.875 D/T, Flash and Hogan 1985) across the "
        "default table's diagonal (D = 0.42 m) in the fastest arm movement time of healthy "
        "adults (T = 0.28 s, DeGoede et al. 2001, J Gerontol A 56:M584) [m/s]",
    )


class ScriptConfig(_Model):
    """The scripted therapist of the demonstrations (Fig. 9 behaviour, seeded variability)."""

    duration: float = Field(default=6.0, gt=0.5, le=60.0, description="nominal A-to-B time [s]")
    duration_sd: float = Field(default=0.4, ge=0.0, le=10.0, description="trial spread [s]")
    via_offset: float = Field(
        default=0.03,
        ge=-0.2,
        le=0.2,
        description="sideways bend of the path at mid-way, towards the child's pull [m]",
    )
    via_offset_sd: float = Field(default=0.006, ge=0.0, le=0.1, description="trial spread [m]")
    end_sd: float = Field(default=0.002, ge=0.0, le=0.02, description="spread of the aim at B [m]")
    correction_time: float = Field(
        default=0.25,
        gt=0.01,
        le=10.0,
        description="time constant with which the therapist corrects the slave's lag [s]",
    )


class PIDGains(_Model):
    """Cartesian PID gains of a position loop (the same in X1 and X2)."""

    kp: float = Field(gt=0.0, le=1e5, description="proportional gain [N/m]")
    ki: float = Field(ge=0.0, le=1e6, description="integral gain [N/(m s)]")
    kd: float = Field(ge=0.0, le=1e4, description="derivative gain [N s/m]")


class ImpedanceGains(_Model):
    """One direction's virtual mass-damper-spring of (23)/(24)."""

    m: float = Field(gt=0.0, le=1e4, description="virtual mass [kg]")
    c: float = Field(gt=0.0, le=1e5, description="virtual damping [N s/m]")
    k: float = Field(gt=0.0, le=1e5, description="virtual stiffness [N/m]")

    @property
    def damping_ratio(self) -> float:
        """xi = c / (2 sqrt(m k)), (31)."""
        return self.c / (2.0 * math.sqrt(self.m * self.k))

    @property
    def natural_frequency(self) -> float:
        """omega_n = sqrt(k / m) [rad/s], (32)."""
        return math.sqrt(self.k / self.m)


class AssistGains(_Model):
    """The T-N impedance of the assistance phase, (23)-(24)."""

    tangential: ImpedanceGains
    normal: ImpedanceGains
    preset: str | None = Field(default=None, description="Table 1 preset name, if any")


class ControlConfig(_Model):
    """Low-level loops and limits."""

    rate_hz: float = Field(
        default=1000.0,
        ge=250.0,
        le=10000.0,
        description="control rate [Hz]; the default loops are tuned for 1 kHz and lose "
        "stability below 250 Hz",
    )
    master_pid: PIDGains = Field(default=PIDGains(kp=3000.0, ki=20000.0, kd=80.0))
    slave_pid: PIDGains = Field(default=PIDGains(kp=1500.0, ki=5000.0, kd=30.0))
    force_reflection: float = Field(
        default=1.0, ge=0.0, le=5.0, description="DFR scale from F_th to the master (Fig. 2) [-]"
    )
    slave_force_limit: float = Field(
        default=25.0, gt=0.0, le=500.0, description="saturation of the slave's command [N]"
    )
    heading_speed: float = Field(
        default=0.005,
        gt=0.0,
        le=1.0,
        description="below this GMR-mean speed the T-N heading is held [m/s]",
    )

    @model_validator(mode="before")
    @classmethod
    def _moved(cls, data):
        if isinstance(data, dict) and "master_force_limit" in data:
            raise ValueError(
                "master_force_limit: moved to safety.master_force_limit (schema version 2)"
            )
        return data

    @property
    def dt(self) -> float:
        """Sampling period [s]."""
        return 1.0 / self.rate_hz


class SafetyConfig(_Model):
    """Limits on what the master robot is commanded to do, whatever the gains and the child.

    Not part of the paper's method: a safety layer between the controllers and the actuators
    (see :mod:`app.sim.safety`).
    """

    master_force_limit: float = Field(
        default=25.0,
        gt=0.0,
        le=MAX_FORCE_LIMIT,
        description="largest force the master is commanded [N]",
    )
    master_speed_limit: float = Field(
        default=0.25,
        gt=0.0,
        le=2.0,
        description="the master is never commanded faster than this; above it, its command "
        "only brakes [m/s]",
    )
    brake_damping: float = Field(
        default=60.0, ge=0.0, le=1e3, description="braking per m/s over the speed limit [N s/m]"
    )
    workspace_margin: float = Field(
        default=0.03,
        ge=0.0,
        le=0.5,
        description="the master's workspace is the table grown by this on every side [m]",
    )
    wall_stiffness: float = Field(
        default=1500.0, gt=0.0, le=1e5, description="virtual wall at the workspace border [N/m]"
    )
    wall_damping: float = Field(
        default=30.0, ge=0.0, le=1e3, description="damping of the wall, outward motion [N s/m]"
    )


class DeviceConfig(_Model):
    """The link to the robots (app/device, docs/devices.md): the host's watchdog and the
    emulator's. Not part of a scenario: it belongs to the machine, not to the child."""

    host_watchdog: float = Field(
        default=0.010,
        ge=0.002,
        le=1.0,
        description="no state from the device for this long: the E-stop is set and the run "
        "ends as a device fault [s]",
    )
    device_watchdog_periods: int = Field(
        default=2,
        ge=1,
        le=100,
        description="the device sets its forces to zero when no command came for this many "
        "control periods [-]",
    )
    reply_timeout: float = Field(
        default=1.0,
        gt=0.0,
        le=30.0,
        description="how long the host waits for the device to answer a lifecycle request [s]",
    )


class LearnConfig(_Model):
    """GMM/GMR learning of the demonstrations, (5)-(16)."""

    n_components: int = Field(default=6, ge=1, le=30, description="number of Gaussians K")
    fit_rate_hz: float = Field(
        default=100.0, ge=10.0, le=10000.0, description="rate of the common time base [Hz]"
    )
    reg_position: float = Field(
        default=1e-3,
        ge=1e-5,  # (10 um)^2 keeps every covariance well-conditioned for GMR
        le=0.1,
        description="regularisation: its square is added to each position variance [m]",
    )
    reg_time: float = Field(
        default=1e-2,
        ge=1e-4,
        le=10.0,
        description="regularisation: its square is added to the time variance [s]",
    )
    max_iter: int = Field(default=300, ge=1, le=10000, description="EM iterations at most")
    tol: float = Field(
        default=1e-4,
        gt=0.0,
        le=1.0,
        description="EM stops when the mean log-likelihood per sample changes less than this",
    )
    covariance_rule: Literal["exact", "paper_w2"] = Field(
        default="exact", description="GMR covariance: exact mixture, or the paper's sum w_i^2 S_i"
    )


class TrialConfig(_Model):
    """When trials and runs end."""

    time_limit: float = Field(
        default=12.0, gt=0.5, le=600.0, description="a trial or run ends at this time [s]"
    )
    drag_time_limit: float = Field(
        default=30.0,
        gt=0.5,
        le=600.0,
        description="a demonstration dragged in the console ends this long after the handle "
        "first moves [s]",
    )
    rest_speed: float = Field(
        default=0.01,
        gt=0.0,
        le=1.0,
        description="a dragged demonstration's hand and slave are at rest below this speed [m/s]",
    )
    rest_window: float = Field(
        default=2.0,
        ge=0.05,
        le=10.0,
        description="a dragged demonstration whose token is placed ends once the hand and the "
        "slave have rested over B's drop zone this long, in simulated time; longer than the "
        "longest gap between drag messages of a slow browser (1.8 s seen with software WebGL); "
        "once the mouse button is released no message can come, and the rest counts at once [s]",
    )
    hold_time: float = Field(
        default=0.5,
        ge=0.0,
        le=10.0,
        description="after the token is placed (and the target stopped), keep recording [s]",
    )
    min_length: float = Field(
        default=0.2,
        ge=0.0,
        le=5.0,
        description="a shorter demonstration is a slip of the mouse and is not stored [s]",
    )
    placement_speed: float = Field(
        default=0.25,
        gt=0.0,
        le=5.0,
        description="a token the coil dropped while the slave moved slower than this was placed "
        "under control; faster, it was flung (the coil's rule still counts it as success) [m/s]",
    )


class Scenario(_Model):
    """Everything that defines a simulated session."""

    field: FieldConfig = Field(default_factory=FieldConfig)
    master: MasterConfig = Field(default_factory=MasterConfig)
    slave: SlaveConfig = Field(default_factory=SlaveConfig)
    child: ChildConfig = Field(default_factory=ChildConfig)
    therapist: TherapistConfig = Field(default_factory=TherapistConfig)
    script: ScriptConfig = Field(default_factory=ScriptConfig)
    control: ControlConfig = Field(default_factory=ControlConfig)
    safety: SafetyConfig = Field(default_factory=SafetyConfig)
    learn: LearnConfig = Field(default_factory=LearnConfig)
    trial: TrialConfig = Field(default_factory=TrialConfig)
    assistance: AssistanceConfig = Field(default_factory=AssistanceConfig)
    n_demonstrations: int = Field(default=5, ge=1, le=50, description="M, the number of trials")

    @model_validator(mode="after")
    def _reachable(self) -> Scenario:
        l1, l2 = self.master.link_lengths
        bx, by = self.master.base
        w, d = self.field.table_size
        reach_max, reach_min = l1 + l2, abs(l1 - l2)
        for name in ("box_a", "box_b"):
            box: BoxConfig = getattr(self.field, name)
            r = math.hypot(box.center[0] - bx, box.center[1] - by)
            if not reach_min < r < reach_max:
                raise ValueError(
                    f"field.{name} is out of the master's reach: its centre is {r:.3f} m from "
                    f"master.base, the handle reaches {reach_min:.3f}..{reach_max:.3f} m"
                )
        return self


def format_validation_error(error: Exception) -> str:
    """One line per problem, ``field.path: message (got value)``, for users, not tracebacks."""
    from pydantic import ValidationError

    if not isinstance(error, ValidationError):
        return str(error)
    lines = []
    for item in error.errors():
        loc = ".".join(str(p) for p in item["loc"])
        msg = item["msg"].removeprefix("Value error, ")
        got = item.get("input")
        if isinstance(got, dict | list | BaseModel):
            shown = ""
        else:
            text = repr(got)  # an input may be megabytes long: show its start
            shown = f" (got {text if len(text) <= 60 else text[:57] + '...'})"
        lines.append(f"{loc}: {msg}{shown}" if loc else msg)
    return "\n".join(lines)


class ScenarioFileError(ValueError):
    """A scenario file that cannot be read or is not a valid scenario."""


def load_scenario(path: str | Path) -> Scenario:
    """The scenario in the JSON file ``path`` (as ``python -m app scenario`` prints one); raises
    :class:`ScenarioFileError` saying what is wrong, field by field."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as e:
        raise ScenarioFileError(f"{path}: cannot be read ({e.strerror})") from None
    except UnicodeDecodeError:
        raise ScenarioFileError(f"{path}: not a UTF-8 text file (a scenario is JSON)") from None
    try:
        return Scenario.model_validate_json(text)
    except ValidationError as e:
        raise ScenarioFileError(f"{path}: invalid scenario\n{format_validation_error(e)}") from None


class LoginConfig(_Model):
    """Remote sessions (``serve --remote``): how logins are checked and how long they last."""

    max_failed: int = Field(
        default=5, ge=1, le=20,
        description="wrong passwords in a row (per account, and per address) before logins from "
        "it are refused for ``lockout_s``",
    )  # fmt: skip
    lockout_s: float = Field(
        default=300.0, ge=1.0, le=86_400.0,
        description="how long an account or an address is refused after too many wrong "
        "passwords [s]",
    )  # fmt: skip
    session_s: float = Field(
        default=4 * 3600.0, ge=60.0, le=86_400.0,
        description="how long a login lasts, from the moment it was given: then the page asks "
        "for the password again and the open page is disconnected [s]",
    )  # fmt: skip
    password_min_chars: int = Field(
        default=10, ge=8, le=128, description="the shortest password an account may have"
    )
