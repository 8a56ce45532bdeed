"""Scene descriptions: what the simulated world and survey look like.

A scene is a tree of frozen dataclasses, loaded from a TOML or JSON file (or
a built-in name, see ``sim/scenes/``). Unknown keys are errors, so a typo in a
scene file never goes unnoticed. Lengths in metres, angles in degrees.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from capture.errors import WirescanError

SCENES_DIR = Path(__file__).parent / "scenes"


class SceneError(WirescanError):
    """A scene file or name that cannot be used."""


@dataclass(frozen=True)
class WireSpec:
    """One conductor, the same in every span."""

    offset_m: float = 0.0  # horizontal, perpendicular to the line; + to the left of its direction
    height_m: float = 20.0  # attachment height above the ground at the pylons
    sag_m: float = 3.0  # mid-span sag
    diameter_m: float = 0.025
    plane: int = 0  # which vertical plane of the configuration (for truth only)


@dataclass(frozen=True)
class LineSpec:
    """The power line: pylons along a straight axis, the same wires in every span."""

    start_enu_m: tuple[float, float] = (-100.0, 0.0)
    azimuth_deg: float = 90.0  # direction of the line, clockwise from north (90 = east)
    span_lengths_m: tuple[float, ...] = (200.0,)
    pylon_height_m: float = 25.0
    pylon_type: str = "lattice"  # "lattice" (steel tower) or "pole" (wooden pole)
    wires: tuple[WireSpec, ...] = (WireSpec(),)


@dataclass(frozen=True)
class TerrainSpec:
    relief_m: float = 2.0  # height of the gentle relief near the line
    relief_wavelength_m: float = 150.0
    hills_height_m: float = 60.0  # distant hills, beyond hills_distance_m
    hills_distance_m: float = 600.0
    extent_m: float = 3000.0  # side of the square terrain, centred on the line
    ground: str = "fields"  # "fields", "meadow" or "scrub"
    near_texture: bool = True  # False: the paper's hard case, texture only far away
    texture_far_m: float = 250.0  # with near_texture = False: where texture starts
    trees: int = 40
    buildings: int = 4
    roads: int = 1
    fences: int = 1
    clouds: float = 0.5  # 0 = clear sky, 1 = overcast


@dataclass(frozen=True)
class CameraSpec:
    width: int = 3000
    height: int = 2000
    focal_px: float = 2500.0
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)  # plumb_bob k1 k2 p1 p2 k3
    tilt_deg: float = 0.0  # camera pitch above the horizontal (+ looks up)
    mount_yaw_deg: float = 0.0  # camera yaw relative to the body's forward axis
    jpeg_quality: int = 92
    noise_sigma: float = 1.5  # sensor noise, grey levels
    motion_blur_px: float = 0.0
    exposure_jitter: float = 0.05  # relative gain change between photos
    model: str = "sim camera"


@dataclass(frozen=True)
class SurveySpec:
    """Where the photos are taken from.

    ``handheld``: a person at ``height_m`` above ground walking along the line;
    ``pass``: a drone flying parallel to the line; ``corridor``: a pass over
    every span. The camera faces the line (roughly orthogonal to it).
    """

    kind: str = "pass"
    height_m: float = 25.0  # above ground
    lateral_m: float = 30.0  # horizontal distance from the line axis; + to its right
    along_start_m: float = 60.0  # along the line from its first pylon
    along_end_m: float = 140.0
    photo_spacing_m: float = 8.0  # 0: use photo_interval_s
    photo_interval_s: float = 0.0
    speed_m_s: float = 4.0
    wobble_deg: float = 1.0  # attitude wobble amplitude
    away_photos: tuple[int, ...] = ()  # photos aimed away from the line (they see no wire)


@dataclass(frozen=True)
class PriorSpec:
    """Noise of the pose priors written to the log."""

    gnss_sigma_h_m: float = 1.5
    gnss_sigma_v_m: float = 3.0
    rtk: bool = False
    attitude_sigma_deg: float = 1.0
    attitude_bias_deg: float = 0.0


@dataclass(frozen=True)
class Scene:
    name: str = "custom"
    description: str = ""
    seed: int = 0
    origin: tuple[float, float, float] = (43.7201, 10.4011, 12.0)  # lat, lon, alt AMSL
    line: LineSpec = field(default_factory=LineSpec)
    terrain: TerrainSpec = field(default_factory=TerrainSpec)
    camera: CameraSpec = field(default_factory=CameraSpec)
    survey: SurveySpec = field(default_factory=SurveySpec)
    priors: PriorSpec = field(default_factory=PriorSpec)


def builtin_scenes() -> dict[str, Path]:
    return {p.stem: p for p in sorted(SCENES_DIR.glob("*.toml"))}


def load_scene(name_or_path: str | Path) -> Scene:
    """A built-in scene by name, or a scene file (.toml or .json)."""
    builtins = builtin_scenes()
    path = builtins.get(str(name_or_path)) or Path(name_or_path)
    if not path.exists():
        names = ", ".join(builtins)
        raise SceneError(f"no scene {str(name_or_path)!r}: not a file and not one of {names}")
    try:
        text = path.read_text()
        data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (OSError, ValueError) as exc:
        raise SceneError(f"{path}: cannot read scene: {exc}") from None
    if isinstance(data, dict):
        data.setdefault("name", path.stem)
    return scene_from_dict(data, where=str(path))


def scene_from_dict(data: dict[str, Any], where: str = "scene") -> Scene:
    return _build(Scene, data, where)


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    return dataclasses.asdict(scene)


def _build(cls: type, data: Any, where: str) -> Any:
    if not isinstance(data, dict):
        raise SceneError(f"{where}: expected a table, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise SceneError(f"{where}: unknown key(s) {', '.join(unknown)}; "
                         f"known: {', '.join(sorted(names))}")
    kwargs = {}
    for key, value in data.items():
        kwargs[key] = _value(hints[key], value, f"{where}.{key}")
    return cls(**kwargs)


def _value(hint: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        return _build(hint, value, where)
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise SceneError(f"{where}: expected a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_value(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise SceneError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_value(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SceneError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SceneError(f"{where}: expected a whole number, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise SceneError(f"{where}: expected true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise SceneError(f"{where}: expected text, got {value!r}")
        return value
    raise SceneError(f"{where}: unsupported type {hint}")
