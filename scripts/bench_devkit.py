"""nuscenes-devkit's side of scripts/bench-devkit.

Loads the tables once with NuScenes() (timed; peak memory from getrusage),
then on the samples saqa dumped (bench_tables boxes):
  - times the devkit's 2D-box path per sample: export_2d_annotations_as_json's
    get_2d_boxes for the six cameras (box to ego to camera, corners in front,
    view_points, post_process_coords with shapely), as the scripts researchers
    write do, and checks every box against saqa's (same set, 1e-6 px);
  - times an SP-02 generator written on the devkit (the candidates of
    docs/src/conventions.md: box >= 16 px a side, visibility >= 2, >= 1 lidar point, a
    detection class; one drawn; its 3D description in the ego frame) and
    checks its candidate count against saqa's for every sample.
Prints one JSON object.

Usage: bench_devkit.py DATAROOT VERSION SAQA_DUMP.json
       bench_devkit.py report RESULTS.jsonl SCALE   (the table scripts/bench-devkit prints)
"""

import json
import random
import resource
import sys
import time

import numpy as np
from pyquaternion import Quaternion
from shapely.geometry import MultiPoint, box as shapely_box

from nuscenes.nuscenes import NuScenes
from nuscenes.utils.geometry_utils import view_points

CAMERAS = ["CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT"]

# nuScenes detection classes (nuscenes.eval.detection.utils.category_to_detection_name).
DETECTION = {
    "vehicle.car": "car",
    "vehicle.truck": "truck",
    "vehicle.bus.bendy": "bus",
    "vehicle.bus.rigid": "bus",
    "vehicle.trailer": "trailer",
    "vehicle.construction": "construction_vehicle",
    "human.pedestrian.adult": "pedestrian",
    "human.pedestrian.child": "pedestrian",
    "human.pedestrian.construction_worker": "pedestrian",
    "human.pedestrian.police_officer": "pedestrian",
    "vehicle.motorcycle": "motorcycle",
    "vehicle.bicycle": "bicycle",
    "movable_object.trafficcone": "traffic_cone",
    "movable_object.barrier": "barrier",
}


def peak_rss_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def post_process_coords(corner_coords, imsize=(1600, 900)):
    """nuscenes-devkit export_2d_annotations_as_json.post_process_coords; a
    degenerate intersection (a line or point, which makes the devkit raise)
    counts as no box, as in saqa."""
    polygon_from_2d_box = MultiPoint(corner_coords).convex_hull
    img_canvas = shapely_box(0, 0, imsize[0], imsize[1])
    if not polygon_from_2d_box.intersects(img_canvas):
        return None
    img_intersection = polygon_from_2d_box.intersection(img_canvas)
    if not hasattr(img_intersection, "exterior") or img_intersection.area <= 0:
        return None
    coords = np.array([c for c in img_intersection.exterior.coords])
    return min(coords[:, 0]), min(coords[:, 1]), max(coords[:, 0]), max(coords[:, 1])


def get_2d_boxes(nusc, sample_data_token):
    """export_2d_annotations_as_json.get_2d_boxes, every visibility."""
    sd_rec = nusc.get("sample_data", sample_data_token)
    s_rec = nusc.get("sample", sd_rec["sample_token"])
    cs_rec = nusc.get("calibrated_sensor", sd_rec["calibrated_sensor_token"])
    pose_rec = nusc.get("ego_pose", sd_rec["ego_pose_token"])
    camera_intrinsic = np.array(cs_rec["camera_intrinsic"])
    imsize = (sd_rec["width"], sd_rec["height"])
    out = []
    for token in s_rec["anns"]:
        ann_rec = nusc.get("sample_annotation", token)
        box = nusc.get_box(token)
        box.translate(-np.array(pose_rec["translation"]))
        box.rotate(Quaternion(pose_rec["rotation"]).inverse)
        box.translate(-np.array(cs_rec["translation"]))
        box.rotate(Quaternion(cs_rec["rotation"]).inverse)
        corners_3d = box.corners()
        in_front = np.argwhere(corners_3d[2, :] > 0).flatten()
        corners_3d = corners_3d[:, in_front]
        corner_coords = view_points(corners_3d, camera_intrinsic, True).T[:, :2].tolist()
        final = post_process_coords(corner_coords, imsize)
        if final is not None:
            out.append((ann_rec, final))
    return out


