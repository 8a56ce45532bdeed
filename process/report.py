"""``OUT/report.html``: what a person reads after ``wirescan process``.

One self-contained file (photos embedded as base64 JPEG, plots as inline SVG
with axes and units; ``--report-assets`` puts the photos in
``OUT/report-assets/`` instead), written by every run, also one that ends in
an error: then it says which stages ran, the SfM summary, the segmentation
overlays, every warning and the error in words.
"""

from __future__ import annotations

import base64
import html
import math
from dataclasses import fields, is_dataclass
from pathlib import Path

import cv2
import numpy as np

from capture.errors import WirescanError
from capture.flightlog import FlightLog

from .run_record import RunRecord

PALETTE = ["#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4", "#f032e6",
           "#bfef45", "#9a6324", "#800000"]
STAGES = ("segmentation", "sfm", "association", "optimization")
STAGE_NAMES = {"segmentation": "wire segmentation", "sfm": "Structure from Motion",
               "association": "which curve is which wire", "optimization": "the minimisation"}
PHOTO_WIDTH_PX = 1200  # embedded photos: enough to see a wire, ~150-300 kB each


def _bgr(hex_colour: str) -> tuple[int, int, int]:
    v = int(hex_colour[1:], 16)
    return (v & 255, (v >> 8) & 255, v >> 16)


def _e(x) -> str:
    return html.escape(str(x))


# -- photos ---------------------------------------------------------------------------------
def overlay_images(log_path: str, segs: dict, rec=None, max_width: int = PHOTO_WIDTH_PX
                   ) -> list[tuple[int, bytes]]:
    """(seq, JPEG) per segmented photo: thin = segmented curves (grey if not used), thick =
    the 3D wires projected back through the refined camera (when there are any)."""
    assigned: dict = {}
    if rec is not None and rec.problem is not None:
        wire_of_track = {wr.track: wi for wi, wr in enumerate(rec.wires)}
        assigned = {(cv.seq, cv.wire2d_id): wire_of_track.get(ti)
                    for ti, t in enumerate(rec.problem.tracks) for cv in t.curves}
    out = []
    for photo in FlightLog.open(log_path).iter_photos():
        if photo.seq not in segs:
            continue
        img = photo.decode()
        scale = min(1.0, max_width / img.shape[1])
        if scale < 1:
            img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        for w in segs[photo.seq].wires:
            ti = assigned.get((photo.seq, w.id))
            colour = (160, 160, 160) if ti is None else _bgr(PALETTE[ti % len(PALETTE)])
            pts = np.round(w.points_px * scale * 16).astype(np.int32)
            cv2.polylines(img, [pts], False, colour, 1, cv2.LINE_AA, shift=4)
        if rec is not None and rec.problem is not None and photo.seq in rec.problem.cam_index:
            pose = rec.solution.state.pose(rec.problem.cam_index[photo.seq])
            for wi, wr in enumerate(rec.wires):
                uv, front = rec.camera.project(pose, wr.points_enu)
                ok = front & rec.camera.in_image(np.nan_to_num(uv, nan=-1e9), margin=50)
                if ok.sum() < 2:
                    continue
                pts = np.round(uv[ok] * scale * 16).astype(np.int32)
                col = _bgr(PALETTE[wi % len(PALETTE)])
                cv2.polylines(img, [pts], False, col, 3, cv2.LINE_AA, shift=4)
                x, y = uv[ok][len(pts) // 2] * scale
                cv2.putText(img, f"wire {wi}", (int(x) + 6, int(y) - 8),
                            cv2.FONT_HERSHEY_SIMPLEX, 0.6, col, 2, cv2.LINE_AA)
        out.append((photo.seq, cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 82])[1]
                    .tobytes()))
    return out


def _photos_html(images: list[tuple[int, bytes]], out: Path, assets: bool, with_3d: bool
                 ) -> str:
    parts = []
    folder = out / "report-assets"
    if assets:
        folder.mkdir(parents=True, exist_ok=True)
    for seq, jpg in images:
        if assets:
            name = f"photo_{seq:04d}.jpg"
            (folder / name).write_bytes(jpg)
            src = f"report-assets/{name}"
        else:
            src = "data:image/jpeg;base64," + base64.b64encode(jpg).decode()
        cap = ("thin = segmented curves (grey: not used), thick = the 3D wires projected back"
               if with_3d else "the segmented curves")
        parts.append(f'<figure><img src="{src}" alt="photo {seq}" style="max-width:100%">'
                     f'<figcaption>photo {seq}: {cap}</figcaption></figure>')
    return "".join(parts) or "<p>No photo was segmented.</p>"


