"""A family of scenes: ``wirescan sim world --random SEED`` draws one.

Every quantity is drawn from a distribution listed in :data:`FAMILY` (what
``wirescan sim scenes --describe-random`` prints), from one generator seeded
with the seed, so a seed is always the same scene. The draw is an ordinary
:class:`~sim.scene.Scene` (it is written into truth.json and can be saved
and edited as a scene file); geometry that must hold for the survey to see
the line (the camera's tilt towards the wires, the photo spacing that gives
overlap) is derived from what was drawn, not drawn itself.

Lengths in metres, angles in degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .scene import (
    CameraSpec,
    LightSpec,
    LineSpec,
    PriorSpec,
    Scene,
    SurveySpec,
    TerrainSpec,
    WireSpec,
    check_scene,
)


@dataclass(frozen=True)
class Uniform:
    lo: float
    hi: float
    doc: str

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.lo, self.hi))

    def describe(self) -> str:
        return f"uniform {self.lo:g} to {self.hi:g}"


@dataclass(frozen=True)
class Integers:
    lo: int
    hi: int  # inclusive
    doc: str

    def draw(self, rng: np.random.Generator) -> int:
        return int(rng.integers(self.lo, self.hi + 1))

    def describe(self) -> str:
        return f"integer {self.lo} to {self.hi}"


@dataclass(frozen=True)
class Choice:
    options: tuple[str, ...]
    weights: tuple[float, ...]
    doc: str

    def draw(self, rng: np.random.Generator) -> str:
        p = np.asarray(self.weights, float)
        return str(self.options[int(rng.choice(len(self.options), p=p / p.sum()))])

    def describe(self) -> str:
        total = sum(self.weights)
        return ", ".join(f"{o} {100 * w / total:.0f}%" for o, w in zip(self.options,
                                                                      self.weights))


FAMILY: dict[str, Uniform | Integers | Choice] = {
    # the line
    "spans": Choice(("1", "2", "3"), (0.6, 0.25, 0.15), "spans in view (all the same wires)"),
    "span_m": Uniform(60, 450, "each span's length (m); with 2-3 spans at most 900 m in all"),
    "circuits": Integers(1, 3, "circuits side by side (two-layer: 2, near and far)"),
    "phases": Choice(("1", "2", "3"), (0.15, 0.15, 0.7), "phases per circuit"),
    "arrangement": Choice(("horizontal", "vertical", "triangle", "two_layer"), (1, 1, 1, 1),
                          "how a circuit's phases hang (two_layer: two circuits on parallel "
                          "planes, near and far, phases stacked)"),
    "bundle": Choice(("1", "2", "3", "4"), (0.65, 0.15, 0.1, 0.1),
                     "sub-conductors per phase (fewer when that would pass 12 wires)"),
    "bundle_spacing_m": Uniform(0.3, 0.45, "between the sub-conductors of a bundle (m)"),
    "shield_wires": Choice(("0", "1", "2"), (0.45, 0.35, 0.2),
                           "earth wires above the phases (none past 12 wires)"),
    "diameter_mm": Uniform(8, 40, "conductor diameter (mm); shield wires 8-14 mm"),
    "phase_spacing_m": Uniform(1.0, 6.0, "between phases of a circuit (m)"),
    "circuit_gap_m": Uniform(4.0, 12.0, "between circuits side by side / near and far (m)"),
    "lowest_attachment_m": Uniform(8, 40, "lowest conductor's height at the pylons (m); "
                                   "the top wire stays <= 45 m"),
    "end_height_diff_m": Uniform(-4, 4, "per pylon, added to its attachment heights (m)"),
    "catenary_a_m": Uniform(400, 2500, "catenary parameter (m): sag = L^2 / (8 a), "
                            "clipped to 1-12 m and to 70% of the lowest height less 3 m"),
    "azimuth_deg": Uniform(0, 180, "line direction from north (deg)"),
    "pylon_type": Choice(("lattice", "pole"), (0.7, 0.3), "supports (pole only below 20 m)"),
    # the ground
    "slope_along_pct": Uniform(-15, 15, "terrain slope along the line (%)"),
    "slope_across_pct": Uniform(-5, 5, "terrain slope across the line (%)"),
    "relief_m": Uniform(0.5, 4.0, "gentle relief near the line (m)"),
    "under_line": Choice(("grass", "crops", "forest", "road", "fences", "buildings"),
                         (1, 1, 1, 1, 1, 1), "what lies under the line (trees, bushes, sheds "
                         "and fences under it stay >= 2-10 m below the lowest wire)"),
    "background_trees": Integers(0, 60, "trees beyond the line, away from the camera"),
    "background_buildings": Integers(0, 8, "buildings beyond the line"),
    "light": Choice(("clear", "overcast", "low_sun", "backlight", "haze"), (1, 1, 1, 1, 1),
                    "clear: sun 35-65 deg up; low_sun: 4-15 deg; backlight: sun 15-35 deg up "
                    "within 30 deg of the view; haze: visibility 600-2500 m"),
    # the flight
    "flight": Choice(("parallel", "oblique", "crossing", "handheld"), (0.4, 0.2, 0.15, 0.25),
                     "parallel pass, oblique pass, a pass crossing the span looking along "
                     "it, hand-held from the ground walking beside the line"),
    "lateral_m": Uniform(10, 60, "drone pass: distance from the line's axis (m), either side"),
    "pass_height_m": Uniform(-8, 20, "drone: height above the lowest wire's mid-span point (m)"),
    "oblique_turn_m": Uniform(15, 40, "oblique: the pass's lateral change over it (m)"),
    "handheld_lateral_m": Uniform(25, 110, "hand-held: distance from the axis (m)"),
    "photos": Integers(5, 30, "photos per flight (hand-held at most 12)"),
    "passes": Choice(("1", "2"), (0.65, 0.35), "passes over the stretch (not crossing): the "
                     "second flown back at another offset and height (hand-held: walked back "
                     "nearer or farther), each pass with half the photos (>= 3); drawn, with "
                     "the three below, from a stream of its own: every other draw of a seed "
                     "is the one-pass family's"),
    "second_lateral_change_m": Uniform(-25, 25, "drone, second pass: its lateral change (m), "
                                       "kept 10-60 m off the axis, same side"),
    "second_height_change_m": Uniform(4, 15, "drone, second pass: its height change (m), up "
                                      "or down (>= 5 m above ground); both offsets shrink "
                                      "until the two views' elevations differ by <= half the "
                                      "half field of view (one tilt, aimed at their mean)"),
    "handheld_second_change_m": Uniform(10, 40, "hand-held, second walk: this much nearer or "
                                        "farther (m), kept 1.2 (top + 5) to 110 m off"),
    "overlap_step": Uniform(0.12, 0.3, "photo spacing as a share of the footprint at the line"),
    "megapixels": Uniform(12, 45, "photo size (MP), before --max-megapixels"),
    "aspect": Choice(("3:2", "4:3"), (1, 1), "photo aspect"),
    "hfov_deg": Uniform(50, 80, "horizontal field of view (deg)"),
    "tilt_aim_share": Uniform(-0.2, 0.6, "the wires' place in the photo: share of the half "
                              "vertical field of view above the centre (mostly above: the "
                              "ground below, as a pilot frames it for SfM); the tilt follows "
                              "(0-45 deg up or down)"),
    "k1": Uniform(-0.12, 0.05, "radial distortion k1 (k2 = -0.2 k1)"),
    "wobble_deg": Uniform(0.5, 3.0, "attitude wobble of the vehicle (deg)"),
    # the priors
    "priors": Choice(("rtk_fixed", "rtk_float", "gnss"), (0.4, 0.25, 0.35),
                     "GNSS: RTK fixed (1-4 cm), RTK float (0.15-0.6 m), standalone (1-3 m, "
                     "with a common bias of 0.8 sigma)"),
    "attitude_sigma_deg": Uniform(0.2, 3.0, "attitude prior noise (deg)"),
    "attitude_bias_deg": Uniform(0.0, 1.0, "common attitude bias (deg)"),
    "clock_offset_s": Uniform(-0.1, 0.1, "camera-to-autopilot clock offset (s)"),
    # the camera
    "jpeg_quality": Integers(70, 95, "JPEG quality"),
    "motion_blur_px": Uniform(0.0, 2.0, "motion blur besides the vehicle's own (px)"),
    "noise_sigma": Uniform(1.0, 5.0, "sensor noise (grey levels)"),
    "vignetting": Uniform(0.0, 0.4, "darkening in the corners"),
    "exposure_bias": Uniform(-0.3, 0.3, "the flight's exposure error (relative gain)"),
    "exposure_jitter": Uniform(0.0, 0.15, "photo-to-photo exposure change"),
}


class _Draw:
    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng([seed, 0x5CE7E])
        # the flight plan's passes: a stream of their own, added after the family's first
        # draws, so that every draw from ``rng`` stays what it was for every seed
        self.plan_rng = np.random.default_rng([seed, 0x2FA55])
        self.kinds: dict[str, object] = {}  # what was drawn, for the description

    def __call__(self, name: str):
        return FAMILY[name].draw(self.rng)


def describe_family() -> str:
    """The family's distributions, one line each (``sim scenes --describe-random``)."""
    width = max(map(len, FAMILY))
    lines = [("wirescan sim world --random SEED draws every quantity below, independently "
              "unless said:")]
    for name, dist in FAMILY.items():
        lines.append(f"  {name:{width}s}  {dist.describe():34s}  {dist.doc}")
    return "\n".join(lines)


