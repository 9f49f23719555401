"""Screenshots of the report's verdict and 3-D sections, for the docs (``make screenshots``).

Calibrates the real Motoman case with the visible Leica points (``calibrate --points``; needs
``../shared/data/motoman``, else the demo's report is shown instead), opens the report in
headless Chromium (``/usr/bin/chromium``, driven by ``tests/browser.py``) and writes

    docs/screenshots/verdict_1280.png    the verdict section, 1280 px wide desktop
    docs/screenshots/view3d_1280.png     the 3-D view and the per-plane panels
    docs/screenshots/verdict_400.png     the first screen of a 400 px phone (2x pixels)
    docs/screenshots/view3d_400.png      the 3-D view on that phone

    .venv/bin/python docs/screenshots.py [--out docs/screenshots]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # tests/browser.py: Chromium over DevTools

from browser import CHROMIUM, Browser  # noqa: E402

from planecal.cli import main  # noqa: E402

DATA = ROOT / ".." / "shared" / "data" / "motoman"


def make_report(work: Path) -> tuple[Path, str]:
    """The report to photograph and what it is."""
    if DATA.is_dir():
        run1 = [DATA / f"{p}_{k}_run1.csv" for p in ("wall", "table_high", "table_low")
                for k in ("grid", "spin")]
        leica = [DATA / "leica" / f"{p}_grid_run{r}_leica.csv" for p in ("table_high", "wall")
                 for r in (1, 2)]
        argv = ["calibrate", "--robot", "motoman_right", "--reference-plane", "wall",
                "--auto-fix", "--data", ",".join(map(str, run1)),
                "--points", ",".join(map(str, leica)), "--report", str(work / "rep"),
                "--quiet"]
        if main(argv) != 0:
            raise SystemExit("planecal calibrate failed")
        return work / "rep" / "report.html", "the Motoman case with the visible Leica points"
    if main(["demo", "--out", str(work / "demo"), "--quiet"]) != 0:
        raise SystemExit("planecal demo failed")
    return work / "demo" / "report.html", "the demo (no ../shared/data/motoman here)"


def shoot(page: Path, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    written = []
    with Browser() as b:
        for width, mobile, scale in ((1280, False, 1.0), (400, True, 2.0)):
            b.viewport(width, 900, mobile=mobile, scale=scale)
            b.load(page)
            if b.errors():
                raise SystemExit(f"console errors in {page}: {b.errors()}")
            for name, selector in (("verdict", "#verdict"), ("view3d", "#view")):
                path = out / f"{name}_{width}.png"
                b.screenshot(path, selector if width == 1280 or name == "view3d" else None)
                written.append(path)
    return written


def run(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=str(ROOT / "docs" / "screenshots"))
    args = p.parse_args(argv)
    if not CHROMIUM.exists():
        raise SystemExit("needs /usr/bin/chromium (apt-get install chromium)")
    with tempfile.TemporaryDirectory() as tmp:
        page, what = make_report(Path(tmp))
        for path in shoot(page, Path(args.out)):
            print(f"wrote {path} ({what})")
    return 0


if __name__ == "__main__":
    raise SystemExit(run())
