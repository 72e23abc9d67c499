"""Copy the gallery's one pair per task into the book: pictures to
BOOK/img/tasks/<TASK>_<what>.<ext>, and BOOK/tasks/examples/<TASK>.md with the
pair's question, answer and pictures. Usage: book_pictures.py QA GALLERY BOOK"""

import html
import json
import pathlib
import re
import shutil
import sys

CAMERAS = ["CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT"]


def main():
    qa, gallery, book = (pathlib.Path(a) for a in sys.argv[1:4])
    records = {r["id"]: r for r in map(json.loads, qa.read_text().splitlines())}
    page = (gallery / "index.html").read_text()
    # Each shown pair: its id and the stem of its picture names.
    pairs = [
        (html.unescape(id_), stem)
        for id_, stem in re.findall(r'data-id="([^"]+)".*?src="img/([^"]+)_bev\.png"', page, re.S)
    ]
    img_dir = book / "img" / "tasks"
    ex_dir = book / "tasks" / "examples"
    for d in (img_dir, ex_dir):
        if d.exists():
            shutil.rmtree(d)
        d.mkdir(parents=True)
    tasks = set()
    for id_, stem in pairs:
        r = records[id_]
        task = r["task"]
        tasks.add(task)
        prompted = {i["camera"] for i in r["images"] if i.get("prompts")}
        shutil.copy(gallery / "img" / f"{stem}_bev.png", img_dir / f"{task}_bev.png")
        for cam in CAMERAS:
            shutil.copy(gallery / "img" / f"{stem}_{cam}.jpg", img_dir / f"{task}_{cam}.jpg")
        cams = "\n".join(
            f'<figure><img src="../img/tasks/{task}_{cam}.jpg" alt="{cam}" width="200">'
            f"<figcaption>{cam}{' (prompt drawn)' if cam in prompted else ''}</figcaption></figure>"
            for cam in CAMERAS
        )
        md = f"""<!-- Written by scripts/book-pictures; do not edit. -->
Pair `{id_}` of the example data (scene {r["scene"]}), as `saqa gallery` shows it:

<div style="display: grid; grid-template-columns: repeat(3, 200px); gap: 4px; font-size: 11px">
{cams}
</div>

<img src="../img/tasks/{task}_bev.png" alt="bird's-eye view" width="300">

The bird's-eye view (`saqa show`): the ego in white, heading up; the lanes; every object; and in red
what the answer names.

- **Question:** {r["question"]}
- **Answer:** {r["answer"]}
"""
        (ex_dir / f"{task}.md").write_text(md)
    missing = {"SP-01", "SP-02", "SP-03", "SP-04", "SR-01", "SR-02", "SR-03", "SR-04"} - tasks
    if missing:
        sys.exit(f"book-pictures: the gallery had no pair of {sorted(missing)}")
    print(f"book-pictures: {len(pairs)} pairs -> {img_dir}, {ex_dir}")


if __name__ == "__main__":
    main()
