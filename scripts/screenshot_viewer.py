"""A screenshot of `ndae view` in the same headless Chromium the tests use (docs/viewer.png in the README):

python scripts/screenshot_viewer.py VIEW_FOLDER OUT.png [--frame I] [--light X,Y] [--tiles K]
"""

from __future__ import annotations

import argparse
import sys

from ndae.viewer import browser  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("view", help="a folder written by `ndae view`")
    p.add_argument("out", help="PNG file")
    p.add_argument("--frame", type=int, default=0)
    p.add_argument("--light", default="0,0", help="X,Y in the plane z = 1")
    p.add_argument("--tiles", type=int, default=1)
    a = p.parse_args()
    why = browser.unavailable()
    if why:
        sys.exit(f"screenshot_viewer: {why}")
    x, y = (float(v) for v in a.light.split(","))
    with browser.session() as open_folder:
        page = open_folder(a.view)
        page.render(frame=a.frame, light=[x, y], tiles=a.tiles)
        page.page.screenshot(path=a.out, full_page=True)
        if page.problems():
            sys.exit(f"screenshot_viewer: the page reported {page.problems()}")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
