"""What a ``process`` run did so far: kept as it goes, so that a run that ends in an
error still has a report (the stages that ran, the SfM summary, the warnings)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class RunRecord:
    log_path: str
    seconds: dict[str, float] = field(default_factory=dict)  # stage -> seconds, as they end
    warnings: list[str] = field(default_factory=list)
    segs: dict = field(default_factory=dict)  # seq -> Wires2D
    camera: object | None = None  # CameraModel
    photos_total: int | None = None
    # registered, total, points, reprojection_px, left_out {seq: why}; or failed: why
    sfm: dict | None = None
    error: str | None = None


def sfm_summary(sfm, log_seqs: list[int], warnings: list[str]) -> dict:
    """The SfM figures a person checks first (``sfm`` a ``process.sfm.SfmResult``): of
    all the log's photos, which were registered, and why each other one was not (a photo
    never given to SfM was skipped before it: its warning says why)."""
    left: dict[int, str] = {}
    given = set(sfm.registered) | set(sfm.unregistered)
    for seq in log_seqs:
        if seq in given:
            continue
        why = [w.split(": ", 1)[1] for w in warnings if w.startswith(f"photo {seq}: ")]
        left[seq] = why[0] if why else "not given to SfM"
    for seq in sfm.unregistered:
        left[seq] = "SfM could not register it into the model"
    return {"registered": len(sfm.registered), "total": len(log_seqs),
            "points": len(sfm.points_enu),
            "reprojection_px": round(float(sfm.mean_reprojection_px), 3),
            "left_out": {int(k): v for k, v in sorted(left.items())},
            "geo_referenced": sfm.alignment is not None}
