"""``meta.yaml``: building it from a robot, and reading it back with every problem listed."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

from strasnet.data.format.schema import FORMAT_VERSION, META_FILE, META_KEYS, Problem
from strasnet.robot.config import Robot, RobotConfigError, robot_from_dict


def make_meta(
    name: str,
    robot: Robot | Mapping[str, Any],
    image_size: Sequence[int] | None = None,
    source: Any = "",
    **extra: Any,
) -> dict[str, Any]:
    """A complete ``meta.yaml`` mapping; joints order and units are derived from the robot."""
    rob = robot if isinstance(robot, Robot) else robot_from_dict(robot)
    meta: dict[str, Any] = {"name": str(name), "source": source}
    if image_size is not None:
        meta["image_size"] = [int(image_size[0]), int(image_size[1])]
    meta["robot"] = rob.to_dict()
    meta["joints"] = {"order": list(rob.joints.names), "units": list(rob.joints.units)}
    meta["format_version"] = FORMAT_VERSION
    meta.update(extra)
    return meta


def load_meta(root: Path, problems: list[Problem]) -> tuple[dict | None, Robot | None]:
    """Read and check ``meta.yaml``; appends a :class:`Problem` for everything wrong."""
    path = root / META_FILE
    if not path.is_file():
        problems.append(Problem(META_FILE, "missing (every dataset needs a meta.yaml)"))
        return None, None
    try:
        meta = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        problems.append(Problem(META_FILE, f"cannot be parsed as YAML ({e})"))
        return None, None
    if not isinstance(meta, dict):
        problems.append(Problem(META_FILE, "must be a YAML mapping of keys to values"))
        return None, None
    for key in META_KEYS:
        if key not in meta:
            problems.append(Problem(META_FILE, f"missing key '{key}'"))
    if "format_version" in meta and meta["format_version"] != FORMAT_VERSION:
        problems.append(
            Problem(
                META_FILE,
                f"format_version {meta['format_version']!r} is not supported "
                f"(this strasnet reads version {FORMAT_VERSION})",
            )
        )
    if "image_size" in meta and parse_image_size(meta["image_size"]) is None:
        problems.append(
            Problem(META_FILE, f"image_size {meta['image_size']!r} must be [height, width] > 0")
        )
    robot = None
    if "robot" in meta:
        if not isinstance(meta["robot"], dict):
            problems.append(Problem(META_FILE, "robot must be a mapping (a conf/robot/*.yaml)"))
        else:
            try:
                robot = robot_from_dict(meta["robot"])
            except (RobotConfigError, TypeError, ValueError, KeyError, AttributeError) as e:
                problems.append(Problem(META_FILE, f"invalid robot config: {e}"))
    joints = meta.get("joints")
    if "joints" in meta:
        if not isinstance(joints, dict) or "order" not in joints or "units" not in joints:
            problems.append(Problem(META_FILE, "joints must be a mapping with 'order' and 'units'"))
        elif robot is not None:
            if list(joints["order"] or []) != list(robot.joints.names):
                problems.append(
                    Problem(
                        META_FILE,
                        f"joints.order {joints['order']} differs from the robot's joints "
                        f"{list(robot.joints.names)}",
                    )
                )
            if list(joints["units"] or []) != list(robot.joints.units):
                problems.append(
                    Problem(
                        META_FILE,
                        f"joints.units {joints['units']} differ from the robot's units "
                        f"{list(robot.joints.units)}",
                    )
                )
    return meta, robot


def parse_image_size(value: Any) -> tuple[int, int] | None:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        return None
    if not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value):
        return None
    return int(value[0]), int(value[1])
