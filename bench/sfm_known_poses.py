"""SfM from known poses against the incremental mapper, on one flight's kept SIFT and
matches (issue 14, SfM: "where the priors are RTK-good, triangulate with known poses and
refine"). Not yet a path of `wirescan process`: this measures whether it should be.

    wirescan sim world --scene drone-3wire --out SIM --max-megapixels 1
    wirescan process SIM/flight.mcap -o OUT --no-dense-surface   # keeps OUT/work/sfm
    python bench/sfm_known_poses.py SIM/flight.mcap OUT/work/sfm SIM/truth.json

Prints the cameras' errors against the simulator's truth (centre, rotation) for the
priors, the incremental mapper (what `process` runs) and the known-poses path (the
priors' poses given to pycolmap.triangulate_points, then bundle adjustment with a soft
L1 loss and the model brought into enu by the priors as process/sfm.py does), with the
seconds of each. Each runs on its own copy of the folder.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from capture.flightlog import FlightLog
from process.build_problem import prior_pose
from process.camera_model import Pose
from process.sfm import SfmConfig, SfmResult, _apply, _extract, align, run_sfm


def camera_errors(poses: dict[int, Pose], truth: dict[int, dict]) -> str:
    dp = [np.linalg.norm(np.asarray(p.position_enu_m) - truth[s]["position_enu_m"])
          for s, p in poses.items()]
    dr = [np.degrees((Rotation.from_matrix(p.R_enu_camera).inv()
                      * Rotation.from_quat(truth[s]["q_enu_camera_xyzw"])).magnitude())
          for s, p in poses.items()]
    return (f"centre median {1000 * np.median(dp):.1f} mm, max {1000 * max(dp):.1f} mm; "
            f"rotation median {np.median(dr):.3f} deg, max {max(dr):.3f} deg")


def known_poses(workdir: Path, priors: dict, cfg: SfmConfig) -> tuple[SfmResult, SfmResult]:
    """The matches triangulated with the priors' poses (held), then bundle-adjusted."""
    import pycolmap

    rec = pycolmap.Reconstruction()
    with pycolmap.Database.open(str(workdir / "database.db")) as db:
        cam = db.read_all_cameras()[0]
        rec.add_camera_with_trivial_rig(cam)
        for im in db.read_all_images():
            pose = prior_pose(priors[int(Path(im.name).stem)])
            R_cw = pose.R_enu_camera.T
            keypoints = np.asarray(db.read_keypoints(im.image_id))[:, :2].astype(float)
            rec.add_image_with_trivial_frame(
                pycolmap.Image(name=im.name, keypoints=keypoints, camera_id=cam.camera_id,
                               image_id=im.image_id),
                pycolmap.Rigid3d(pycolmap.Rotation3d(R_cw),
                                 -R_cw @ np.asarray(pose.position_enu_m)))
    options = pycolmap.IncrementalPipelineOptions()
    options.num_threads = cfg.num_threads
    options.ba_refine_focal_length = options.ba_refine_principal_point = False
    options.ba_refine_extra_params = False
    out = workdir / "known_poses"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    rec = pycolmap.triangulate_points(rec, str(workdir / "database.db"), str(workdir / "images"),
                                      str(out), clear_points=True, options=options)
    names = {im.name: int(Path(im.name).stem) for im in rec.images.values()}
    held = _extract(rec, names, 0.0)
    ba = pycolmap.BundleAdjustmentOptions()
    ba.refine_focal_length = ba.refine_extra_params = False
    ba.print_summary = False
    ba.ceres.loss_function_type = pycolmap.LossFunctionType.SOFT_L1
    pycolmap.bundle_adjustment(rec, ba)
    refined = _extract(rec, names, 0.0)
    refined.alignment = align(refined, priors, cfg)
    _apply(refined, refined.alignment)
    return held, refined


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("log", type=Path)
    ap.add_argument("sfm_work", type=Path, help="a kept OUT/work/sfm of `wirescan process`")
    ap.add_argument("truth", type=Path)
    args = ap.parse_args()
    truth = {p["seq"]: p for p in json.loads(args.truth.read_text())["photos"]}
    log = FlightLog.open(args.log)
    jpegs, priors = [], {}
    for p in log.iter_photos():
        jpegs.append((p.seq, p.data))
        priors[p.seq] = p.capture
    print("priors:", camera_errors({s: prior_pose(r) for s, r in priors.items()}, truth))
    cfg = SfmConfig()
    with tempfile.TemporaryDirectory() as tmp:
        inc = Path(tmp) / "incremental"
        shutil.copytree(args.sfm_work, inc)
        t, w = time.process_time(), time.monotonic()
        res = run_sfm(jpegs, log.calibration, priors, inc, cfg)
        print(f"incremental mapping: {res.stats['mapping_s']:.1f} s wall, "
              f"{time.process_time() - t:.1f} CPU s (this process; the mapper's threads "
              f"included), {len(res.registered)} registered, {len(res.points_enu)} points:",
              camera_errors(res.poses, truth))
        kp = Path(tmp) / "known"
        shutil.copytree(args.sfm_work, kp)
        t, w = time.process_time(), time.monotonic()
        held, refined = known_poses(kp, priors, cfg)
        print(f"known poses, triangulated: {len(held.points_enu)} points, "
              f"{held.mean_reprojection_px:.2f} px:", camera_errors(held.poses, truth))
        print(f"known poses + bundle adjustment: {time.monotonic() - w:.1f} s wall, "
              f"{time.process_time() - t:.1f} CPU s, {len(refined.points_enu)} points, "
              f"{refined.mean_reprojection_px:.2f} px:", camera_errors(refined.poses, truth))


if __name__ == "__main__":
    main()
