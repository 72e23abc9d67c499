"""Checks a gallery as Chromium rendered it (run by scripts/check-gallery).

Usage: check_gallery.py GALLERY_DIR DOM.html BROWSER.log QA.jsonl PER_TASK"""

import collections
import html.parser
import json
import os
import sys

gallery, dom, log, qa, per_task = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5])


class Page(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.task = None
        self.pairs = collections.Counter()
        self.images = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "section" and "data-task" in a:
            self.task = a["data-task"]
        elif tag == "article" and "pair" in a.get("class", "").split():
            self.pairs[self.task] += 1
        elif tag == "img":
            self.images.append(a.get("src", ""))


page = Page()
page.feed(open(dom, encoding="utf-8").read())
failures = []
# The browser's console: any message (error, warning, uncaught exception) fails.
console = [line.strip() for line in open(log, encoding="utf-8", errors="replace") if ":CONSOLE" in line]
failures += [f"console: {line}" for line in console]
counts = collections.Counter(json.loads(line)["task"] for line in open(qa) if line.strip())
for task, n in sorted(counts.items()):
    if page.pairs[task] != min(per_task, n):
        failures.append(f"{task}: {page.pairs[task]} pairs shown, expected {min(per_task, n)}")
if set(page.pairs) - set(counts):
    failures.append(f"tasks shown that the run does not have: {set(page.pairs) - set(counts)}")
expected_images = 7 * sum(page.pairs.values())
if len(page.images) != expected_images:
    failures.append(f"{len(page.images)} images, expected 7 a pair ({expected_images})")
missing = [src for src in page.images if not os.path.isfile(os.path.join(gallery, src))]
failures += [f"image {src} does not resolve to a file" for src in missing[:20]]
if failures:
    print(f"{len(failures)} problems:")
    for f in failures[:40]:
        print("  " + f)
    sys.exit(1)
print(f"gallery: {sum(page.pairs.values())} pairs over {len(page.pairs)} tasks and {len(page.images)} images render in Chromium without console messages")
