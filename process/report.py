"""``OUT/report.html``: what a person looks at after ``wirescan process`` (works offline).

Per photo the segmented wires and the 3D wires projected back through the
refined camera; a top and a side view of cameras, SfM points and wires; each
wire's sag profile; the paper's Table-I figures; the warnings and the
configuration the run used.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import cv2
import numpy as np

from capture.flightlog import FlightLog

from .reconstruct import Reconstruction

PALETTE = ["#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4", "#f032e6",
           "#bfef45", "#9a6324", "#800000"]


def _bgr(hex_colour: str) -> tuple[int, int, int]:
    v = int(hex_colour[1:], 16)
    return (v & 255, (v >> 8) & 255, v >> 16)


def overlays(rec: Reconstruction, out: Path, max_width: int = 1600) -> list[tuple[int, str]]:
    """One JPEG per photo: thin = segmented curves (grey if left out), thick dashed-free
    line = the reconstructed wire projected through the refined camera."""
    out.mkdir(parents=True, exist_ok=True)
    st, prob = rec.solution.state, rec.problem
    idx = prob.cam_index
    wire_of_track = {wr.track: wi for wi, wr in enumerate(rec.wires)}
    assigned = {(cv.seq, cv.wire2d_id): wire_of_track.get(ti)
                for ti, t in enumerate(prob.tracks) for cv in t.curves}
    files = []
    for photo in FlightLog.open(rec.log_path).iter_photos():
        if photo.seq not in rec.segs:
            continue
        img = photo.decode()
        scale = min(1.0, max_width / img.shape[1])
        if scale < 1:
            img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        for w in rec.segs[photo.seq].wires:
            ti = assigned.get((photo.seq, w.id))
            colour = (160, 160, 160) if ti is None else _bgr(PALETTE[ti % len(PALETTE)])
            pts = np.round(w.points_px * scale * 16).astype(np.int32)
            cv2.polylines(img, [pts], False, colour, 1, cv2.LINE_AA, shift=4)
        if photo.seq in idx:
            pose = st.pose(idx[photo.seq])
            for wi, wr in enumerate(rec.wires):
                uv, front = rec.camera.project(pose, wr.points_enu)
                ok = front & rec.camera.in_image(np.nan_to_num(uv, nan=-1e9), margin=50)
                if ok.sum() < 2:
                    continue
                pts = np.round(uv[ok] * scale * 16).astype(np.int32)
                cv2.polylines(img, [pts], False, _bgr(PALETTE[wi % len(PALETTE)]), 3,
                              cv2.LINE_AA, shift=4)
                x, y = uv[ok][len(pts) // 2] * scale
                cv2.putText(img, f"wire {wi}", (int(x) + 6, int(y) - 8), cv2.FONT_HERSHEY_SIMPLEX,
                            0.6, _bgr(PALETTE[wi % len(PALETTE)]), 2, cv2.LINE_AA)
        name = f"photo_{photo.seq:04d}.jpg"
        cv2.imwrite(str(out / name), img, [cv2.IMWRITE_JPEG_QUALITY, 85])
        files.append((photo.seq, f"{out.name}/{name}"))
    return files


class _Svg:
    def __init__(self, xs: np.ndarray, ys: np.ndarray, w: int = 640, h: int = 360,
                 equal: bool = True, pad: float = 30) -> None:
        x0, x1, y0, y1 = float(np.min(xs)), float(np.max(xs)), float(np.min(ys)), float(np.max(ys))
        sx = (w - 2 * pad) / max(x1 - x0, 1e-6)
        sy = (h - 2 * pad) / max(y1 - y0, 1e-6)
        if equal:
            sx = sy = min(sx, sy)
        self.x0, self.y0, self.sx, self.sy, self.w, self.h, self.pad = x0, y0, sx, sy, w, h, pad
        self.parts: list[str] = []

    def xy(self, x, y):
        return self.pad + (np.asarray(x) - self.x0) * self.sx, \
            self.h - self.pad - (np.asarray(y) - self.y0) * self.sy

    def line(self, x, y, colour, width=2.0, dash=""):
        X, Y = self.xy(x, y)
        pts = " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(X, Y))
        d = f' stroke-dasharray="{dash}"' if dash else ""
        self.parts.append(f'<polyline points="{pts}" fill="none" stroke="{colour}" '
                          f'stroke-width="{width}"{d}/>')

    def dots(self, x, y, colour, r=1.5):
        X, Y = self.xy(x, y)
        self.parts.extend(f'<circle cx="{a:.1f}" cy="{b:.1f}" r="{r}" fill="{colour}"/>'
                          for a, b in zip(X, Y))

    def text(self, x, y, s, colour="#000"):
        X, Y = self.xy([x], [y])
        self.parts.append(f'<text x="{X[0]:.1f}" y="{Y[0]:.1f}" font-size="11" '
                          f'fill="{colour}">{html.escape(s)}</text>')

    def render(self, caption: str) -> str:
        return (f'<figure><svg width="{self.w}" height="{self.h}" style="background:#fafafa;'
                f'border:1px solid #ccc">{"".join(self.parts)}</svg>'
                f'<figcaption>{html.escape(caption)}</figcaption></figure>')


def _views(rec: Reconstruction) -> str:
    st = rec.solution.state
    cams = st.c
    pts = rec.sfm_points if rec.sfm_points is not None else np.zeros((0, 3))
    wires = [w.points_enu for w in rec.wires]
    allw = np.vstack(wires + [cams])
    lo, hi = allw.min(axis=0) - 10, allw.max(axis=0) + 10
    near = pts[np.all((pts >= lo) & (pts <= hi), axis=1)] if len(pts) else pts
    near = near[:: max(1, len(near) // 3000)]
    top = _Svg(np.r_[allw[:, 0], lo[0], hi[0]], np.r_[allw[:, 1], lo[1], hi[1]])
    top.dots(near[:, 0], near[:, 1], "#bbb", 1.0)
    top.dots(cams[:, 0], cams[:, 1], "#000", 3)
    for i, w in enumerate(wires):
        top.line(w[:, 0], w[:, 1], PALETTE[i % len(PALETTE)])
    a = st.along
    s_all, s_cam = allw @ a, cams @ a
    side = _Svg(np.r_[s_all, s_all.min() - 5], np.r_[allw[:, 2], lo[2]], equal=False)
    if len(near):
        side.dots(near @ a, near[:, 2], "#bbb", 1.0)
    side.dots(s_cam, cams[:, 2], "#000", 3)
    for i, w in enumerate(wires):
        side.line(w @ a, w[:, 2], PALETTE[i % len(PALETTE)])
    return (top.render("Top view (east right, north up, equal scale): cameras black, SfM points "
                       "grey, wires in colour")
            + side.render("Side view along the line (s horizontal, height vertical, heights "
                          "exaggerated)"))


def _sag_profiles(rec: Reconstruction) -> str:
    out = []
    for i, w in enumerate(rec.wires):
        if w.catenary is None:
            continue
        s = w.points_enu @ w.along
        z = w.points_enu[:, 2]
        s1, s2 = w.s_range
        grid = np.linspace(s1, s2, 200)
        zc = w.catenary.z(grid)
        svg = _Svg(np.r_[s, grid], np.r_[z, zc], w=640, h=260, equal=False)
        svg.dots(s, z, "#888", 1.5)
        svg.line(grid, zc, PALETTE[i % len(PALETTE)])
        svg.line([s1, s2], w.catenary.z(np.array([s1, s2])), "#000", 1, "4 3")
        mid = 0.5 * (s1 + s2)
        svg.line([mid, mid], [w.catenary.z(mid), 0.5 * (w.catenary.z(s1) + w.catenary.z(s2))],
                 "#000", 1)
        svg.text(mid, float(w.catenary.z(mid)), f" sag {w.sag_m:.2f} m")
        out.append(svg.render(
            f"Wire {i}: catenary a = {w.catenary.a_m:.0f} m, sag {w.sag_m:.2f} m over the "
            f"{s2 - s1:.1f} m it was seen, fit rms {w.rms_m:.3f} m ({w.residual_px:.2f} px); "
            f"points grey, chord dashed"))
    return "".join(out)


def write_report(out: Path, rec: Reconstruction, reconstruction: dict) -> Path:
    files = overlays(rec, out / "overlays")
    m = rec.metrics
    rows = "".join(
        f"<tr><td>{i}</td><td>{len(w['support_images'])}</td><td>{w['plane']['offset_m']:.2f}"
        f"</td><td>{'' if not w['catenary'] else w['catenary']['sag_m']}</td><td>"
        f"{'' if not w['catenary'] else w['catenary']['a_m']}</td><td>{w['residual_px'] if w['residual_px'] is not None else ''}</td>"
        f"<td>{min(p[2] for p in w['points_enu_m']):.2f}</td></tr>"
        for i, w in enumerate(reconstruction["wires"]))
    sec = m["seconds"]
    table1 = (f"<table><tr><th>#imgs</th><th>#pts</th><th>&epsilon;<sub>P</sub> in</th>"
              f"<th>&epsilon;<sub>W</sub> in</th><th>&epsilon;<sub>P</sub> out</th>"
              f"<th>&epsilon;<sub>W</sub> out</th><th>time (s)</th><th>evaluations</th>"
              f"<th>optimizer</th></tr><tr><td>{len(rec.problem.seqs)}</td>"
              f"<td>{rec.problem.points.n_points if rec.problem.points else 0}</td>"
              f"<td>{m['eps_P_initial_px']:.2f}</td><td>{m['eps_W_initial']:.2f}</td>"
              f"<td>{m['eps_P_final_px']:.2f}</td><td>{m['eps_W_final']:.2f}</td>"
              f"<td>{sec.get('optimization', 0):.1f}</td><td>{m['evaluations']}</td>"
              f"<td>{html.escape(str(m['optimizer']))}</td></tr></table>")
    photos = "".join(f'<figure><img src="{f}" width="800"><figcaption>photo {seq}: thin = '
                     f'segmented curves (grey: not used), thick = the 3D wires projected '
                     f'back</figcaption></figure>' for seq, f in files)
    warn = "".join(f"<li>{html.escape(w)}</li>" for w in rec.warnings) or "<li>none</li>"
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>wirescan report</title>
<style>body{{font-family:sans-serif;max-width:1000px;margin:auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right}}figure{{margin:10px 0}}</style>
</head><body><h1>wirescan report</h1>
<p>Log <code>{html.escape(rec.log_path)}</code>: {rec.photos_total} photos,
{len(rec.wires)} wire(s) reconstructed. Frame: <code>enu</code> at
{html.escape(json.dumps(reconstruction['origin']))}. Times (s): {html.escape(json.dumps(sec))}.</p>
<h2>Wires</h2><table><tr><th>wire</th><th>photos</th><th>plane offset (m)</th><th>sag (m)</th>
<th>catenary a (m)</th><th>residual (px)</th><th>lowest point z (m)</th></tr>{rows}</table>
<h2>Optimisation (the paper's Table I)</h2>{table1}
<h2>Warnings</h2><ul>{warn}</ul>
<h2>Views</h2>{_views(rec)}
<h2>Sag profiles</h2>{_sag_profiles(rec)}
<h2>Photos</h2>{photos}
<h2>Configuration</h2><pre>{html.escape(json.dumps(rec.config.to_json(), indent=1))}</pre>
</body></html>"""
    path = out / "report.html"
    path.write_text(page)
    return path
