"""Compare saqa's metric values (written by `crates/saqa-tools/src/bin/crosscheck_dump.rs`)
with the references: shapely for rotated-box IoU, pycocoevalcap for BLEU,
ROUGE-L and CIDEr-D, and an independent implementation of the planning rules
of the planning rules (docs/src/evaluation.md) with OpenCV's fillPoly as the rasteriser.

Usage: python crosscheck.py DUMP.json   (exit 1 on any disagreement)
"""

import json
import math
import sys

import cv2
import numpy as np
from pycocoevalcap.bleu.bleu import Bleu
from pycocoevalcap.cider.cider import Cider
from pycocoevalcap.rouge.rouge import Rouge
from shapely.geometry import Polygon

failures = []


def check(name, ours, ref, tol):
    if not (abs(ours - ref) <= tol):
        failures.append(f"{name}: saqa {ours!r} vs reference {ref!r}")


def rect(b):
    x, y, l, w, yaw = b
    c, s = math.cos(yaw), math.sin(yaw)
    return Polygon([(x + c * dx - s * dy, y + s * dx + c * dy) for dx, dy in [(l / 2, w / 2), (-l / 2, w / 2), (-l / 2, -w / 2), (l / 2, -w / 2)]])


def iou_cases(cases):
    for i, c in enumerate(cases):
        a, b = rect(c["a"]), rect(c["b"])
        inter = a.intersection(b).area
        ref = inter / (a.area + b.area - inter)
        check(f"iou[{i}]", c["saqa"], ref, 1e-9)
    print(f"IoU: {len(cases)} cases against shapely")


def language(d):
    gts = {i: refs for i, refs in enumerate(d["refs"])}
    res = {i: [h] for i, h in enumerate(d["hyps"])}
    bleu, _ = Bleu(4).compute_score(gts, res, verbose=0)
    for k in range(4):
        check(f"bleu_{k + 1}", d["bleu"][k], bleu[k], 1e-9)
    rouge, _ = Rouge().compute_score(gts, res)
    check("rouge_l", d["rouge_l"], rouge, 1e-9)
    cider, per_item = Cider().compute_score(gts, res)
    check("cider", d["cider"], cider, 1e-9)
    for i, (o, r) in enumerate(zip(d["cider_per_item"], per_item)):
        check(f"cider[{i}]", o, r, 1e-9)
    print(f"language: {len(res)} items against pycocoevalcap (BLEU {bleu[3]:.6f}, ROUGE-L {rouge:.6f}, CIDEr {cider:.6f})")


# --- planning, written from docs/src/evaluation.md -------------------------------------------------
DX = float(np.float32(0.1))
BX = float(np.float32(-49.95))


def cell(v):
    return int(np.round((v - BX + DX / 2) / DX))  # numpy rounds half to even