# -- plots ----------------------------------------------------------------------------------
def nice_ticks(lo: float, hi: float, n: int = 6) -> list[float]:
    """Round tick values (1, 2, 5 x 10^k steps) covering [lo, hi]."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo]
    raw = (hi - lo) / max(n - 1, 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    first = math.ceil(lo / step) * step
    return [round(first + k * step, 10) for k in range(int((hi - first) / step + 1e-9) + 1)]


class Plot:
    """An SVG plot with axes, ticks, units and (optionally) equal scales."""

    def __init__(self, xs, ys, xlabel: str, ylabel: str, w: int = 720, h: int = 360,
                 equal: bool = False) -> None:
        xs, ys = np.asarray(xs, float), np.asarray(ys, float)
        xs, ys = xs[np.isfinite(xs)], ys[np.isfinite(ys)]
        x0, x1 = (float(xs.min()), float(xs.max())) if len(xs) else (0.0, 1.0)
        y0, y1 = (float(ys.min()), float(ys.max())) if len(ys) else (0.0, 1.0)
        if x1 - x0 < 1e-6:
            x0, x1 = x0 - 0.5, x1 + 0.5
        if y1 - y0 < 1e-6:
            y0, y1 = y0 - 0.5, y1 + 0.5
        px, py = 0.04 * (x1 - x0), 0.06 * (y1 - y0)
        self.x0, self.x1, self.y0, self.y1 = x0 - px, x1 + px, y0 - py, y1 + py
        self.w, self.h, self.ml, self.mr, self.mt, self.mb = w, h, 64, 16, 14, 46
        self.sx = (w - self.ml - self.mr) / (self.x1 - self.x0)
        self.sy = (h - self.mt - self.mb) / (self.y1 - self.y0)
        if equal:  # one metre is as long across as up: widen the smaller range
            s = min(self.sx, self.sy)
            cx, cy = 0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1)
            hx, hy = (w - self.ml - self.mr) / (2 * s), (h - self.mt - self.mb) / (2 * s)
            self.x0, self.x1, self.y0, self.y1 = cx - hx, cx + hx, cy - hy, cy + hy
            self.sx = self.sy = s
        self.xlabel, self.ylabel = xlabel, ylabel
        self.parts: list[str] = []
        self.legend: list[tuple[str, str]] = []

    def X(self, x):
        return self.ml + (np.asarray(x, float) - self.x0) * self.sx

    def Y(self, y):
        return self.h - self.mb - (np.asarray(y, float) - self.y0) * self.sy

    def line(self, x, y, colour: str, width: float = 2.0, dash: str = "",
             label: str | None = None) -> None:
        X, Y = self.X(x), self.Y(y)
        ok = np.isfinite(X) & np.isfinite(Y)
        pts = " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(X[ok], Y[ok]))
        d = f' stroke-dasharray="{dash}"' if dash else ""
        self.parts.append(f'<polyline points="{pts}" fill="none" stroke="{colour}" '
                          f'stroke-width="{width}"{d}/>')
        if label:
            self.legend.append((colour, label))

    def dots(self, x, y, colour: str, r: float = 1.5, label: str | None = None) -> None:
        X, Y = self.X(x), self.Y(y)
        self.parts.extend(f'<circle cx="{a:.1f}" cy="{b:.1f}" r="{r}" fill="{colour}"/>'
                          for a, b in zip(X, Y) if np.isfinite(a) and np.isfinite(b))
        if label:
            self.legend.append((colour, label))

    def band(self, x, lo, hi, colour: str, label: str | None = None) -> None:
        X, L, H = self.X(x), self.Y(lo), self.Y(hi)
        ok = np.isfinite(X) & np.isfinite(L) & np.isfinite(H)
        if ok.sum() < 2:
            return
        pts = " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(X[ok], H[ok]))
        pts += " " + " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(X[ok][::-1], L[ok][::-1]))
        self.parts.append(f'<polygon points="{pts}" fill="{colour}" fill-opacity="0.25" '
                          f'stroke="none"/>')
        if label:
            self.legend.append((colour, label))

    def text(self, x: float, y: float, s: str) -> None:
        self.parts.append(f'<text x="{float(self.X(x)):.1f}" y="{float(self.Y(y)):.1f}" '
                          f'font-size="11">{_e(s)}</text>')

    def render(self, caption: str) -> str:
        ax = []
        left, right = self.ml, self.w - self.mr
        top, bottom = self.mt, self.h - self.mb
        ax.append(f'<rect x="{left}" y="{top}" width="{right - left}" height="{bottom - top}" '
                  f'fill="#fcfcfc" stroke="#444"/>')
        for t in nice_ticks(self.x0, self.x1):
            x = float(self.X(t))
            ax.append(f'<line x1="{x:.1f}" y1="{top}" x2="{x:.1f}" y2="{bottom}" '
                      f'stroke="#e2e2e2"/><text x="{x:.1f}" y="{bottom + 15}" font-size="11" '
                      f'text-anchor="middle">{t:g}</text>')
        for t in nice_ticks(self.y0, self.y1):
            y = float(self.Y(t))
            ax.append(f'<line x1="{left}" y1="{y:.1f}" x2="{right}" y2="{y:.1f}" '
                      f'stroke="#e2e2e2"/><text x="{left - 5}" y="{y + 4:.1f}" font-size="11" '
                      f'text-anchor="end">{t:g}</text>')
        ax.append(f'<text x="{(left + right) / 2:.0f}" y="{self.h - 8}" font-size="12" '
                  f'text-anchor="middle">{_e(self.xlabel)}</text>')
        ax.append(f'<text x="14" y="{(top + bottom) / 2:.0f}" font-size="12" '
                  f'text-anchor="middle" transform="rotate(-90 14 {(top + bottom) / 2:.0f})">'
                  f'{_e(self.ylabel)}</text>')
        leg = "".join(f'<span style="color:{c}">&#9632;</span> {_e(t)} &nbsp; '
                      for c, t in self.legend)
        return (f'<figure><svg xmlns="http://www.w3.org/2000/svg" width="{self.w}" '
                f'height="{self.h}" viewBox="0 0 {self.w} {self.h}">'
                f'<clipPath id="c{id(self)}"><rect x="{left}" y="{top}" width="{right - left}" '
                f'height="{bottom - top}"/></clipPath>{"".join(ax)}'
                f'<g clip-path="url(#c{id(self)})">{"".join(self.parts)}</g></svg>'
                f'<figcaption>{_e(caption)}<br>{leg}</figcaption></figure>')


def _views(rec, a) -> str:
    st = rec.solution.state
    cams = st.c
    pts = rec.sfm_points if rec.sfm_points is not None else np.zeros((0, 3))
    wires = [w.points_enu for w in rec.wires]
    allw = np.vstack(wires + [cams])
    lo, hi = allw.min(axis=0) - 10, allw.max(axis=0) + 10
    near = pts[np.all((pts >= lo) & (pts <= hi), axis=1)] if len(pts) else pts
    near = near[:: max(1, len(near) // 3000)]
    top = Plot(allw[:, 0], allw[:, 1], "east (m, enu)", "north (m, enu)", equal=True, h=420)
    if len(near):
        top.dots(near[:, 0], near[:, 1], "#bbb", 1.0, "SfM points")
    top.dots(cams[:, 0], cams[:, 1], "#000", 3, "cameras")
    for i, w in enumerate(wires):
        ok = a.checks[i].ok
        top.line(w[:, 0], w[:, 1], PALETTE[i % len(PALETTE)] if ok else "#999",
                 2 if ok else 1, "" if ok else "5 3",
                 f"wire {i}" + ("" if ok else " (implausible)"))
    al = st.along
    side = Plot(np.r_[allw @ al], np.r_[allw[:, 2], near[:, 2] if len(near) else []],
                "along the line s (m)", "height z (m, enu)", h=320)
    if len(near):
        side.dots(near @ al, near[:, 2], "#bbb", 1.0, "SfM points")
    side.dots(cams @ al, cams[:, 2], "#000", 3, "cameras")
    for i, w in enumerate(wires):
        ok = a.checks[i].ok
        side.line(w @ al, w[:, 2], PALETTE[i % len(PALETTE)] if ok else "#999", 2 if ok else 1,
                  "" if ok else "5 3", f"wire {i}" + ("" if ok else " (implausible)"))
    return (top.render("Top view, equal scales.")
            + side.render("Side view along the line (heights exaggerated)."))


def _profiles(rec, a, threshold_m: float | None) -> str:
    out = []
    for i, w in enumerate(rec.wires):
        s = w.points_enu @ w.along
        z = w.points_enu[:, 2]
        ys = [z]
        per = a.clearance[i] if i < len(a.clearance) else []
        sfm = next((wc for wc in per if wc.surface == "SfM points"), None)
        if sfm is not None:
            ys.append(sfm.points_enu[:, 2] - np.nan_to_num(sfm.vertical_m, nan=0.0))
        p = Plot(np.r_[s], np.concatenate(ys), "along the wire s (m)", "height z (m, enu)",
                 h=300)
        p.dots(s, z, "#888", 1.5, "wire points")
        cap = f"Wire {i}: "
        if w.catenary is not None:
            s1, s2 = w.s_range
            grid = np.linspace(s1, s2, 200)
            zc = w.catenary.z(grid)
            unc = a.checks[i].uncertainty
            p.line(grid, zc, PALETTE[i % len(PALETTE)], 2, label="catenary")
            p.line([s1, s2], w.catenary.z(np.array([s1, s2])), "#000", 1, "4 3", "chord")
            sig = "" if unc is None or not np.isfinite(unc.sag_m) else f" ± {unc.sag_m:.3f}"
            cap += (f"catenary a = {w.catenary.a_m:,.0f} m, sag {w.sag_m:.3f}{sig} m over "
                    f"the {s2 - s1:.1f} m seen, fit rms {w.rms_m:.3f} m.")
        else:
            cap += "no catenary fits its points."
        for wc in per:
            ground = wc.points_enu[:, 2] - wc.vertical_m
            colour = "#2a7" if wc.surface == "SfM points" else "#a52"
            p.dots(wc.s_m, ground, colour, 1.8, f"highest point under it ({wc.surface})")
            if threshold_m is not None:
                p.line(wc.s_m, ground + threshold_m, "#d00", 1, "6 3",
                       f"{threshold_m:g} m clearance above the {wc.surface}")
        out.append(p.render(cap))
        for wc in per:
            if not np.isfinite(wc.vertical_m).any():
                continue
            q = Plot(wc.s_m, np.r_[wc.vertical_m - wc.sigma_m, wc.vertical_m + wc.sigma_m,
                                   [threshold_m] if threshold_m is not None else []],
                     "along the wire s (m)", "clearance (m)", h=240)
            q.band(wc.s_m, wc.vertical_m - np.nan_to_num(wc.sigma_m),
                   wc.vertical_m + np.nan_to_num(wc.sigma_m), "#4363d8", "± 1 sigma")
            q.line(wc.s_m, wc.vertical_m, "#4363d8", 2, label="vertical clearance")
            if threshold_m is not None:
                q.line([wc.s_m[0], wc.s_m[-1]], [threshold_m] * 2, "#d00", 1.5, "6 3",
                       f"threshold {threshold_m:g} m")
            mv = wc.min_vertical_m
            q_cap = (f"Wire {i}: vertical clearance to the {wc.surface}, metre by metre "
                     f"(gaps: nothing seen under it); minimum {mv:.2f} m.")
            out.append(q.render(q_cap))
    return "".join(out)


# -- words ----------------------------------------------------------------------------------
CONFIG_WORDS = {
    "solver": "solver: {v} ('fast' = sparse robust least squares with the pose priors, "
              "'paper' = the paper's objective under NEWUOA)",
    "planes": "planes: {v} (None: one vertical plane per wire)",
    "refine_cameras": "cameras refined with the wires: {v} ('auto': where SfM gave them)",
    "min_wire_height_m": "curves lower than {v} m over the ground are taken for fences or kerbs",
    "max_azimuth_spread_deg": "a wire running more than {v}° off the others is left out",
    "max_wire_residual_px": "a wire no catenary fits within {v} px is left out",
    "min_photos_per_wire": "a wire must be seen in at least {v} photos",
    "stray_curve_px": "a curve more than {v} px off its wire's fit is left out of it",
    "max_points": "at most {v} SfM points take part in refining the cameras",
}


def _humanise(name: str) -> str:
    return name.replace("_px", " (px)").replace("_m", " (m)").replace("_deg", " (°)") \
        .replace("_", " ")


def config_words(cfg, extra: dict[str, str] | None = None) -> str:
    """The configuration as sentences for the top-level settings and a two-column
    table of the stages' settings (never raw JSON)."""
    items, rows = [], []
    for f in fields(cfg):
        v = getattr(cfg, f.name)
        if is_dataclass(v):
            for g in fields(v):
                gv = getattr(v, g.name)
                if is_dataclass(gv):
                    for h in fields(gv):
                        rows.append((f"{f.name} / {g.name}", _humanise(h.name),
                                     getattr(gv, h.name)))
                else:
                    rows.append((f.name, _humanise(g.name), gv))
        elif f.name in CONFIG_WORDS:
            items.append(CONFIG_WORDS[f.name].format(v=v))
        else:
            items.append(f"{_humanise(f.name)}: {v}")
    for k, v in (extra or {}).items():
        items.append(f"{k}: {v}")
    table = "".join(f"<tr><td>{_e(s)}</td><td style='text-align:left'>{_e(n)}</td>"
                    f"<td style='text-align:left'>{_e(_value(v))}</td></tr>"
                    for s, n, v in rows)
    return (f"<ul>{''.join(f'<li>{_e(i)}</li>' for i in items)}</ul>"
            f"<details><summary>settings of each stage</summary><table><tr><th>stage</th>"
            f"<th>setting</th><th>value</th></tr>{table}</table></details>")


