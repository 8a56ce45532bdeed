"""The real photo sets the segmentation is measured on, with their ground truth.

Read from ``../shared/data`` (see its README for sources and licences):

- ``pldm``: PLD-UAV PLDM test, 50 photos 540x360, hand-drawn wire *edges* (BSDS .mat);
  scored with each curve drawn as its two edges.
- ``mendeley``: Yetgin & Gerek, 80 photos 512x512 (CC BY 4.0), wire masks; scored on
  centre lines against the thinned mask. Photos 00361-00400 hold no wire: their 40 masks
  are one identical 5-pixel mark at the left border (x 0-2, y 402-404), read here as
  *empty* (a mask with fewer than ``MIN_MASK_PX`` pixels). Eight masks also trace the
  photo's frame; truth within ``FRAME_PX`` of the border is dropped. Masks draw each
  wire with a faint outline 2-3 px off it: closed (7x7) before thinning.
- ``ttpla``: 8 TTPLA photos 3840x2160 (Apache-2.0), ``cable`` polygons; scored per cable
  (found or not) and per curve (on a cable or off every cable).
- ``sim``: renders of the simulator's randomised scene family (``wirescan sim world
  --random SEED``, seeds ``SIM_SEEDS``, all < 1000: the seeds choosing is allowed on),
  ``SIM_PHOTOS_PER_SEED`` photos each at ``SIM_MEGAPIXELS`` with the wires kept as many
  px wide as at full size; exact truth: each wire's centre line projected through the
  true camera. Scored like TTPLA (wires found, curves off every wire) and as centre lines.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from process.seg_eval import TOLERANCE_FRAC, load_pldm_gt, thin

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
FRAME_PX = 3  # mendeley truth this close to the border is the frame traced by the mask
MIN_MASK_PX = 20  # the no-wire photos' masks carry a 5 px mark; a real wire has > 200 px
CABLE_FOUND_FRAC = 0.5  # a cable is found when half its centre line lies near a curve
ON_WIRE_FRAC = 0.5  # a curve is on a wire when half its points lie near the truth


@dataclass
class Photo:
    dataset: str
    name: str
    path: Path
    gt: np.ndarray  # boolean, thin (1 px) ground-truth lines (PLDM: edges)
    two_edges: bool  # score curves as their two edges (PLDM) or centre lines
    cables: list[np.ndarray] = field(default_factory=list)  # TTPLA: thin mask per cable
    cable_mask: np.ndarray | None = None  # TTPLA: the union of the cable polygons
    _distance: np.ndarray | None = field(default=None, repr=False, compare=False)

    def image(self) -> np.ndarray:
        return cv2.imread(str(self.path), cv2.IMREAD_COLOR)

    @property
    def tolerance_px(self) -> float:
        return TOLERANCE_FRAC * float(np.hypot(*self.gt.shape))

    def truth_distance(self) -> np.ndarray:
        """Distance (px) from every pixel to the nearest ground-truth pixel (or cable);
        kept after the first call (the nested folds ask for it hundreds of times)."""
        if self._distance is None:
            target = self.cable_mask if self.cable_mask is not None else self.gt
            self._distance = np.full(target.shape, np.inf, np.float32) if not target.any() \
                else cv2.distanceTransform((~target).astype(np.uint8), cv2.DIST_L2, 5)
        return self._distance


def pldm() -> list[Photo]:
    root = DATA / "pld-uav-pldm/PLDM"
    return [Photo("pldm", p.stem, p, load_pldm_gt(str(root / "test_gt" / f"{p.stem}.mat")), True)
            for p in sorted((root / "test").glob("*.jpg"), key=lambda p: int(p.stem))]


def mendeley() -> list[Photo]:
    root = DATA / "mendeley-pl"
    out = []
    for p in sorted((root / "images").glob("*.jpg")):
        mask = cv2.imread(str(root / "masks" / f"{p.stem}.png"), cv2.IMREAD_UNCHANGED) > 0
        if mask.sum() < MIN_MASK_PX:
            mask[:] = False
        # 8 masks also trace the photo's frame (00165: 2031 of its 2643 thinned pixels):
        # 16 % of all truth pixels; no wire runs along the border, so that band is dropped
        mask[:FRAME_PX] = mask[-FRAME_PX:] = False
        mask[:, :FRAME_PX] = mask[:, -FRAME_PX:] = False
        # a mask draws a wire filled, plus a 1 px line 2-3 px either side of it (00170, row
        # 100: x 199-203 and 206): closed first, so that each wire thins to one centre line
        mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE,
                                cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))) > 0
        out.append(Photo("mendeley", p.stem, p, thin(mask), False))
    return out


def ttpla() -> list[Photo]:
    out = []
    for p in sorted((DATA / "ttpla-samples").glob("*.jpg")):
        ann = json.loads(p.with_suffix(".json").read_text())
        h, w = int(ann["imageHeight"]), int(ann["imageWidth"])
        union = np.zeros((h, w), np.uint8)
        cables = []
        for shape in ann["shapes"]:
            if shape["label"].lower() != "cable":  # one file spells it "Cable"
                continue
            m = np.zeros((h, w), np.uint8)
            cv2.fillPoly(m, [np.round(np.array(shape["points"])).astype(np.int32)], 1)
            union |= m
            cables.append(_thin_cached(m))
        gt = np.zeros((h, w), bool)
        for c in cables:
            gt |= c
        out.append(Photo("ttpla", p.stem, p, gt, False, cables, union > 0))
    return out


CACHE = Path("/tmp/wirescan-seg-bench")


def _thin_cached(mask: np.ndarray) -> np.ndarray:
    """``_thin_fast``, kept on disk by the mask's hash (Zhang-Suen on 4K takes seconds)."""
    import hashlib

    path = CACHE / f"thin-{hashlib.sha1(np.packbits(mask).tobytes()).hexdigest()[:16]}.npy"
    if path.exists():
        out = np.zeros(mask.shape, bool)
        yx = np.load(path)
        out[yx[:, 0], yx[:, 1]] = True
        return out
    out = _thin_fast(mask)
    CACHE.mkdir(parents=True, exist_ok=True)
    np.save(path, np.argwhere(out).astype(np.int32))
    return out