def random_scene(seed: int) -> Scene:
    """The scene of the family drawn with ``seed`` (always the same for one seed)."""
    return random_draw(seed)[0]


def random_draw(seed: int) -> tuple[Scene, dict[str, object]]:
    """The scene drawn with ``seed``, and the categories drawn (flight, priors, light ...)."""
    d = _Draw(seed)
    line, low_mid_z, top_z, half_width = _line(d)
    length = float(sum(line.span_lengths_m))
    line = LineSpec(**{**line.__dict__, "start_enu_m": (
        -length / 2 * math.sin(math.radians(line.azimuth_deg)),
        -length / 2 * math.cos(math.radians(line.azimuth_deg)))})
    terrain = _terrain(d, length, half_width)
    camera0 = _camera(d)
    light = _light(d)
    survey, camera = _survey(d, line, camera0, low_mid_z, top_z, terrain)
    if light.sun_glow > 0:  # backlight: the sun ahead of the camera, whatever the heading
        light = LightSpec(**{**light.__dict__, "sun_azimuth_deg": _view_azimuth(line, survey)
                             + float(d.rng.uniform(-30, 30))})
    priors = _priors(d)
    scene = Scene(name=f"random-{seed}", seed=seed, line=line, terrain=terrain, camera=camera,
                  survey=survey, priors=priors, light=light,
                  description=f"random draw {seed}: "
                  f"{_count(line)} wires x {len(line.span_lengths_m)} span(s), "
                  f"{survey.kind} flight, {_kinds(d)}")
    check_scene(scene, scene.name)
    return scene, dict(d.kinds)


