"""The robot as data: instruments, channel exits, camera and joint space, read from a YAML.

A robot file (``conf/robot/*.yaml``) is the only thing a new robot needs; the layout is
documented in ``docs/robot.md``. Joints are always three per instrument, in the order
``(t, r, b)``: translation [mm], rotation [deg], bending [mm].
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml
from omegaconf import DictConfig, ListConfig, OmegaConf

from strasnet.errors import UserError
from strasnet.paths import CONF_DIR

JOINTS_PER_INSTRUMENT = ("t", "r", "b")
JOINT_UNITS = {"t": "mm", "r": "deg", "b": "mm"}
JOINT_KIND_NAMES = {"t": "translation", "r": "rotation", "b": "bending"}
MAE_SEP = "_mae_"  # results keys of mean absolute errors: <kind>_mae_<unit>


def split_metric_key(key: str) -> tuple[str, str] | None:
    """A results key ``<kind>_mae_<unit>`` -> ``(kind, unit)``; None for any other key."""
    kind, sep, unit = key.partition(MAE_SEP)
    return (kind, unit) if sep and kind and unit else None


def joint_name(instrument: str, kind: str) -> str:
    """The name of ``instrument``'s joint of ``kind``: ``<instrument>_<kind>``."""
    return f"{instrument}_{kind}"


def split_joint_name(name: str) -> tuple[str, str]:
    """(instrument, kind) of a joint name ``<instrument>_<kind>``; (name, "") without a ``_``."""
    instrument, sep, kind = name.rpartition("_")
    return (instrument, kind) if sep else (name, "")


class RobotConfigError(UserError, ValueError):
    """A robot configuration that cannot describe a robot; the message names the key."""


@dataclass(frozen=True)
class Section:
    name: str
    length: float  # mm
    diameter: float  # mm


@dataclass(frozen=True)
class Instrument:
    name: str
    sections: tuple[Section, ...]
    bending_section: int
    exit_rotation: np.ndarray  # (3, 3) exit frame -> camera frame
    exit_translation: np.ndarray  # (3,) mm, channel exit centre in camera coordinates

    @property
    def bending(self) -> Section:
        return self.sections[self.bending_section]


@dataclass(frozen=True)
class Camera:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    near: float = 2.0

    @property
    def matrix(self) -> np.ndarray:
        """The 3 x 3 intrinsic matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def resized(self, height: int, width: int) -> "Camera":
        """The same camera for an image resampled to ``height x width``.

        Pixel centres sit at integer coordinates, so a pixel edge is at -0.5 and the scaling is
        ``u' = (u + 0.5) * s - 0.5``.
        """
        sx, sy = width / self.width, height / self.height
        return Camera(
            width=width,
            height=height,
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5,
            cy=(self.cy + 0.5) * sy - 0.5,
            dist=self.dist,
            near=self.near,
        )


@dataclass(frozen=True)
class JointSpace:
    names: tuple[str, ...]
    lower: np.ndarray  # (n,)
    upper: np.ndarray  # (n,)
    noise_sigma: np.ndarray  # (n,)

    @property
    def kinds(self) -> tuple[str, ...]:
        """Kind of every joint: ``t`` (translation), ``r`` (rotation) or ``b`` (bending)."""
        return tuple(split_joint_name(n)[1] for n in self.names)

    @property
    def instruments(self) -> tuple[str, ...]:
        """Instrument name of every joint."""
        return tuple(split_joint_name(n)[0] for n in self.names)

    @property
    def units(self) -> tuple[str, ...]:
        return tuple(JOINT_UNITS[k] for k in self.kinds)

    @property
    def kind_names(self) -> tuple[str, ...]:
        """Long name of every joint's kind (``translation``, ...)."""
        return tuple(JOINT_KIND_NAMES[k] for k in self.kinds)

    def of_instrument(self, instrument: str) -> list[int]:
        """Indices of ``instrument``'s joints, in kind order."""
        return [j for j, inst in enumerate(self.instruments) if inst == instrument]

    def metric_key(self, j: int) -> str:
        """The results.json key of joint ``j``'s mean absolute error, e.g. ``t_mae_mm``."""
        return f"{self.kinds[j]}{MAE_SEP}{self.units[j]}"

    @property
    def span(self) -> np.ndarray:
        return self.upper - self.lower

    def normalise(self, k):
        """Physical joints -> [0, 1] over the configured ranges (numpy or torch, last dim n)."""
        lo, span = _like(self.lower, k), _like(self.span, k)
        return (k - lo) / span

    def denormalise(self, kn):
        """[0, 1] over the configured ranges -> physical joints (numpy or torch, last dim n)."""
        lo, span = _like(self.lower, kn), _like(self.span, kn)
        return kn * span + lo

    def scale(self, spread):
        """A spread (std, error) in normalised units -> physical units (numpy or torch, last dim n)."""
        return spread * _like(self.span, spread)


@dataclass(frozen=True)
class Robot:
    name: str
    instruments: tuple[Instrument, ...]
    camera: Camera
    joints: JointSpace
    raw: Mapping[str, Any] = field(repr=False, default_factory=dict)

    @property
    def n_joints(self) -> int:
        return len(JOINTS_PER_INSTRUMENT) * len(self.instruments)

    @property
    def instrument_names(self) -> tuple[str, ...]:
        return tuple(i.name for i in self.instruments)

    def to_dict(self) -> dict[str, Any]:
        """The configuration this robot was built from (written into a dataset's meta.yaml)."""
        return _plain(self.raw)