def _value(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (tuple, list)):
        return ", ".join(map(str, v))
    return "none" if v is None else str(v)


def _sfm_html(sfm: dict | None, ran: bool = False) -> str:
    if sfm is None:
        return ("<p>Structure from Motion ran; its summary was not recorded.</p>" if ran
                else "<p>Structure from Motion did not run.</p>")
    if "failed" in sfm:
        return f"<p><b>Structure from Motion failed:</b> {_e(sfm['failed'])}</p>"
    left = "".join(f"<li>photo {k}: {_e(v)}</li>" for k, v in sfm["left_out"].items())
    return (f"<p>{sfm['registered']} of {sfm['total']} photos registered, {sfm['points']} "
            f"points, mean reprojection error {sfm['reprojection_px']:.2f} px; the model "
            f"{'was' if sfm['geo_referenced'] else 'was NOT'} brought into enu by the pose "
            f"priors.</p>" + (f"<p>Photos left out:</p><ul>{left}</ul>" if left else
                              "<p>No photo was left out.</p>"))


def _gcp_html(gcp: dict | None) -> str:
    """Each ground control point's residual (control) or error (check) with the refined
    cameras, metres east/north/up, and the similarity that brought the model onto them."""
    if not gcp:
        return ""
    rows = "".join(
        f"<tr><td>{_e(r['name'])}</td><td>{'check' if r['check'] else 'control'}</td>"
        f"<td>{r['photos']}</td>"
        + ("<td colspan=4>not triangulated</td>" if r["error_m"] is None else
           f"<td>{r['error_m']:.3f}</td>"
           + "".join(f"<td>{v:+.3f}</td>" for v in r["error_enu_m"]))
        + "</tr>" for r in gcp.get("points", []))
    t = gcp.get("transform") or {}

    def rms(v):
        return "-" if v is None else f"{v:.3f} m"

    return ("<h2>Ground control points</h2><table><tr><th>point</th><th>kind</th>"
            "<th>photos</th><th>|error| (m)</th><th>e (m)</th><th>n (m)</th><th>u (m)</th>"
            f"</tr>{rows}</table><p>Control points: {gcp.get('control_points', 0)}, residual "
            f"rms {rms(gcp.get('control_rms_m'))}; check points (measured, not fitted): "
            f"{gcp.get('check_points', 0)}, rms {rms(gcp.get('check_rms_m'))}, worst "
            f"{rms(gcp.get('check_max_m'))}."
            + (f" The model was moved onto them by a similarity: scale {t['scale']:.5f}, "
               f"rotation {t['rotation_deg']:.3f}°, shift "
               f"{', '.join(f'{v:+.2f}' for v in t['translation_m'])} m (e, n, u)."
               if t else "") + "</p>")


