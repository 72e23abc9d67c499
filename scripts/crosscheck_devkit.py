"""Compare saqa's detection-style grounding errors (written by
`crates/saqa-tools/src/bin/crosscheck_dump.rs`) with nuscenes-devkit's own
`center_distance`, `scale_iou` and `yaw_diff` on its own box class. Runs in
the devkit's venv (its pinned numpy and matplotlib do not sit with the other
references).

Usage: python crosscheck_devkit.py DUMP.json   (exit 1 on any disagreement)
"""

import json
import sys

import numpy as np
from nuscenes.eval.common.utils import center_distance, scale_iou, yaw_diff
from nuscenes.eval.detection.data_classes import DetectionBox
from pyquaternion import Quaternion

failures = []


def check(name, ours, ref, tol):
    if not (abs(ours - ref) <= tol):
        failures.append(f"{name}: saqa {ours!r} vs nuscenes-devkit {ref!r}")


def detection(cases):
    """nuScenes' true-positive errors, by nuscenes-devkit's own functions on
    its own box class (sizes as w, l, h; yaw as a rotation about z)."""

    def box(b, name):
        l, w, h = b["size_lwh"]
        q = Quaternion(axis=[0.0, 0.0, 1.0], angle=b["yaw"])
        return DetectionBox(translation=b["center"], size=[w, l, h], rotation=list(q.elements), detection_name=name)

    for i, c in enumerate(cases):
        gt, pred = box(c["gt"], c["class"]), box(c["pred"], c["class"])
        check(f"center_distance[{i}]", c["center_distance"], center_distance(gt, pred), 1e-9)
        check(f"scale_iou[{i}]", c["scale_iou"], scale_iou(gt, pred), 1e-9)
        period = np.pi if c["class"] == "barrier" else 2 * np.pi
        check(f"yaw_diff[{i}]", c["yaw_diff"], yaw_diff(gt, pred, period), 1e-9)
    print(f"detection errors: {len(cases)} box pairs against nuscenes-devkit")


def main():
    detection(json.load(open(sys.argv[1]))["detection"])
    if failures:
        print(f"{len(failures)} disagreements:")
        for f in failures[:50]:
            print("  " + f)
        sys.exit(1)
    print("crosscheck (nuscenes-devkit): all values agree")


if __name__ == "__main__":
    main()