def _like(a: np.ndarray, ref):
    """``a`` as a tensor of ``ref``'s dtype and device when ``ref`` is a torch tensor, else ``a``."""
    # Looked up, not imported: a tensor exists only once torch is loaded, and reading or checking
    # a dataset (numpy only) need not load it.
    torch = sys.modules.get("torch")
    if torch is not None and isinstance(ref, torch.Tensor):
        return torch.as_tensor(a, dtype=ref.dtype, device=ref.device)
    return a


def _plain(obj):
    """OmegaConf / mapping -> plain dicts and lists."""
    if isinstance(obj, (DictConfig, ListConfig)):
        return OmegaConf.to_container(obj, resolve=True)
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj


def axis_angle_matrix(axis, angle_deg: float) -> np.ndarray:
    """Rotation matrix of ``angle_deg`` about ``axis`` (right-hand rule, Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64)
    norm = np.linalg.norm(a)
    if norm == 0:
        raise RobotConfigError("exit.axis must be a non-zero vector")
    a = a / norm
    th = math.radians(angle_deg)
    kx = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(th) * kx + (1 - math.cos(th)) * kx @ kx


def _get(d: Mapping, key: str, where: str):
    if key not in d:
        raise RobotConfigError(f"{where}: missing key '{key}'")
    return d[key]


def robot_from_dict(cfg: Mapping[str, Any]) -> Robot:
    """Build a :class:`Robot` from the mapping of a robot YAML; errors name the offending key."""
    cfg = _plain(cfg)
    instruments = []
    for i, inst in enumerate(_get(cfg, "instruments", "robot")):
        where = f"robot.instruments[{i}]"
        name = _get(inst, "name", where)
        sections = []
        for j, s in enumerate(_get(inst, "sections", where)):
            sw = f"{where}.sections[{j}]"
            length, diameter = float(_get(s, "length", sw)), float(_get(s, "diameter", sw))
            if length < 0 or diameter <= 0:
                raise RobotConfigError(f"{sw}: length must be >= 0 and diameter > 0")
            sections.append(Section(str(s.get("name", f"s{j}")), length, diameter))
        bend = int(inst.get("bending_section", 1))
        if not 1 <= bend < len(sections):
            raise RobotConfigError(
                f"{where}.bending_section: {bend} must index a section after the sheath"
            )
        ex = _get(inst, "exit", where)
        axis = _get(ex, "axis", where + ".exit")
        try:
            rot = axis_angle_matrix(axis, float(ex.get("angle_deg", 0.0)))
        except RobotConfigError as e:
            raise RobotConfigError(f"{where}.{e}") from e
        trans = np.asarray(_get(ex, "translation", where + ".exit"), dtype=np.float64)
        if trans.shape != (3,):
            raise RobotConfigError(f"{where}.exit.translation: expected 3 numbers")
        instruments.append(Instrument(str(name), tuple(sections), bend, rot, trans))
    if not instruments:
        raise RobotConfigError("robot.instruments: at least one instrument is needed")

    cam = _get(cfg, "camera", "robot")
    dist = tuple(float(x) for x in cam.get("dist", [0.0] * 5))
    if len(dist) not in (4, 5, 8):
        raise RobotConfigError("robot.camera.dist: expected 4, 5 or 8 OpenCV coefficients")
    camera = Camera(
        width=int(_get(cam, "width", "robot.camera")),
        height=int(_get(cam, "height", "robot.camera")),
        fx=float(_get(cam, "fx", "robot.camera")),
        fy=float(_get(cam, "fy", "robot.camera")),
        cx=float(_get(cam, "cx", "robot.camera")),
        cy=float(_get(cam, "cy", "robot.camera")),
        dist=dist,
        near=float(cam.get("near", 2.0)),
    )

    jcfg = _get(cfg, "joints", "robot")
    names = tuple(joint_name(inst.name, j) for inst in instruments for j in JOINTS_PER_INSTRUMENT)
    ranges, sigma = _get(jcfg, "ranges", "robot.joints"), jcfg.get("noise_sigma", {})
    lower, upper, sig = [], [], []
    for n in names:
        pair = _get(ranges, n, "robot.joints.ranges")
        if not isinstance(pair, (list, tuple)) or len(pair) != 2:
            raise RobotConfigError(f"robot.joints.ranges.{n}: expected [lower, upper]: {pair!r}")
        lo, hi = (float(v) for v in pair)
        if not hi > lo:
            raise RobotConfigError(f"robot.joints.ranges.{n}: upper must exceed lower")
        lower.append(lo)
        upper.append(hi)
        sig.append(float(sigma.get(n, 0.0)))
    joints = JointSpace(names, np.array(lower), np.array(upper), np.array(sig))
    return Robot(str(cfg.get("name", "robot")), tuple(instruments), camera, joints, raw=cfg)


def load_robot(path: str | Path) -> Robot:
    """Read a robot YAML file."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise RobotConfigError(f"{path}: cannot read robot config ({e})") from e
    try:
        return robot_from_dict(data)
    except RobotConfigError as e:
        raise RobotConfigError(f"{path}: {e}") from e


def default_robot_path() -> Path:
    """``conf/robot/stras.yaml`` of the package's configuration folder."""
    return CONF_DIR / "robot" / "stras.yaml"


def default_robot() -> Robot:
    return load_robot(default_robot_path())