def sp02(nusc, sample_token, rng):
    """An SP-02 pair from the devkit: candidates over the six cameras, one drawn,
    described in the ego frame of the LIDAR_TOP keyframe."""
    sample = nusc.get("sample", sample_token)
    candidates = []
    for cam in CAMERAS:
        for ann, (x1, y1, x2, y2) in get_2d_boxes(nusc, sample["data"][cam]):
            vis = ann["visibility_token"]
            cls = DETECTION.get(ann["category_name"])
            if (
                cls is not None
                and x2 - x1 >= 16
                and y2 - y1 >= 16
                and (vis == "" or int(vis) >= 2)
                and (ann["num_lidar_pts"] < 0 or ann["num_lidar_pts"] >= 1)
            ):
                candidates.append((ann["token"], cam, (x1, y1, x2, y2), cls))
    if not candidates:
        return 0, None
    candidates.sort()
    token, cam, (x1, y1, x2, y2), cls = candidates[rng.randrange(len(candidates))]
    lidar = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
    pose = nusc.get("ego_pose", lidar["ego_pose_token"])
    box = nusc.get_box(token)
    box.translate(-np.array(pose["translation"]))
    box.rotate(Quaternion(pose["rotation"]).inverse)
    w, l, h = box.wlh
    yaw = np.degrees(box.orientation.yaw_pitch_roll[0])
    question = f"Identify the object in <{cam}, {x1:.0f}, {y1:.0f}, {x2:.0f}, {y2:.0f}> and describe its 3D information."
    answer = (
        f"The object is a {cls} in the {cam}, location: ({box.center[0]:+.1f}, {box.center[1]:+.1f}), "
        f"length: {l:.1f}, width: {w:.1f}, height: {h:.1f}, angles in degree: {yaw:+.1f}."
    )
    return len(candidates), (question, answer)


def report(results_path, scale):
    """Print the side-by-side table from the benchmark's JSON lines; exit 1 on a mismatch."""
    rows = [json.loads(line) for line in open(results_path) if line.strip()]
    by = {r.get("mode", "devkit"): r for r in rows}
    dk = next(r for r in rows if "load_seconds" in r)
    cold, warm, boxes = by["cold"], by["warm"], by["boxes"]
    split = by["train split"]
    sp02, eight = by["generate SP-02"], by["generate all eight"]
    n = split["samples"]
    dk_sp02 = dk["sp02_seconds_per_sample"] * n
    print(f"trainval-scale world (scale {scale}): {cold['samples']} samples, "
          f"{cold['sample_annotation']} annotations, {cold['sample_data']} sample_data; train split {n} samples")
    print()
    print("| | nuscenes-devkit | saqa | saqa faster / smaller |")
    print("|---|---|---|---|")
    print(f"| load tables, cold (s) | {dk['load_seconds']:.1f} | {cold['seconds']:.2f} | {dk['load_seconds'] / cold['seconds']:.1f}x |")
    print(f"| load tables, warm cache (s) | {dk['load_seconds']:.1f} | {warm['seconds']:.2f} | {dk['load_seconds'] / warm['seconds']:.0f}x |")
    print(f"| peak memory of the load, cold (MiB) | {dk['load_peak_rss_mib']:.0f} | {cold['peak_rss_mib']:.0f} | {dk['load_peak_rss_mib'] / cold['peak_rss_mib']:.1f}x |")
    print(f"| peak memory of the load, warm (MiB) | {dk['load_peak_rss_mib']:.0f} | {warm['peak_rss_mib']:.0f} | {dk['load_peak_rss_mib'] / warm['peak_rss_mib']:.1f}x |")
    print(f"| 2D boxes, six cameras, per sample, 1 thread (ms) | {1e3 * dk['boxes_seconds_per_sample']:.1f} | {1e3 * boxes['seconds_per_sample']:.3f} | {dk['boxes_seconds_per_sample'] / boxes['seconds_per_sample']:.0f}x |")
    print(f"| SP-02, whole train split (s) | {dk_sp02:.0f} (from {dk['samples']} samples) | {sp02['seconds']:.1f} | {dk_sp02 / sp02['seconds']:.0f}x |")
    print(f"| all eight tasks text only, whole train split (s) | - | {eight['seconds']:.1f} ({by['all eight records']['records']} pairs, {eight['peak_rss_mib']:.0f} MiB peak) | |")
    print()
    ok = dk["box_set_mismatches"] == 0 and dk["boxes_max_abs_diff_px"] < 1e-6 and dk["sp02_candidate_count_mismatches"] == 0
    print(f"agreement on {dk['samples']} samples: {dk['boxes_compared']} 2D boxes, largest difference "
          f"{dk['boxes_max_abs_diff_px']:.1e} px, {dk['box_set_mismatches']} camera box sets differ, "
          f"{dk['sp02_candidate_count_mismatches']} SP-02 candidate counts differ ({dk['sp02_candidates']} candidates)")
    print("saqa SP-02 and all-eight times include loading the tables (warm cache) and writing qa.jsonl; "
          "the devkit's SP-02 time is its per-sample time times the split's samples, load excluded.")
    if not ok:
        print("MISMATCH between saqa and nuscenes-devkit", file=sys.stderr)
        sys.exit(1)