def _stages_html(seconds: dict, failed: bool) -> str:
    rows = []
    reached = True
    for k in STAGES:
        if k in seconds:
            rows.append(f"<tr><td style='text-align:left'>{STAGE_NAMES[k]}</td><td>ran</td>"
                        f"<td>{seconds[k]:.1f}</td></tr>")
        elif reached and failed:
            rows.append(f"<tr><td style='text-align:left'>{STAGE_NAMES[k]}</td><td><b>the run "
                        f"stopped here (see the error above)</b></td><td></td></tr>")
            reached = False
        else:
            rows.append(f"<tr><td style='text-align:left'>{STAGE_NAMES[k]}</td>"
                        f"<td>not reached</td><td></td></tr>")
    return ("<table><tr><th>stage</th><th>status</th><th>seconds</th></tr>"
            + "".join(rows) + "</table>")


def _wire_rows(data: dict, key: str) -> str:
    rows = []
    for w in data.get(key, []):
        c = w["catenary"] or {}
        low = w.get("lowest_point") or {}
        sag = "" if not c else f"{c['sag_m']:.3f}"
        sig = "" if not c or c.get("sag_sigma_m") is None else f" ± {c['sag_sigma_m']:.3f}"
        cl = [x for x in w.get("clearance", []) if x.get("min_vertical_m") is not None]
        clear = "; ".join(f"{x['min_vertical_m']:.2f} ± {x['min_sigma_m']:.2f} ({_e(x['surface'])})"
                          for x in cl) or "nothing seen under it"
        unc = w.get("uncertainty") or {}
        lowsig = unc.get("lowest_point_sigma_m")
        msl = low.get("height_msl_m")
        agl = low.get("above_ground_m")
        reasons = "; ".join(w["plausibility"]["reasons"]) if key == "doubtful_wires" else ""
        rows.append(
            f"<tr><td>{w['id']}</td><td>{len(w['support_images'])}</td><td>{sag}{sig}</td>"
            f"<td>{'' if not c else format(c['a_m'], ',.0f')}</td>"
            f"<td>{'' if msl is None else f'{msl:.2f}'}</td>"
            f"<td>{'' if agl is None else f'{agl:.2f}'}"
            f"{'' if lowsig is None else f' ± {lowsig:.3f}'}</td><td>{clear}</td>"
            f"<td>{'' if w['residual_px'] is None else w['residual_px']}</td>"
            + (f"<td style='text-align:left'>{_e(reasons)}</td>" if reasons else "") + "</tr>")
    return "".join(rows)


