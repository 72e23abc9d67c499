"""Every internal link of the built book resolves: the file exists and, for a
`#fragment`, an element of that id is on the page. External links (with a
scheme) are not followed. Usage: check_book_links.py BOOK_DIR"""

import html.parser
import pathlib
import sys
import urllib.parse


class Page(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.ids = set()
        self.links = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        for key in ("href", "src"):
            if key in a and a[key] is not None:
                self.links.append(a[key])


def parse(path):
    page = Page()
    page.feed(path.read_text(encoding="utf-8"))
    return page


def main():
    root = pathlib.Path(sys.argv[1]).resolve()
    pages = {}
    broken = []
    html_files = sorted(root.rglob("*.html"))
    # mdBook's own pages, not written by us.
    skip = {"print.html", "404.html", "toc.html"}
    for path in html_files:
        if path.name in skip:
            continue
        for link in parse(path).links:
            url = urllib.parse.urlsplit(link)
            if url.scheme or link.startswith("//") or link.startswith("mailto:"):
                continue
            target = (path.parent / urllib.parse.unquote(url.path)).resolve() if url.path else path
            if not str(target).startswith(str(root)):
                broken.append(f"{path.relative_to(root)}: {link} leaves the book")
                continue
            if target.is_dir():
                target = target / "index.html"
            if not target.exists():
                broken.append(f"{path.relative_to(root)}: {link}: no such file")
                continue
            if url.fragment and target.suffix == ".html":
                if target not in pages:
                    pages[target] = parse(target).ids
                if url.fragment not in pages[target]:
                    broken.append(f"{path.relative_to(root)}: {link}: no #{url.fragment} on the page")
    if broken:
        print("book: broken internal links:\n  " + "\n  ".join(broken), file=sys.stderr)
        sys.exit(1)
    print(f"book: {len(html_files)} pages, every internal link resolves")


if __name__ == "__main__":
    main()
