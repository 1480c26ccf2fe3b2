"""Scenario files: the paper's two attack scenarios as shipped TOML, and their loader.

A scenario file names every parameter explicitly. ``load_scenario`` checks every key against the
schema below (frozen dataclasses, one per section), so a misspelt or missing key is an error that
names it, and returns a frozen :class:`Scenario`. ``list_scenarios`` lists the shipped files.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from ..io import ModelFileError, load_toml
from ..schema import check_value, parse_table

__all__ = [
    "Scenario",
    "ModelSection",
    "ControllerSection",
    "EstimatorSection",
    "NoiseSection",
    "AttackSection",
    "ReferenceSection",
    "load_scenario",
    "read_section",
    "scenario_from_mapping",
    "list_scenarios",
    "scenario_path",
    "to_mapping",
]

KINDS = ("mitm", "gps_spoofing")


@dataclass(frozen=True, slots=True)
class ModelSection:
    """The vehicle and what the receiver measures."""

    vehicle: str = "quadrotor"
    #: states always measured (MITM: the three positions)
    measure: tuple[str, ...] = ("p_x", "p_y", "p_z")
    #: MITM: this many more states, drawn from the rest by the scenario seed
    random_extra: int = 0
    #: GPS spoofing: the measurement sets compared, by label ("3", "5", "8")
    measurement_sets: dict[str, tuple[str, ...]] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class ControllerSection:
    """The feedback gain: the secure design (``"secure"``) or plain LQR (``"lqr"``)."""

    design: str = "secure"
    #: closed-loop LQR cost the secure design may spend, relative to LQR
    cost_budget: float = 2.0
    #: seed of the design's multistart
    design_seed: int = 0


@dataclass(frozen=True, slots=True)
class EstimatorSection:
    """The secure estimator and the Kalman filter around it."""

    #: attacked sensors per step the window is sized for; -1 = the most the sensors allow
    q: int = -1
    #: window length; 0 means Theorem 1's horizon for q
    horizon: int = 0
    #: decoding method (any name in secest.decoders.METHODS; "default" = the fastest exact one)
    method: str = "default"
    #: GPS spoofing: the estimator's model, "closed-loop" (the paper's) or "open-loop" (exact,
    #: known u)
    model: str = "closed-loop"
    #: what KF+SE does with ê(k): "subtract-all" (the paper's Algorithm 1), "subtract-flagged",
    #: or "drop-flagged" (flagged sensors left out of the update); see SecureKalmanFilter
    correction: str = "subtract-all"
    #: where the default KF+SE starts: "window" (the first decoded window's fit), or
    #: "consistent" (the first window whose answer is within the attack model); see
    #: SecureKalmanFilter
    start: str = "window"
    #: attack threshold in measurement-noise standard deviations for flagging sensors
    attack_tol_sigmas: float = 6.0
    #: more decoding methods run beside ``method`` (rows "SE (m)" and "KF+SE (m)")
    compare_methods: tuple[str, ...] = ()
    #: l0's consistency threshold in measurement-noise standard deviations
    l0_tol_sigmas: float = 4.0
    #: innovation gate of the "KF (gated)" baseline, in standard deviations (PX4 EKF2's 5)
    gate: float = 5.0
    #: Kalman filter's assumed measurement std (m or rad); 0 = the true noise std
    kf_measurement_std: float = 0.0
    #: Kalman filter's assumed process noise std; 0 = the true process noise std
    kf_process_std: float = 0.0


@dataclass(frozen=True, slots=True)
class NoiseSection:
    """Gaussian process and measurement noise (standard deviations, SI units)."""

    process_std: float = 0.0
    measurement_std: float = 0.0


@dataclass(frozen=True, slots=True)
class AttackSection:
    """The attacker: a structured signal on one sensor plus Gaussian noise on randomly chosen ones.

    ``signal`` is ``"ramp"`` (``slope`` units/s, from ``start`` s) or ``"sinusoid"`` (``amplitude``,
    ``period`` s). ``noise_count`` more sensors per step, drawn anew each step from ``noise_from``,
    get Gaussian noise of std ``noise_std``.
    """

    signal: str = "ramp"
    target: str = "p_x"
    start: float = 0.0
    slope: float = 0.0
    amplitude: float = 0.0
    period: float = 1.0
    noise_std: float = 0.0
    noise_count: int = 1
    noise_from: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class ReferenceSection:
    """MITM: where the UAV starts (it lands at the origin). GPS: the path it must follow."""

    #: start position (m, NED: z negative is up)
    start: tuple[float, ...] = (0.0, 0.0, 0.0)
    #: GPS: "circle" in the horizontal plane at altitude start[2], or "hold" (start point)
    path: str = "hold"
    radius: float = 0.0
    period: float = 1.0


@dataclass(frozen=True, slots=True)
class Scenario:
    """One scenario, resolved: every parameter explicit."""

    name: str
    kind: str
    seed: int
    duration: float
    description: str = ""
    model: ModelSection = field(default_factory=ModelSection)
    controller: ControllerSection = field(default_factory=ControllerSection)
    estimator: EstimatorSection = field(default_factory=EstimatorSection)
    noise: NoiseSection = field(default_factory=NoiseSection)
    attack: AttackSection = field(default_factory=AttackSection)
    reference: ReferenceSection = field(default_factory=ReferenceSection)

    def replace(self, **changes: object) -> Scenario:
        """A copy with top-level fields changed (e.g. ``seed``, ``duration``), checked again."""
        new = dataclasses.replace(self, **changes)
        _check_values(new, "scenario")
        return new


_SECTIONS = {
    "model": ModelSection,
    "controller": ControllerSection,
    "estimator": EstimatorSection,
    "noise": NoiseSection,
    "attack": AttackSection,
    "reference": ReferenceSection,
}
_REQUIRED_TOP = ("name", "kind", "seed", "duration")


def _convert(value: object, annotation: object, where: str) -> object:
    return check_value(value, annotation, where, ModelFileError)


#: Longest scenario (s): 10^4 s is 4·10^5 steps at 40 Hz.
MAX_DURATION = 1e4
#: Largest size (m, m/s or rad) of a start, a signal or a noise std: a vehicle's scale, far
#: below where the scores' squares leave the float range.
MAX_SIZE = 1e6
#: The numeric keys checked here, with their ranges (section, key, low, high); NaN and inf are
#: outside every range. Other keys are checked by the functions they go to, or above.
_RANGES = (
    ("noise", "process_std", 0.0, MAX_SIZE),
    ("noise", "measurement_std", 0.0, MAX_SIZE),
    ("attack", "start", 0.0, MAX_DURATION),
    ("attack", "slope", -MAX_SIZE, MAX_SIZE),
    ("attack", "amplitude", -MAX_SIZE, MAX_SIZE),
    ("attack", "period", 1e-9, MAX_DURATION),
    ("attack", "noise_std", 0.0, MAX_SIZE),
    ("estimator", "attack_tol_sigmas", 1e-9, MAX_SIZE),
    ("estimator", "l0_tol_sigmas", 1e-9, MAX_SIZE),
    ("estimator", "gate", 1e-9, MAX_SIZE),
    ("estimator", "kf_measurement_std", 0.0, MAX_SIZE),
    ("estimator", "kf_process_std", 0.0, MAX_SIZE),
    ("reference", "radius", 0.0, MAX_SIZE),
    ("reference", "period", 1e-9, MAX_DURATION),
)
#: The keys that take one of a few words: (section, key, the words).
_CHOICES = (
    ("controller", "design", ("secure", "lqr")),
    ("attack", "signal", ("ramp", "sinusoid")),
    ("estimator", "model", ("closed-loop", "open-loop")),
    ("estimator", "correction", ("subtract-all", "subtract-flagged", "drop-flagged")),
    ("estimator", "start", ("window", "consistent")),
    ("reference", "path", ("hold", "circle")),
)


def _g(x: float) -> str:
    """A bound as the files write it: 1e6, not 1e+06."""
    return f"{x:g}".replace("e+0", "e").replace("e+", "e")


def _one_of(words: tuple[str, ...]) -> str:
    """``'a', 'b' or 'c'``."""
    quoted = [repr(w) for w in words]
    return ", ".join(quoted[:-1]) + " or " + quoted[-1]


def read_section(cls: type, data: object, where: str) -> object:
    """One table of a scenario file (``[attack]``, ``[noise]``, …) as its dataclass ``cls``,
    checked against the dataclass's fields; errors are ``ModelFileError`` naming ``where``."""
    return cls(**parse_table(cls, data, where, ModelFileError))