def _wires_html(data: dict) -> str:
    head = ("<tr><th>wire</th><th>photos</th><th>sag ± 1 sigma (m)</th><th>catenary a (m)"
            "</th><th>lowest point above MSL (m)</th><th>lowest point above ground (m)</th>"
            "<th>clearance minimum (m)</th><th>residual (px)</th>")
    good = _wire_rows(data, "wires")
    bad = _wire_rows(data, "doubtful_wires")
    out = (f"<table>{head}</tr>{good}</table>" if good else
           "<p>No plausible wire was reconstructed.</p>")
    if bad:
        out += ("<h3>Implausible wires (kept apart: not in the wires above, the GeoJSON or "
                f"the KML's wire folder)</h3><table>{head}<th>why</th></tr>{bad}</table>")
    out += ("<p>± : one sigma from the catenary fit's covariance (its Jacobian, the "
            "residual spread of the wire's points): the fit's own statistical uncertainty; "
            "a systematic error of the cameras or their geo-reference is not in it. Above "
            "ground: over the 10th percentile of "
            "the SfM points within 15 m. Clearance: over the highest surface point within 2 m "
            "horizontally. " + _supports_words(data.get("line")) + "</p>")
    return out


def _supports_words(line: dict | None) -> str:
    """What the span-vs-supports check (process/supports.py) could rest on, in words."""
    n = len(line["supports"]) if line else 0
    if not n:
        return ("No support (tower, pole) was found, so the spans are not checked "
                "against the supports.")
    return (f"The spans are checked against {n} support(s) found where wire ends meet or "
            "over a rising column of surface points.")


