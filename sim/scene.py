"""Scene descriptions: what the simulated world and survey look like.

A scene is a tree of frozen dataclasses, loaded from a TOML or JSON file (or
a built-in name, see ``sim/scenes/``). Unknown keys are errors, so a typo in a
scene file never goes unnoticed. Lengths in metres, angles in degrees.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
import types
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
    kind: str = "conductor"  # "conductor" or "shield" (the earth wire above the phases)
    bundle: int = 1  # sub-conductors of this phase: 1, or 2-4 (pair, triangle, square)
    bundle_spacing_m: float = 0.4  # between the sub-conductors of a bundle


@dataclass(frozen=True)
class LineSpec:
    """The power line: pylons along a straight axis, the same wires in every span."""

    start_enu_m: tuple[float, float] = (-100.0, 0.0)
    azimuth_deg: float = 90.0  # direction of the line, clockwise from north (90 = east)
    span_lengths_m: tuple[float, ...] = (200.0,)
    pylon_height_m: float = 25.0
    pylon_type: str = "lattice"  # "lattice" (steel tower) or "pole" (wooden pole)
    wires: tuple[WireSpec, ...] = (WireSpec(),)
    # per pylon, added to every attachment height there (unequal heights at a span's two
    # ends beyond what the terrain gives); empty: 0 everywhere
    attachment_offsets_m: tuple[float, ...] = ()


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
    slope_along_pct: float = 0.0  # a plane under the line's surroundings (within 300 m)
    slope_across_pct: float = 0.0
    # under the line (within corridor_width_m of its axis), each below the lowest wire by
    # at least min_clearance_m; truth.json lists them with their heights
    corridor_width_m: float = 20.0
    corridor_trees: int = 0
    corridor_bushes: int = 0
    corridor_buildings: int = 0
    corridor_fences: int = 0  # fences crossing under the line
    min_clearance_m: float = 2.0
    road_markings: bool = False  # dashed centre line and edge lines on the roads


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
    exposure_bias: float = 0.0  # relative gain error of the whole flight (-0.3: 30% dark)
    vignetting: float = 0.12  # relative darkening in the corners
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
    # where the path ends across the line (oblique or crossing flights); None: lateral_m
    lateral_end_m: float | None = None
    yaw_offset_deg: float = 0.0  # the camera's heading turned from "facing the line"
    # further passes over the same stretch, flown back and forth after the first (a U-turn
    # between): each one's (lateral change, height change) from the first pass, in m
    extra_passes_m: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class PriorSpec:
    """Noise of the pose priors written to the log."""

    gnss_sigma_h_m: float = 1.5
    gnss_sigma_v_m: float = 3.0
    rtk: bool = False
    attitude_sigma_deg: float = 1.0
    attitude_bias_deg: float = 0.0
    fix: str = ""  # "rtk_fixed", "rtk_float", "gnss"; "": from rtk
    clock_offset_s: float = 0.0  # the priors are taken this much after the exposure


@dataclass(frozen=True)
class LightSpec:
    """Sun, sky and haze. The defaults are the light the built-in scenes were tuned in."""

    sun_elevation_deg: float = 50.253950810025835
    sun_azimuth_deg: float = 141.34019174590992  # clockwise from north
    sky: str = "clear"  # "clear" or "overcast" (grey sky, no direct sun on the ground)
    haze_visibility_m: float = 4000.0  # distance at which 63% of the view is haze
    sun_glow: float = 0.0  # brightness of the sky around the sun, 0-1
    glare: float = 0.0  # veiling glare towards the sun (backlight), 0-1
    brightness: float = 1.0  # of the sunlit ground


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
    light: LightSpec = field(default_factory=LightSpec)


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
        if not data:
            raise SceneError(f"{path}: the scene file is empty")
        data.setdefault("name", path.stem)
    return scene_from_dict(data, where=str(path))


def scene_from_dict(data: dict[str, Any], where: str = "scene") -> Scene:
    scene = _build(Scene, data, where)
    check_scene(scene, where)
    return scene


def check_scene(scene: Scene, where: str = "scene") -> None:
    """Values no world can be built from: one line naming the field."""
    c, s, line = scene.camera, scene.survey, scene.line
    problems = []
    if c.width < 2 or c.height < 2 or c.focal_px <= 0:
        problems.append("camera: width and height >= 2 px and focal_px > 0")
    if not 1 <= c.jpeg_quality <= 100:
        problems.append("camera.jpeg_quality: 1-100")
    if not line.wires:
        problems.append("line.wires: at least one wire")
    if not line.span_lengths_m or min(line.span_lengths_m) <= 0:
        problems.append("line.span_lengths_m: at least one span, every one > 0 m")
    if any(w.bundle < 1 or w.bundle > 4 for w in line.wires):
        problems.append("line.wires[].bundle: 1-4")
    if any(w.sag_m <= 0 for w in line.wires):
        problems.append("line.wires[].sag_m: > 0")
    if line.attachment_offsets_m and len(line.attachment_offsets_m) != len(line.span_lengths_m) + 1:
        problems.append("line.attachment_offsets_m: one per pylon")
    if s.speed_m_s <= 0:
        problems.append("survey.speed_m_s: > 0")
    if s.photo_spacing_m <= 0 and s.photo_interval_s <= 0:
        problems.append("survey: photo_spacing_m or photo_interval_s > 0")
    if scene.light.sky not in ("clear", "overcast"):
        problems.append("light.sky: clear or overcast")
    if scene.light.haze_visibility_m <= 0:
        problems.append("light.haze_visibility_m: > 0")
    if scene.priors.fix not in ("", "rtk_fixed", "rtk_float", "gnss"):
        problems.append("priors.fix: rtk_fixed, rtk_float or gnss")
    if problems:
        raise SceneError(f"{where}: " + "; ".join(problems))


def cap_megapixels(scene: Scene, max_megapixels: float | None, *,
                   keep_wire_px: bool = False) -> Scene:
    """The scene with its photos scaled down (same field of view) to at most
    ``max_megapixels``; unchanged if they are already smaller.

    ``keep_wire_px``: the wires' diameters grow by the same factor, so that they are as
    many pixels wide as at full size (their centre lines, the truth, are unchanged): a
    small run then poses the full-size flight's detection problem. Without it a 25 mm
    wire 40 m away, 2.5 px wide in a 30 MP photo, is a faint 0.4 px line at 1 MP.
    """
    if max_megapixels is None:
        return scene
    if max_megapixels <= 0:
        raise SceneError("--max-megapixels must be > 0")
    c = scene.camera
    k = (max_megapixels * 1e6 / (c.width * c.height)) ** 0.5
    if k >= 1.0:
        return scene
    w, h = max(2, int(round(c.width * k))), max(2, int(round(c.height * k)))
    scene = dataclasses.replace(scene, camera=dataclasses.replace(
        c, width=w, height=h, focal_px=c.focal_px * w / c.width))
    if keep_wire_px:
        grow = c.width / w
        scene = dataclasses.replace(scene, line=dataclasses.replace(scene.line, wires=tuple(
            dataclasses.replace(wire, diameter_m=wire.diameter_m * grow)
            for wire in scene.line.wires)))
    return scene


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    data = dataclasses.asdict(scene)
    if not data["survey"]["extra_passes_m"]:  # one pass: the dict as before the field (the
        del data["survey"]["extra_passes_m"]  # benches key their kept flights on it)
    return data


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
    if origin is types.UnionType or origin is typing.Union:  # X | None
        if value is None:
            return None
        (hint,) = [a for a in typing.get_args(hint) if a is not type(None)]
        return _value(hint, value, where)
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