def _kinds(d: _Draw) -> str:
    return ", ".join(f"{k} {v}" for k, v in d.kinds.items() if (k, v) != ("passes", 1))


def _count(line: LineSpec) -> int:
    return sum(w.bundle for w in line.wires)


# ---------------------------------------------------------------------- the line
def _line(d: _Draw) -> tuple[LineSpec, float, float, float]:
    """The line, the lowest wire's mid-span height over the pylons' ground, the top
    attachment height, and the half-width of the wire bundle across the line."""
    n_spans = int(d("spans"))
    spans = [d("span_m") for _ in range(n_spans)]
    if sum(spans) > 900.0:  # the longest ones shortened, none under 60 m
        excess = sum(spans) - 900.0
        over = [s - 60.0 for s in spans]
        spans = [s - excess * o / sum(over) for s, o in zip(spans, over)]
    arrangement = d("arrangement")
    circuits = 2 if arrangement == "two_layer" else d("circuits")
    phases = int(d("phases"))
    bundle = int(d("bundle"))
    while circuits * phases * bundle > 12 and bundle > 1:
        bundle -= 1
    spacing = d("phase_spacing_m")
    gap = d("circuit_gap_m")
    bspace = d("bundle_spacing_m")
    diameter = d("diameter_mm") / 1000
    # (lateral, height above the lowest phase) of each phase of one circuit
    if arrangement == "horizontal":
        shape = [((k - (phases - 1) / 2) * spacing, 0.0) for k in range(phases)]
    elif arrangement == "vertical" or arrangement == "two_layer":
        shape = [(0.0, k * spacing) for k in range(phases)]
    else:  # triangle: apex up
        shape = [(-spacing / 2, 0.0), (spacing / 2, 0.0), (0.0, spacing * 0.87)][:phases]
    circuit_width = max(x for x, _ in shape) - min(x for x, _ in shape)
    pitch = circuit_width + gap
    rise = max(z for _, z in shape) + (bundle > 1) * bspace
    low = min(d("lowest_attachment_m"), 45.0 - rise - 3.0)
    low = max(low, 8.0)
    shields = int(d("shield_wires"))
    shields = min(shields, max(0, 12 - circuits * phases * bundle))
    wires = []
    for c in range(circuits):
        centre = (c - (circuits - 1) / 2) * pitch
        for x, z in shape:
            wires.append(WireSpec(offset_m=round(centre + x, 3), height_m=round(low + z, 3),
                                  sag_m=0.0, diameter_m=round(diameter, 4), plane=c,
                                  bundle=bundle, bundle_spacing_m=round(bspace, 3)))
    shield_z = low + rise + float(d.rng.uniform(2.0, 4.0))
    total_width = (circuits - 1) * pitch + circuit_width
    for k in range(shields):
        x = 0.0 if shields == 1 else (k - 0.5) * max(total_width, 2.0)
        wires.append(WireSpec(offset_m=round(x, 3), height_m=round(shield_z, 3), sag_m=0.0,
                              diameter_m=round(float(d.rng.uniform(0.008, 0.014)), 4),
                              plane=circuits + k, kind="shield"))
    top = max(w.height_m for w in wires) + (bundle > 1) * bspace
    a = d("catenary_a_m")
    longest = max(spans)
    sag = float(np.clip(longest**2 / (8 * a), 1.0, 12.0))
    sag = round(min(sag, max(1.0, 0.7 * (low - 3.0))), 3)
    wires = [WireSpec(**{**w.__dict__, "sag_m": sag}) for w in wires]
    offsets = tuple(round(d("end_height_diff_m"), 3) for _ in range(n_spans + 1))
    pole_ok = top < 20.0
    kind = d("pylon_type")
    line = LineSpec(start_enu_m=(0.0, 0.0), azimuth_deg=round(d("azimuth_deg"), 3),
                    span_lengths_m=tuple(round(s, 2) for s in spans),
                    pylon_height_m=round(top + 1.5, 3),
                    pylon_type=kind if pole_ok else "lattice", wires=tuple(wires),
                    attachment_offsets_m=offsets)
    d.kinds = {"arrangement": arrangement, "circuits": circuits, "bundle": bundle,
               "shields": shields}
    return line, low - sag, top, total_width / 2 + bspace