PAGE = """<!doctype html><html lang="en"><head><meta charset="utf-8">
<title>wirescan report</title><link rel="icon" href="data:,">
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto;padding:0 10px}}
table{{border-collapse:collapse;margin:6px 0}}td,th{{border:1px solid #ccc;padding:3px 8px;
text-align:right}}figure{{margin:12px 0}}.error{{background:#fdd;border:1px solid #c00;
padding:8px}}.ok{{background:#dfd;border:1px solid #090;padding:8px}}</style>
</head><body><h1>wirescan report</h1>{body}</body></html>"""


def _page(body: str) -> str:
    return PAGE.format(body=body)


def _header(log_path: str, photos_total, status: str, ok: bool) -> str:
    return (f"<p>Flight log <code>{_e(log_path)}</code>, {photos_total or 0} photos.</p>"
            f"<p class=\"{'ok' if ok else 'error'}\">{status}</p>")


def write_report(out: Path, rec, reconstruction: dict, assessment=None,
                 record: RunRecord | None = None, opts=None) -> Path:
    """The report of a run that produced a reconstruction."""
    from .outputs import OutputOptions, assess

    opts = opts or OutputOptions()
    out.mkdir(parents=True, exist_ok=True)
    a = assessment or assess(rec, opts)
    data = reconstruction
    n_ok, n_bad = len(data["wires"]), len(data.get("doubtful_wires", []))
    status = (f"{n_ok} wire(s) reconstructed" + (f", {n_bad} more found implausible and kept "
                                                  f"apart" if n_bad else "") + ".")
    geo = data.get("georeferencing")
    m = rec.metrics
    sec = m["seconds"]
    table1 = (f"<table><tr><th>#imgs</th><th>#pts</th><th>&epsilon;<sub>P</sub> in (px)</th>"
              f"<th>&epsilon;<sub>W</sub> in</th><th>&epsilon;<sub>P</sub> out (px)</th>"
              f"<th>&epsilon;<sub>W</sub> out</th><th>time (s)</th><th>evaluations</th>"
              f"<th>optimizer</th></tr><tr><td>{len(rec.problem.seqs)}</td>"
              f"<td>{rec.problem.points.n_points if rec.problem.points else 0}</td>"
              f"<td>{m['eps_P_initial_px']:.2f}</td><td>{m['eps_W_initial']:.2f}</td>"
              f"<td>{m['eps_P_final_px']:.2f}</td><td>{m['eps_W_final']:.2f}</td>"
              f"<td>{sec.get('optimization', 0):.1f}</td><td>{m['evaluations']}</td>"
              f"<td>{_e(m['optimizer'])}</td></tr></table>")
    o = data["origin"]
    where = ("<p>The log has no origin: local enu metres only.</p>" if o is None else
             f"<p>Frame: enu (east, north, up; metres) at {o['lat_deg']:.6f}° N, "
             f"{o['lon_deg']:.6f}° E, {o['alt_m']:.2f} m above mean sea level. Outputs: "
             f"{_e(a.georef.crs_text()) if a.georef else ''}.</p>")
    images = overlay_images(rec.log_path, rec.segs, rec)
    sfm = record.sfm if record is not None else None
    extra = {"output CRS": a.georef.crs_text() if a.georef else "local enu",
             "clearance threshold": "none" if opts.clearance_min_m is None
             else f"{opts.clearance_min_m:g} m",
             "user surface": str(opts.ground_las) if opts.ground_las else "none"}
    body = (_header(rec.log_path, rec.photos_total, status, n_ok > 0) + where
            + "<h2>Stages</h2>" + _stages_html(sec, False)
            + "<h2>Structure from Motion</h2>" + _sfm_html(sfm, "sfm" in sec)
            + _gcp_html(m.get("gcp"))
            + "<h2>Wires</h2>" + _wires_html(data)
            + "<h2>Warnings</h2>" + _warnings_html(data["warnings"])
            + "<h2>Views</h2>" + _views(rec, a)
            + "<h2>Sag profiles and clearance</h2>" + _profiles(rec, a, opts.clearance_min_m)
            + "<h2>Optimisation (the paper's Table I)</h2>" + table1
            + "<h2>Photos</h2>" + _photos_html(images, out, opts.report_assets, True)
            + "<h2>Configuration</h2>" + config_words(rec.config, extra)
            + ("" if geo is None else f"<p>Heights: {_e(geo['vertical_datum'])}.</p>"))
    path = out / "report.html"
    path.write_text(_page(body), encoding="utf-8")
    return path