def main():
    if sys.argv[1] == "report":
        return report(sys.argv[2], sys.argv[3])
    dataroot, version, dump_path = sys.argv[1:4]
    t = time.perf_counter()
    nusc = NuScenes(version=version, dataroot=dataroot, verbose=False)
    load_s = time.perf_counter() - t
    load_peak = peak_rss_mib()

    with open(dump_path) as f:
        dump = json.load(f)
    samples = dump["samples"]

    # 2D boxes, six cameras per sample.
    t = time.perf_counter()
    devkit_boxes = []
    for s in samples:
        sample = nusc.get("sample", s["token"])
        devkit_boxes.append({cam: get_2d_boxes(nusc, sample["data"][cam]) for cam in CAMERAS})
    boxes_s = (time.perf_counter() - t) / len(samples)

    compared, worst, mismatched = 0, 0.0, []
    for s, dk in zip(samples, devkit_boxes):
        for cam in CAMERAS:
            ours = s["boxes"].get(cam, {})
            theirs = {ann["token"]: r for ann, r in dk[cam]}
            if set(ours) != set(theirs):
                mismatched.append((s["token"], cam, sorted(set(ours) ^ set(theirs))[:3]))
                continue
            for tok, r in theirs.items():
                worst = max(worst, max(abs(a - b) for a, b in zip(ours[tok], r)))
                compared += 1

    # SP-02 generation on the devkit.
    rng = random.Random(0)
    t = time.perf_counter()
    counts = [sp02(nusc, s["token"], rng)[0] for s in samples]
    sp02_s = (time.perf_counter() - t) / len(samples)
    count_mismatch = sum(1 for s, c in zip(samples, counts) if s["sp02_candidates"] != c)

    print(
        json.dumps(
            {
                "load_seconds": load_s,
                "load_peak_rss_mib": load_peak,
                "samples": len(samples),
                "boxes_seconds_per_sample": boxes_s,
                "boxes_compared": compared,
                "boxes_max_abs_diff_px": worst,
                "box_set_mismatches": len(mismatched),
                "box_set_mismatch_examples": mismatched[:3],
                "sp02_seconds_per_sample": sp02_s,
                "sp02_candidate_count_mismatches": count_mismatch,
                "sp02_candidates": sum(counts),
            }
        )
    )


if __name__ == "__main__":
    main()