# ---------------------------------------------------------------------- the ground
def _terrain(d: _Draw, length: float, half_width: float) -> TerrainSpec:
    under = d("under_line")
    d.kinds["under"] = under
    kw: dict = {"ground": "meadow" if under in ("grass", "forest") else "fields",
                "relief_m": round(d("relief_m"), 3),
                "slope_along_pct": round(d("slope_along_pct"), 3),
                "slope_across_pct": round(d("slope_across_pct"), 3),
                "trees": d("background_trees"), "buildings": d("background_buildings"),
                "roads": 0, "fences": 0, "hills_distance_m": round(length + 500.0, 1),
                "corridor_width_m": round(half_width + 15.0, 2), "clouds": 0.4}
    per_100m = length / 100
    if under == "forest":
        kw.update(ground="scrub", corridor_trees=int(40 * per_100m),
                  corridor_bushes=int(20 * per_100m))
    elif under == "grass":
        kw.update(corridor_bushes=int(d.rng.integers(0, 6) * per_100m))
    elif under == "crops":
        kw.update(corridor_trees=int(d.rng.integers(0, 3)))
    elif under == "road":
        kw.update(roads=int(d.rng.integers(1, 3)), road_markings=True,
                  corridor_bushes=int(2 * per_100m))
    elif under == "fences":
        kw.update(fences=int(d.rng.integers(1, 3)), corridor_fences=int(d.rng.integers(1, 4)))
    else:  # buildings
        kw.update(corridor_buildings=int(d.rng.integers(1, 4) * max(1.0, per_100m / 2)),
                  buildings=kw["buildings"] + 3, roads=1)
    kw["min_clearance_m"] = round(float(d.rng.uniform(2.0, 4.0)), 2)
    return TerrainSpec(**kw)


