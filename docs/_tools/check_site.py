"""Load every page of a built mkdocs site in headless Chromium, offline, and check what a reader sees.

Fails (exit 1) on a page where, after its JavaScript ran,
- TeX is left raw (an ``arithmatex`` element not typeset by MathJax, or ``\\(``, ``\\[``, ``$$``
  or a TeX command such as ``\\frac`` in the visible text outside code),
- MathJax did not load or finish,
- an image did not load (a missing file or a broken path).

Usage: ``python docs/_tools/check_site.py SITE_DIR [--chromium PATH] [--jobs N]``. The pages are
copied to a temporary folder and a small probe script is added to each; Chromium runs headless with
every host name unresolvable (``--host-resolver-rules``), so a CDN dependency shows up as a failure.
Needs Debian's ``chromium`` package (``apt-get install -y chromium``).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import html.parser
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

PROBE = """<script>
(function () {
  function report() {
    var bad = [];
    document.querySelectorAll("img").forEach(function (img) {
      if (!img.complete || img.naturalWidth === 0) bad.push(img.getAttribute("src"));
    });
    document.documentElement.setAttribute("data-check-images", JSON.stringify(bad));
    var mj = window.MathJax && window.MathJax.startup && window.MathJax.startup.promise;
    if (!mj) { document.documentElement.setAttribute("data-check-mathjax", "absent"); return; }
    mj.then(function () {
      document.documentElement.setAttribute("data-check-mathjax", "done");
    }, function (e) {
      document.documentElement.setAttribute("data-check-mathjax", "error: " + e);
    });
  }
  window.addEventListener("load", function () { setTimeout(report, 0); });
})();
</script>"""

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run",
         "--disable-default-apps", "--disable-extensions", "--mute-audio",
         "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE localhost",
         "--allow-file-access-from-files", "--virtual-time-budget=20000", "--run-all-compositor-stages-before-draw"]

RAW_TEX = re.compile(r"\\\(|\\\)|\\\[|\\\]|\$\$|\\(?:frac|mathbb|mathrm|sum|big|Big|log|hat|tilde|top|nu|pi|mid)\b")


class _VisibleText(html.parser.HTMLParser):
    """Text a reader sees: outside script/style/code/pre and outside MathJax's output."""

    SKIP = {"script", "style", "code", "pre", "mjx-container", "svg", "textarea", "noscript", "title"}

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.depth = 0
        self.stack: list[str] = []
        self.text: list[str] = []
        self.untypeset = 0
        self._arith: list[int] = []  # stack depths of open arithmatex elements
        self._typeset: list[bool] = []

    def handle_starttag(self, tag, attrs):
        if tag in ("br", "img", "hr", "input", "meta", "link", "source", "wbr"):
            return
        self.stack.append(tag)
        classes = (dict(attrs).get("class") or "").split()
        if "arithmatex" in classes:
            self._arith.append(len(self.stack))
            self._typeset.append(False)
        if tag == "mjx-container" and self._typeset:
            self._typeset[-1] = True
        if tag in self.SKIP:
            self.depth += 1

    def handle_endtag(self, tag):
        if tag not in self.stack:
            return
        while self.stack:
            top = self.stack.pop()
            if top in self.SKIP:
                self.depth -= 1
            if self._arith and self._arith[-1] == len(self.stack) + 1:
                self._arith.pop()
                if not self._typeset.pop():
                    self.untypeset += 1
            if top == tag:
                break

    def handle_data(self, data):
        if self.depth == 0:
            self.text.append(data)


def _dump(chromium: str, url: str) -> str:
    with tempfile.TemporaryDirectory(prefix="chromium-profile-") as profile:
        cmd = [chromium, *FLAGS, f"--user-data-dir={profile}", "--dump-dom", url]
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    if out.returncode != 0 or "<html" not in out.stdout:
        raise RuntimeError(f"chromium failed on {url} (exit {out.returncode}): {out.stderr[-500:]}")
    return out.stdout


def check_page(chromium: str, page: Path, root: Path) -> list[str]:
    dom = _dump(chromium, page.as_uri())
    name = str(page.relative_to(root))
    problems = []
    images = re.search(r'data-check-images="([^"]*)"', dom)
    if images is None:
        problems.append(f"{name}: the page's load event never fired (probe did not run)")
    else:
        bad = json.loads(html.unescape(images.group(1)))
        problems += [f"{name}: image not loaded: {src}" for src in bad]
    parser = _VisibleText()
    parser.feed(dom)
    has_math = 'class="arithmatex"' in dom
    state = re.search(r'data-check-mathjax="([^"]*)"', dom)
    if has_math and (state is None or state.group(1) != "done"):
        problems.append(f"{name}: MathJax did not typeset ({state.group(1) if state else 'no result'})")
    if parser.untypeset:
        problems.append(f"{name}: {parser.untypeset} equation(s) left as raw TeX")
    text = "".join(parser.text)
    for match in list(RAW_TEX.finditer(text))[:5]:
        start = max(0, match.start() - 40)
        problems.append(f"{name}: raw TeX in the text: …{text[start:match.end() + 40]!r}…")
    return problems


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("site", type=Path)
    ap.add_argument("--chromium", default=os.environ.get("CHROMIUM") or shutil.which("chromium")
                    or shutil.which("chromium-browser") or "chromium")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="site-check-") as tmp:
        root = Path(tmp) / "site"
        shutil.copytree(args.site, root)
        pages = sorted(p for p in root.rglob("*.html") if p.name != "404.html")
        for page in pages:
            source = page.read_text(encoding="utf-8")
            page.write_text(source.replace("</body>", PROBE + "</body>", 1), encoding="utf-8")
        with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
            results = list(pool.map(lambda p: check_page(args.chromium, p, root), pages))
    problems = [p for r in results for p in r]
    for line in problems:
        print(line, file=sys.stderr)
    print(f"check_site: {len(pages)} pages, {len(problems)} problems")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