def write_spans_report(out: Path, data: dict) -> Path:
    """report.html of a run in span jobs: the merged wires (the same table as one job's
    report), the spans with a link to each job's own report, the warnings deduplicated."""
    rows = []
    for s in data["spans"]:
        a = "start" if s["along_start_m"] is None else f"{s['along_start_m']:.0f} m"
        b = "end" if s["along_end_m"] is None else f"{s['along_end_m']:.0f} m"
        what = s.get("error", f"{len(s['wires'])} wire(s), "
                              f"{len(s['doubtful_wires'])} doubtful")
        rows.append(f"<tr><td>{s['index']}</td><td>{a} to {b}</td><td>{len(s['photos'])}"
                    f"</td><td style='text-align:left'>{_e(what)}</td>"
                    f"<td>{s['seconds']:.0f}</td><td><a href=\"{_e(s['report'])}\">"
                    "report</a></td></tr>")
    cuts = ", ".join(f"{c:.0f} m" for c in data["split"]["cuts_along_m"]) or "nowhere"
    n_ok, n_bad = len(data["wires"]), len(data.get("doubtful_wires", []))
    status = (f"{n_ok} wire(s) reconstructed in {len(data['spans'])} span job(s)"
              + (f", {n_bad} more found implausible and kept apart" if n_bad else "") + ".")
    geo = data.get("georeferencing")
    body = (_header(data["source"]["log"], data["source"].get("images_total"), status,
                    n_ok > 0)
            + f"<p>Cut along the flight path ({data['split']['path_length_m']:.0f} m) at "
              f"{cuts}; {data['metrics']['seconds']['total']:.0f} s on "
              f"{data['metrics']['workers']} worker(s).</p>"
            + "<h2>Span jobs</h2><table><tr><th>span</th><th>along the path</th>"
              "<th>photos</th><th>result</th><th>seconds</th><th></th></tr>"
            + "".join(rows) + "</table>"
            + "<h2>Wires (merged)</h2>" + _wires_html(data)
            + "<h2>Warnings</h2>" + _warnings_html(data["warnings"])
            + ("" if geo is None else f"<p>Heights: {_e(geo['vertical_datum'])}.</p>"))
    path = out / "report.html"
    path.write_text(_page(body), encoding="utf-8")
    return path