def _thin_fast(mask: np.ndarray) -> np.ndarray:
    """Centre line of a filled polygon (OpenCV's thinning when present, else Zhang-Suen)."""
    ximgproc = getattr(cv2, "ximgproc", None)
    if ximgproc is not None:
        return ximgproc.thinning(mask * 255) > 0
    ys, xs = np.nonzero(mask)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    out = np.zeros(mask.shape, bool)
    out[y0:y1, x0:x1] = thin(mask[y0:y1, x0:x1] > 0)
    return out


# 16 seeds x 2 photos: ~8 min of rendering once (cached), ~1 s of detection per photo; as many
# photos as PLDM's 50 would take three times that on 2 shared cores
SIM_SEEDS = tuple(range(16))
SIM_PHOTOS_PER_SEED = 2  # at 1/3 and 2/3 of the survey
SIM_MEGAPIXELS = 1.5  # between PLDM (0.2) and TTPLA's detection size (1.4 MP at 1600 px)


def sim(seeds: tuple[int, ...] = SIM_SEEDS) -> list[Photo]:
    """Renders of the randomised family with their exact wire centre lines (cached)."""
    out = []
    for seed in seeds:
        if seed >= 1000:
            raise ValueError("seeds >= 1000 are kept for reporting, never a fold set")
        for k in range(SIM_PHOTOS_PER_SEED):
            path = CACHE / f"sim-{seed}-{k}-{SIM_MEGAPIXELS:g}.png"
            truth = path.with_suffix(".npz")
            if not (path.exists() and truth.exists()):
                _render_seed(seed)
            lines = np.load(truth)
            shape = tuple(int(v) for v in lines["shape"])
            cables = []
            for key in sorted(k2 for k2 in lines.files if k2.startswith("wire")):
                m = np.zeros(shape, np.uint8)
                for poly in _split(lines[key]):
                    cv2.polylines(m, [np.round(poly * 16).astype(np.int32)], False, 1, 1,
                                  shift=4)
                if m.sum() > 20:
                    cables.append(m > 0)
            gt = np.zeros(shape, bool)
            for c in cables:
                gt |= c
            out.append(Photo("sim", f"{seed}-{k}", path, gt, False, cables, gt.copy()))
    return out


def _split(uv: np.ndarray) -> list[np.ndarray]:
    """A projected wire's runs of visible points (NaN rows separate them)."""
    from sim.truth import visible_runs

    return visible_runs(uv, np.isfinite(uv).all(axis=1))


def _render_seed(seed: int) -> None:
    from sim.random_scene import random_scene
    from sim.render import Renderer
    from sim.scene import cap_megapixels
    from sim.trajectory import Trajectory
    from sim.world import build_world
    from sim.world_flight import camera_model

    scene = cap_megapixels(random_scene(seed), SIM_MEGAPIXELS, keep_wire_px=True)
    world = build_world(scene)
    camera = camera_model(scene)
    traj = Trajectory(world, scene.seed)
    times = traj.photo_times_s
    renderer = Renderer(world, camera)
    CACHE.mkdir(parents=True, exist_ok=True)
    for k in range(SIM_PHOTOS_PER_SEED):
        pose = traj.camera_pose(times[(k + 1) * len(times) // (SIM_PHOTOS_PER_SEED + 1)])
        img = renderer.render(pose)
        lines = {}
        for i, wire in enumerate(world.wires):
            uv, front = camera.project(pose, wire.points_enu_m)
            ok = front & np.isfinite(uv).all(axis=1)
            ok &= (uv[:, 0] >= -0.5) & (uv[:, 0] <= camera.width - 0.5) & \
                (uv[:, 1] >= -0.5) & (uv[:, 1] <= camera.height - 0.5)
            lines[f"wire{i:03d}"] = np.where(ok[:, None], uv, np.nan)
        path = CACHE / f"sim-{seed}-{k}-{SIM_MEGAPIXELS:g}.png"
        cv2.imwrite(str(path), img)
        np.savez(path.with_suffix(".npz"), shape=np.array(img.shape[:2]), **lines)


DATASETS = {"pldm": pldm, "mendeley": mendeley, "ttpla": ttpla, "sim": sim}


REAL = ("pldm", "mendeley", "ttpla")


def load(names: tuple[str, ...] = REAL) -> list[Photo]:
    return [p for n in names for p in DATASETS[n]()]
