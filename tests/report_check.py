"""Parse a report.html (html.parser) and check that it is one self-contained page."""

from __future__ import annotations

import base64
from html.parser import HTMLParser
from pathlib import Path


class _Page(HTMLParser):
    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.tables, self.images, self.scripts, self.links, self.h2 = [], [], [], [], []
        self._table = None
        self._row = None
        self._cell = None
        self._in_h2 = False
        self.text = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for k, v in attrs:
            if k in ("src", "href") and v and not v.startswith("data:"):
                self.links.append((tag, k, v))
        if tag == "table":
            self._table = {"cls": a.get("class") or "", "head": [], "rows": []}
        elif tag == "tr" and self._table is not None:
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []
        elif tag == "img":
            self.images.append(a)
        elif tag == "script":
            self.scripts.append(a)
        elif tag == "link":
            self.links.append((tag, "link", a.get("href")))
        elif tag == "h2":
            self._in_h2 = True
            self.h2.append("")

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append(("".join(self._cell).strip(), tag))
            self._cell = None
        elif tag == "tr" and self._row is not None:
            if all(t == "th" for _, t in self._row):
                self._table["head"] = [c for c, _ in self._row]
            else:
                self._table["rows"].append([c for c, _ in self._row])
            self._row = None
        elif tag == "table" and self._table is not None:
            self.tables.append(self._table)
            self._table = None
        elif tag == "h2":
            self._in_h2 = False

    def handle_data(self, data):
        self.text.append(data)
        if self._cell is not None:
            self._cell.append(data)
        if self._in_h2:
            self.h2[-1] += data


def parse_report(path) -> _Page:
    p = _Page()
    p.feed(Path(path).read_text(encoding="utf-8"))
    p.close()
    return p


def check_report(path, n_images: int, sections=("Figures", "Per seed", "Provenance"), per_seed_rows=None):
    """Common checks; returns the parsed page. n_images: the PNGs expected (those of the directory)."""
    page = parse_report(path)
    assert not page.links, f"external references: {page.links}"
    assert all("src" not in s for s in page.scripts), "external script"
    for s in sections:
        assert s in page.h2, (s, page.h2)
    assert len(page.images) == n_images, (len(page.images), n_images)
    for img in page.images:
        src = img["src"]
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    sortable = [t for t in page.tables if "sortable" in t["cls"]]
    assert sortable, "no sortable table"
    if per_seed_rows is not None:
        assert any(len(t["rows"]) == per_seed_rows for t in sortable), [len(t["rows"]) for t in sortable]
    prov = dict(r[:2] for t in page.tables if "prov" in t["cls"] for r in t["rows"])
    for k in ("commit", "device", "wall time", "compile time", "overrides (--set)"):
        assert k in prov and prov[k], (k, prov)
    assert "config (every --set applied)" in "".join(page.text)
    return page