def _warnings_html(warnings: list[str]) -> str:
    from .outputs import dedupe

    items = dedupe(list(warnings))
    return "<ul>" + ("".join(f"<li>{_e(w)}</li>" for w in items) or "<li>none</li>") + "</ul>"


def write_failure_report(out: Path, record: RunRecord, error: BaseException, cfg=None,
                         report_assets: bool = False) -> Path:
    """The report of a run that ended in ``error``: what ran, what SfM gave, the overlays
    of the photos segmented so far, every warning, the error in words."""
    out.mkdir(parents=True, exist_ok=True)
    text = str(error) or type(error).__name__
    try:
        images = overlay_images(record.log_path, record.segs) if record.segs else []
    except (WirescanError, OSError, ValueError) as exc:  # the log may be what failed
        images = []
        record.warnings.append(f"the photos could not be read again for the report ({exc})")
    body = (_header(record.log_path, record.photos_total,
                    f"The run ended in an error: {_e(text)}", False)
            + "<h2>Stages</h2>" + _stages_html(record.seconds, True)
            + "<h2>Structure from Motion</h2>" + _sfm_html(record.sfm)
            + "<h2>Warnings</h2>" + _warnings_html(record.warnings)
            + "<h2>Segmented photos</h2>" + _photos_html(images, out, report_assets, False)
            + ("" if cfg is None else "<h2>Configuration</h2>" + config_words(cfg)))
    path = out / "report.html"
    path.write_text(_page(body), encoding="utf-8")
    return path