def box_poly(x, y, l, w, yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    pts = [(x + c * dx - s * dy, y + s * dx + c * dy) for dx, dy in [(l / 2, w / 2), (l / 2, -w / 2), (-l / 2, -w / 2), (-l / 2, w / 2)]]
    return np.array([[cell(px), cell(py)] for px, py in pts], dtype=np.int32)


EGO_CELLS = np.array([[ix - 499.5, iy - 499.5] for ix in range(494, 535) for iy in range(491, 509)])


def hits(traj, grids):
    out = []
    prev = (0.0, 0.0)
    for k in range(6):
        p = traj[k]
        d = (p[0] - prev[0], p[1] - prev[1])
        heading = 0.0 if math.hypot(*d) < 1.0 else math.atan2(d[1], d[0])
        prev = p
        c, s = float(np.float32(math.cos(heading))), float(np.float32(math.sin(heading)))
        rx = np.round(c * EGO_CELLS[:, 0] - s * EGO_CELLS[:, 1] + 499.5) + p[0] / DX
        ry = np.round(s * EGO_CELLS[:, 0] + c * EGO_CELLS[:, 1] + 499.5) + p[1] / DX
        col = np.clip(np.trunc(rx).astype(np.int64), 0, 999)
        row = np.clip(np.trunc(ry).astype(np.int64), 0, 999)
        out.append(bool(grids[k][row, col].any()))
    return out


def footprint_leaves(drivable, p, heading):
    foot = np.zeros((1000, 1000), np.uint8)
    cv2.fillPoly(foot, [box_poly(p[0] + 1.485793, p[1], 4.08, 1.85, heading)], 1)
    return bool(np.logical_and(foot == 1, drivable == 0).any())


def planning(samples):
    for i, smp in enumerate(samples):
        gt, pred = smp["gt"], smp["pred"]
        errs = [math.hypot(p[0] - g[0], p[1] - g[1]) for p, g in zip(pred, gt["gt_trajectory"])]
        for t, n in enumerate([2, 4, 6]):
            check(f"planning[{i}].l2[{t}]", smp["l2"][t], sum(errs[:n]) / n, 1e-12)
        grids = []
        for boxes in gt["obstacles"]:
            g = np.zeros((1000, 1000), np.uint8)
            for b in boxes:
                cv2.fillPoly(g, [box_poly(*b)], 1)
            grids.append(g)
        ph, gh = hits(pred, grids), hits(gt["gt_trajectory"], grids)
        coll = [any(ph[k] and not gh[k] for k in range(n)) for n in [2, 4, 6]]
        if coll != smp["collision"]:
            failures.append(f"planning[{i}].collision: saqa {smp['collision']} vs reference {coll}")
        drivable = np.zeros((1000, 1000), np.uint8)
        for poly in gt["drivable"]:
            cv2.fillPoly(drivable, [np.array([[cell(x), cell(y)] for x, y in poly["exterior"]], np.int32)], 1)
        for poly in gt["drivable"]:
            for h in poly["holes"]:
                cv2.fillPoly(drivable, [np.array([[cell(x), cell(y)] for x, y in h], np.int32)], 0)
        rec_out = footprint_leaves(drivable, (0.0, 0.0), 0.0)
        out = []
        prev = (0.0, 0.0)
        for p in pred:
            out.append(footprint_leaves(drivable, p, math.atan2(p[1] - prev[1], p[0] - prev[0])))
            prev = p
        inter = [(not rec_out) and any(out[:n]) for n in [2, 4, 6]]
        if inter != smp["intersection"]:
            failures.append(f"planning[{i}].intersection: saqa {smp['intersection']} vs reference {inter}")
    print(f"planning: {len(samples)} samples against an independent implementation (OpenCV fillPoly)")


def e2e_planning(samples):
    """The VAD family's and UniAD's collision tests, written from their published code
    (VAD's metric_stp3.py, UniAD's planning_metrics.py and occflow_label.py) with OpenCV
    and skimage, on saqa's trajectories and obstacles turned into their LiDAR frame."""
    from skimage.draw import polygon as sk_polygon

    bx, dx = np.float32(-49.75), np.float32(0.5)
    H, W = 4.084, 1.85
    pts = np.array([[-H / 2.0 + 0.5, W / 2.0], [H / 2.0 + 0.5, W / 2.0], [H / 2.0 + 0.5, -W / 2.0], [-H / 2.0 + 0.5, -W / 2.0]])
    pts = (pts - bx) / dx
    pts[:, [0, 1]] = pts[:, [1, 0]]
    rr, cc = sk_polygon(pts[:, 1], pts[:, 0])
    rc = np.concatenate([rr[:, None], cc[:, None]], axis=-1)

    def lidar(p):  # saqa (x forward, y left) -> their (x right, y forward)
        return (-p[1], p[0])

    for i, smp in enumerate(samples):
        gt = smp["gt"]
        for code in ("vad", "uniad"):
            seg = np.zeros((6, 200, 200))
            for t, boxes in enumerate(gt["obstacles"]):
                for x, y, l, w, yaw in boxes:
                    c, s = math.cos(yaw), math.sin(yaw)
                    corners = np.array([lidar((x + c * a - s * b, y + s * a + c * b)) for a, b in [(l / 2, w / 2), (-l / 2, w / 2), (-l / 2, -w / 2), (l / 2, -w / 2)]])
                    if code == "vad":  # lidar2cv_rot flips y
                        corners = corners * np.array([1.0, -1.0])
                    poly = np.round((corners - (-49.75) + 0.5 / 2.0) / 0.5).astype(np.int32)
                    cv2.fillPoly(seg[t], [poly], 1.0)

            def single(traj):
                t_ = traj[:, None, :].copy()
                t_[:, :, [0, 1]] = t_[:, :, [1, 0]]
                t_ = t_ / dx
                t_ = t_ + rc
                r = (200 - t_[:, :, 0]).astype(np.int32) if code == "vad" else t_[:, :, 0].astype(np.int32)
                r = np.clip(r, 0, 199)
                col = np.clip(t_[:, :, 1].astype(np.int32), 0, 199)
                return np.array([bool(np.any(seg[t, r[t], col[t]])) for t in range(6)])

            g = np.array([lidar(p) for p in gt["gt_trajectory"]], np.float32)
            p = np.array([lidar(q) for q in smp["pred"]], np.float32)
            gt_box = single(g)
            box = single(p) & ~gt_box
            xx, yy = p[:, 0], p[:, 1]
            if code == "vad":
                rows, cols = ((-bx / 2 - yy) / dx).astype(np.int64), ((-bx / 2 + xx) / dx).astype(np.int64)
            else:
                rows, cols = ((yy - bx) / dx).astype(np.int64), ((xx - bx) / dx).astype(np.int64)
            inside = (rows >= 0) & (rows < 200) & (cols >= 0) & (cols < 200) & ~gt_box
            point = [bool(inside[t] and seg[t, rows[t], cols[t]]) for t in range(6)]
            for name, ref in ((f"{code}_box", list(box)), (f"{code}_point", point)):
                if smp["e2e"][name] != [bool(v) for v in ref]:
                    failures.append(f"planning[{i}].{name}: saqa {smp['e2e'][name]} vs reference {ref}")
    print(f"e2e planning: {len(samples)} samples against VAD's and UniAD's collision tests (OpenCV, skimage)")


def rasters(cases):
    for i, c in enumerate(cases):
        g = np.zeros((1000, 1000), np.uint8)
        ring = np.array(c["ring"], np.int64)
        if c["line"]:
            cv2.line(g, tuple(int(v) for v in ring[0]), tuple(int(v) for v in ring[1]), 1, 1, cv2.LINE_8)
        else:
            cv2.fillPoly(g, [ring.astype(np.int32)], 1, cv2.LINE_8)
        idx = np.flatnonzero(g).astype(np.uint64)
        ref = (len(idx), int(idx.sum()), int((idx * idx).sum()) % (1 << 64))
        ours = (c["count"], c["sum"], c["sumsq"])
        if ours != ref:
            failures.append(f"raster[{i}] ({'line' if c['line'] else 'polygon'} {c['ring']}): saqa {ours} vs OpenCV {ref}")
    print(f"rasters: {len(cases)} polygons and lines against OpenCV")


def unions(cases):
    from shapely.geometry import MultiPolygon, Polygon
    from shapely.ops import unary_union

    for i, c in enumerate(cases):
        ref = unary_union([Polygon(p["exterior"], p["holes"]) for p in c["polygons"]])
        ours = MultiPolygon([Polygon(p["exterior"], p["holes"]) for p in c["union"]])
        if not ours.is_valid:
            failures.append(f"union[{i}]: saqa's union is not a valid multipolygon")
            continue
        parts = list(getattr(ref, "geoms", [ref]))
        holes = sum(len(p.interiors) for p in parts)
        if (len(c["union"]), sum(len(p["holes"]) for p in c["union"])) != (len(parts), holes):
            failures.append(
                f"union[{i}]: saqa {len(c['union'])} polygons / {sum(len(p['holes']) for p in c['union'])} holes"
                f" vs shapely {len(parts)} / {holes}"
            )
        # Crossing vertices come from geo's integer-grid overlay (~1e-9 of the extent).
        check(f"union[{i}].area", ours.area, ref.area, 1e-8 * max(1.0, ref.area))
        kept = {tuple(v) for p in c["polygons"] for r in [p["exterior"], *p["holes"]] for v in r}
        ref_kept = {v for g in parts for r in [g.exterior, *g.interiors] for v in r.coords if v in kept}
        our_kept = {tuple(v) for p in c["union"] for r in [p["exterior"], *p["holes"]] for v in r if tuple(v) in kept}
        # geo drops input vertices where the outline runs straight on; they must lie on saqa's outline.
        from shapely.geometry import Point
        extent = max(max(abs(x) for x in b) for b in [ref.bounds])
        off = [v for v in ref_kept - our_kept if ours.boundary.distance(Point(v)) > 1e-8 * extent]
        if off:
            failures.append(f"union[{i}]: input vertices on shapely's outline, off saqa's: {sorted(off)[:3]}")
        check(f"union[{i}].symmetric_difference", ours.symmetric_difference(ref).area, 0.0, 1e-7 * max(1.0, ref.area))
    print(f"unions: {len(cases)} polygon sets against shapely unary_union")


def main():
    d = json.load(open(sys.argv[1]))
    unions(d["unions"])
    rasters(d["rasters"])
    iou_cases(d["iou"])
    language(d["language"])
    planning(d["planning"])
    e2e_planning(d["planning"])
    if failures:
        print(f"{len(failures)} disagreements:")
        for f in failures[:50]:
            print("  " + f)
        sys.exit(1)
    print("crosscheck: all values agree")


if __name__ == "__main__":
    main()