def _light(d: _Draw) -> LightSpec:
    kind = d("light")
    d.kinds["light"] = kind
    az = float(d.rng.uniform(0, 360))
    if kind == "clear":
        return LightSpec(sun_elevation_deg=float(d.rng.uniform(35, 65)), sun_azimuth_deg=az)
    if kind == "overcast":
        return LightSpec(sun_elevation_deg=float(d.rng.uniform(30, 60)), sun_azimuth_deg=az,
                         sky="overcast", brightness=0.85, haze_visibility_m=3000.0)
    if kind == "low_sun":
        return LightSpec(sun_elevation_deg=float(d.rng.uniform(4, 15)), sun_azimuth_deg=az,
                         brightness=0.8)
    if kind == "backlight":  # its azimuth is set once the camera's heading is known
        return LightSpec(sun_elevation_deg=float(d.rng.uniform(15, 35)), sun_azimuth_deg=az,
                         sun_glow=1.0, glare=float(d.rng.uniform(0.3, 0.8)))
    return LightSpec(sun_elevation_deg=float(d.rng.uniform(25, 55)), sun_azimuth_deg=az,
                     haze_visibility_m=float(d.rng.uniform(600, 2500)), sun_glow=0.3)


# ---------------------------------------------------------------------- camera, flight
def _camera(d: _Draw) -> CameraSpec:
    mp = d("megapixels") * 1e6
    aspect = {"3:2": 1.5, "4:3": 4 / 3}[d("aspect")]
    h = int(round(math.sqrt(mp / aspect) / 2)) * 2
    w = int(round(h * aspect / 2)) * 2
    hfov = math.radians(d("hfov_deg"))
    k1 = d("k1")
    return CameraSpec(width=w, height=h, focal_px=round(w / 2 / math.tan(hfov / 2), 2),
                      distortion=(round(k1, 4), round(-0.2 * k1, 4), 0.0, 0.0, 0.0),
                      jpeg_quality=d("jpeg_quality"), noise_sigma=round(d("noise_sigma"), 3),
                      motion_blur_px=round(d("motion_blur_px"), 3),
                      exposure_jitter=round(d("exposure_jitter"), 3),
                      exposure_bias=round(d("exposure_bias"), 3),
                      vignetting=round(d("vignetting"), 3), model="sim random camera")