def scenario_from_mapping(data: dict, source: str = "scenario") -> Scenario:
    """Build and check a :class:`Scenario` from a parsed TOML mapping."""
    allowed = set(_REQUIRED_TOP) | {"description"} | set(_SECTIONS)
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ModelFileError(
            f"{source}: unknown key(s) {unknown}; expected some of {sorted(allowed)}"
        )
    for key in _REQUIRED_TOP:
        if key not in data:
            raise ModelFileError(f"{source}: missing key {key!r}")
    kind = _convert(data["kind"], str, f"{source}: kind")
    if kind not in KINDS:
        raise ModelFileError(f"{source}: kind must be one of {list(KINDS)}; got {kind!r}")
    duration = _convert(data["duration"], float, f"{source}: duration")
    if not duration > 0:
        raise ModelFileError(f"{source}: duration must be > 0 seconds; got {duration}")
    if not duration <= MAX_DURATION:  # also inf
        raise ModelFileError(
            f"{source}: duration must be at most {_g(MAX_DURATION)} seconds; got {duration}"
        )
    sections = {
        name: read_section(cls, data.get(name, {}), f"{source}: [{name}]")
        for name, cls in _SECTIONS.items()
    }
    scen = Scenario(
        name=_convert(data["name"], str, f"{source}: name"),
        kind=kind,
        seed=_convert(data["seed"], int, f"{source}: seed"),
        duration=duration,
        description=_convert(data.get("description", ""), str, f"{source}: description"),
        **sections,
    )
    _check_values(scen, source)
    return scen


def _check_values(s: Scenario, source: str) -> None:
    if s.seed < 0:  # SeedSequence needs a non-negative entropy
        raise ModelFileError(f"{source}: seed must be >= 0; got {s.seed}")
    if s.model.vehicle != "quadrotor":
        raise ModelFileError(
            f"{source}: [model].vehicle must be 'quadrotor' (the one model shipped); "
            f"got {s.model.vehicle!r}"
        )
    if s.model.random_extra < 0:
        raise ModelFileError(
            f"{source}: [model].random_extra must be >= 0; got {s.model.random_extra}"
        )
    if not all(abs(v) <= MAX_SIZE for v in s.reference.start):
        raise ModelFileError(
            f"{source}: [reference].start must be within {_g(MAX_SIZE)} m of the origin; "
            f"got {list(s.reference.start)}"
        )
    for section, key, low, high in _RANGES:
        value = getattr(getattr(s, section), key)
        if not low <= value <= high:  # also NaN and inf
            raise ModelFileError(
                f"{source}: [{section}].{key} must be in [{_g(low)}, {_g(high)}]; got {value!r}"
            )
    if abs(s.attack.slope) * s.duration > MAX_SIZE:
        raise ModelFileError(
            f"{source}: [attack].slope * duration must be within {_g(MAX_SIZE)} (the ramp's end); "
            f"got {s.attack.slope!r} * {s.duration!r}"
        )
    for section, key, allowed in _CHOICES:
        value = getattr(getattr(s, section), key)
        if value not in allowed:
            raise ModelFileError(
                f"{source}: [{section}].{key} must be {_one_of(allowed)}; got {value!r}"
            )
    if len(s.reference.start) != 3:
        raise ModelFileError(
            f"{source}: [reference].start must have 3 entries (x, y, z); "
            f"got {len(s.reference.start)}"
        )
    if s.kind == "gps_spoofing" and not s.model.measurement_sets:
        raise ModelFileError(
            f"{source}: [model].measurement_sets is required for kind 'gps_spoofing'"
        )
    if s.estimator.q < -1:
        raise ModelFileError(
            f"{source}: [estimator].q must be >= -1 (-1: the most correctable); "
            f"got {s.estimator.q}"
        )
    if s.estimator.horizon < 0:
        raise ModelFileError(
            f"{source}: [estimator].horizon must be >= 0 (0: Theorem 1's); "
            f"got {s.estimator.horizon}"
        )


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Load a scenario file: a path, or the name of a shipped scenario (``"mitm"``)."""
    p = Path(path)
    if not p.exists() and not p.suffix and not p.parent.name:
        # a bare name: a shipped scenario, or an error naming them
        if str(path) not in list_scenarios():
            raise ModelFileError(f"{path}: no such file, and no shipped scenario of that name; "
                                 f"expected a scenario file or one of {list_scenarios()}")
        p = scenario_path(str(path))
    return scenario_from_mapping(load_toml(p), source=str(path))


def list_scenarios() -> list[str]:
    """Names of the shipped scenario files."""
    root = resources.files(__package__)
    return sorted(e.name[:-5] for e in root.iterdir() if e.name.endswith(".toml"))


def scenario_path(name: str) -> Path:
    """Path of a shipped scenario file by name."""
    if name not in list_scenarios():
        raise ModelFileError(f"no shipped scenario {name!r}; expected one of {list_scenarios()}")
    return Path(str(resources.files(__package__).joinpath(f"{name}.toml")))


def to_mapping(s: Scenario) -> dict:
    """The resolved scenario as a plain mapping (for JSON / TOML output)."""

    def plain(v):
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    return plain(s)