def _slope_z(terrain: TerrainSpec, along_from_mid_m: float, right_m: float,
             half_length_m: float) -> float:
    """The slope plane's height (relief left out) where the trajectory will be."""
    reach = half_length_m + 300.0
    return (terrain.slope_along_pct / 100 * float(np.clip(along_from_mid_m, -reach, reach))
            + terrain.slope_across_pct / 100 * float(np.clip(right_m, -300.0, 300.0)))


def _survey(d: _Draw, line: LineSpec, cam: CameraSpec, low_mid_z: float, top_z: float,
            terrain: TerrainSpec) -> tuple[SurveySpec, CameraSpec]:
    """The flight plan, and the camera with the tilt that puts the wires in view."""
    kind = d("flight")
    d.kinds["flight"] = kind
    length = float(sum(line.span_lengths_m))
    n = d("photos")
    vhalf = math.atan(cam.height / 2 / cam.focal_px)
    hfov = 2 * math.atan(cam.width / 2 / cam.focal_px)
    side = 1.0 if d.rng.random() < 0.5 else -1.0
    wobble = round(d("wobble_deg"), 3)
    aim_share = d("tilt_aim_share")
    yaw = 0.0
    lateral_end = None
    # the span the flight looks at, and where along it
    span_i = int(d.rng.integers(0, len(line.span_lengths_m)))
    s_start = float(sum(line.span_lengths_m[:span_i]))
    span_len = line.span_lengths_m[span_i]
    if kind == "handheld":
        n = min(n, 12)
        lateral = side * max(d("handheld_lateral_m"), 1.2 * (top_z + 5.0))
        height, speed = round(float(d.rng.uniform(1.5, 1.9)), 3), 1.2
        view_dist = abs(lateral)
        cam_z = height
        target_z = low_mid_z + 0.3 * (top_z - low_mid_z)
    elif kind == "crossing":
        lateral = side * d("lateral_m")
        lateral_end = -lateral
        height = round(top_z + float(d.rng.uniform(5.0, 20.0)), 3)
        speed = 4.0
        yaw = 90.0 * side  # turned from facing the line to looking along it (+direction)
        view_dist = 0.4 * span_len
        cam_z = height
        target_z = low_mid_z
    else:
        lateral = side * d("lateral_m")
        height = round(max(5.0, low_mid_z + d("pass_height_m")), 3)
        speed = 4.0
        view_dist = abs(lateral)
        cam_z = height
        target_z = 0.5 * (low_mid_z + top_z)
        if kind == "oblique":
            lateral_end = lateral + side * d("oblique_turn_m")
    # a second pass (its own stream; drawn in full whatever the flight, so it stays fixed)
    p = d.plan_rng
    passes = int(FAMILY["passes"].draw(p))
    d_lat, d_height = FAMILY["second_lateral_change_m"].draw(p), \
        FAMILY["second_height_change_m"].draw(p) * (1.0 if p.random() < 0.5 else -1.0)
    d_walk = FAMILY["handheld_second_change_m"].draw(p) * (1.0 if p.random() < 0.5 else -1.0)
    if kind == "crossing":
        passes = 1
    if passes == 2:
        n = max(3, (n + 1) // 2)
        if kind == "handheld":
            near = 1.2 * (top_z + 5.0)
            if not near <= abs(lateral) + d_walk <= 110.0:
                d_walk = -d_walk
            d_lat = side * float(np.clip(abs(lateral) + d_walk, near, 110.0)) - lateral
            d_height = 0.0
        else:
            d_lat = side * float(np.clip(abs(lateral) + d_lat, 10.0, 60.0)) - lateral
            if height + d_height < 5.0:
                d_height = -d_height
    d.kinds["passes"] = passes
    footprint = 2 * view_dist * math.tan(hfov / 2)
    if kind == "crossing":
        along0 = along1 = s_start + float(d.rng.uniform(0.1, 0.3)) * span_len
        path = abs(2 * lateral)
    else:
        step = d("overlap_step") * footprint
        path = min(step * (n - 1), 0.9 * span_len if len(line.span_lengths_m) == 1
                   else 0.9 * length)
        centre = s_start + span_len / 2 + float(d.rng.uniform(-0.2, 0.2)) * (span_len - path
                                                                          if path < span_len
                                                                          else 0.0)
        centre = float(np.clip(centre, path / 2, length - path / 2))
        along0, along1 = centre - path / 2, centre + path / 2
    spacing = max(path / max(n - 1, 1), 0.5)
    # the tilt: the wires' middle at aim_share of the half field of view off the centre;
    # terrain slope between the camera and the line moves them, so it is counted
    mid_along = 0.5 * (along0 + along1) - length / 2
    look_along = mid_along + (0.4 * span_len if kind == "crossing" else 0.0)
    ground_line = _slope_z(terrain, look_along, 0.0, length / 2)

    def view_elevation(d_lat_m: float, d_height_m: float) -> float:
        lat = lateral if lateral_end is None else 0.5 * (lateral + lateral_end)
        ground_cam = _slope_z(terrain, mid_along, lat + d_lat_m, length / 2)
        dist = view_dist if kind == "crossing" else abs(lateral + d_lat_m)
        return math.atan2(target_z + ground_line - (cam_z + d_height_m + ground_cam), dist)

    elevation = view_elevation(0.0, 0.0)
    extra: tuple[tuple[float, float], ...] = ()
    if passes == 2:
        # one tilt for both passes: the offsets shrink until the views' elevations differ
        # by at most half the half field of view, and the tilt aims at their mean
        while abs(view_elevation(d_lat, d_height) - elevation) > 0.5 * vhalf:
            d_lat, d_height = 0.8 * d_lat, 0.8 * d_height
        elevation = 0.5 * (elevation + view_elevation(d_lat, d_height))
        extra = ((round(d_lat, 3), round(d_height, 3)),)
    tilt = float(np.clip(math.degrees(elevation - aim_share * vhalf), -45.0, 45.0))
    survey = SurveySpec(kind="handheld" if kind == "handheld" else "pass", height_m=height,
                        lateral_m=round(lateral, 3), along_start_m=round(along0, 3),
                        along_end_m=round(along1, 3), photo_spacing_m=round(spacing, 4),
                        speed_m_s=speed, wobble_deg=wobble, lateral_end_m=None if
                        lateral_end is None else round(lateral_end, 3), yaw_offset_deg=yaw,
                        extra_passes_m=extra)
    return survey, CameraSpec(**{**cam.__dict__, "tilt_deg": round(tilt, 3)})


def _view_azimuth(line: LineSpec, s: SurveySpec) -> float:
    """The camera's heading (deg from north) on the survey: towards the line, turned."""
    facing = line.azimuth_deg + (90.0 if s.lateral_m < 0 else -90.0)  # lateral + is right
    return (facing + s.yaw_offset_deg) % 360.0


def _priors(d: _Draw) -> PriorSpec:
    kind = d("priors")
    d.kinds["priors"] = kind
    if kind == "rtk_fixed":
        h, rtk = float(d.rng.uniform(0.01, 0.04)), True
    elif kind == "rtk_float":
        h, rtk = float(d.rng.uniform(0.15, 0.6)), False
    else:
        h, rtk = float(d.rng.uniform(1.0, 3.0)), False
    return PriorSpec(gnss_sigma_h_m=round(h, 4), gnss_sigma_v_m=round(h * float(
        d.rng.uniform(1.5, 2.0)), 4), rtk=rtk, fix=kind,
        attitude_sigma_deg=round(d("attitude_sigma_deg"), 3),
        attitude_bias_deg=round(d("attitude_bias_deg"), 3),
        clock_offset_s=round(d("clock_offset_s"), 4))
