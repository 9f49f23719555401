"""Headless Chromium over the DevTools protocol on a pipe (no network, no extra packages).

``Browser`` starts ``/usr/bin/chromium --headless --remote-debugging-pipe`` with a fresh
profile, opens one page and drives it: set the viewport (``width`` CSS px, desktop or
mobile emulation), load a file, evaluate JavaScript, collect console errors and uncaught
exceptions, and capture PNG screenshots of the page or of one element. Messages are JSON
separated by NUL bytes on file descriptors 3 (commands) and 4 (replies and events).

Used by tests/test_report_pages.py and docs/screenshots.py. Every wait has a generous
hang guard (``HANG_S``): it stops a stuck browser, it is not a speed requirement.
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

CHROMIUM = Path("/usr/bin/chromium")
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--host-resolver-rules=MAP * ~NOTFOUND", "--hide-scrollbars")
HANG_S = 180.0
"""Longest wait for one reply or event before the browser is taken as hung (s)."""


class BrowserError(RuntimeError):
    pass


def _high(fd: int) -> int:
    """``fd`` moved to a descriptor number >= 64."""
    high = fcntl.fcntl(fd, fcntl.F_DUPFD, 64)
    os.close(fd)
    return high


class Browser:
    """One headless Chromium with one page (use as a context manager)."""

    def __init__(self, chromium: Path = CHROMIUM) -> None:
        self.profile = tempfile.mkdtemp(prefix="planecal-chromium-")
        cmd_r, self._cmd_w = os.pipe()
        self._out_r, out_w = os.pipe()
        # the child's ends above any low descriptor, so that moving them to 3 and 4 in the
        # shell never overwrites one with the other (bash: dash takes one-digit numbers only)
        cmd_r, out_w = _high(cmd_r), _high(out_w)
        self._log = open(os.path.join(self.profile, "chromium.log"), "wb")  # noqa: SIM115
        argv = [str(chromium), *FLAGS, f"--user-data-dir={self.profile}",
                "--remote-debugging-pipe", "about:blank"]
        self.proc = subprocess.Popen(
            ["bash", "-c", f'exec "$@" 3<&{cmd_r} 4>&{out_w}', "bash", *argv],
            pass_fds=(cmd_r, out_w), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=self._log)
        os.close(cmd_r)
        os.close(out_w)
        self._buf = b""
        self._id = 0
        self.events: list[dict] = []
        target = self._send("Target.createTarget", {"url": "about:blank"})["targetId"]
        self.session = self._send("Target.attachToTarget",
                                  {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Page", "Runtime", "Log"):
            self.call(f"{domain}.enable")

    # -- protocol ------------------------------------------------------------------------
    def _read_until(self, pred) -> dict:
        start = time.monotonic()
        while True:
            while b"\0" in self._buf:
                raw, self._buf = self._buf.split(b"\0", 1)
                msg = json.loads(raw)
                if pred(msg):
                    return msg
                self.events.append(msg)
            if time.monotonic() - start > HANG_S:
                raise BrowserError(f"no reply from chromium within {HANG_S:g} s (hung)")
            ready, _, _ = select.select([self._out_r], [], [], 1.0)
            if ready:
                chunk = os.read(self._out_r, 1 << 20)
                if not chunk:
                    raise BrowserError("chromium closed its DevTools pipe: " + self._tail())
                self._buf += chunk

    def _send(self, method: str, params: dict | None = None, session: str | None = None
              ) -> dict:
        self._id += 1
        msg: dict = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._cmd_w, json.dumps(msg).encode() + b"\0")
        want = self._id
        reply = self._read_until(lambda m: m.get("id") == want)
        if "error" in reply:
            raise BrowserError(f"{method}: {reply['error']}")
        return reply.get("result", {})

    def _tail(self) -> str:
        self._log.flush()
        return Path(self._log.name).read_bytes()[-800:].decode(errors="replace")

    def call(self, method: str, params: dict | None = None) -> dict:
        """A DevTools command on the page's session; its result."""
        return self._send(method, params, self.session)

    # -- the page ------------------------------------------------------------------------
    def viewport(self, width: int, height: int = 900, *, mobile: bool = False,
                 scale: float = 1.0) -> None:
        """Emulate a ``width`` x ``height`` CSS px screen (``mobile``: a phone, which honours
        the viewport meta tag) at device pixel ratio ``scale``."""
        self.call("Emulation.setDeviceMetricsOverride",
                  {"width": width, "height": height, "deviceScaleFactor": scale,
                   "mobile": mobile})

    def load(self, path: Path) -> None:
        """Open ``path`` and wait for its load event (and a frame of drawing after it)."""
        self.events = [e for e in self.events if e.get("method") != "Page.loadEventFired"]
        self.call("Page.navigate", {"url": Path(path).resolve().as_uri()})
        self._read_until(lambda m: m.get("method") == "Page.loadEventFired")
        self.eval("new Promise(function (r) { requestAnimationFrame(function () { "
                  "requestAnimationFrame(r); }); })", wait=True)

    def eval(self, expression: str, wait: bool = False):
        """The value of a JavaScript expression (``wait``: await its promise)."""
        res = self.call("Runtime.evaluate", {"expression": expression, "returnByValue": True,
                                             "awaitPromise": wait})
        if "exceptionDetails" in res:
            raise BrowserError(f"{expression[:60]}: {res['exceptionDetails']}")
        return res.get("result", {}).get("value")

    def errors(self) -> list[str]:
        """Console errors, failed assertions, uncaught exceptions and error log entries
        seen so far."""
        out = []
        for e in self.events:
            m, p = e.get("method"), e.get("params", {})
            if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(" ".join(str(a.get("value", a.get("description", "")))
                                    for a in p.get("args", [])))
            elif m == "Runtime.exceptionThrown":
                out.append(str(p.get("exceptionDetails", {}).get("exception", {})
                               .get("description") or p.get("exceptionDetails")))
            elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                out.append(str(p["entry"].get("text")))
        return out

    def screenshot(self, path: Path, selector: str | None = None, pad: int = 8) -> None:
        """PNG of the viewport, or of the element ``selector`` (whole, beyond the
        viewport if needed)."""
        params: dict = {"format": "png"}
        if selector:
            box = self.eval(
                f"(function () {{ var e = document.querySelector({json.dumps(selector)}); "
                "var r = e.getBoundingClientRect(); return [r.left + window.scrollX, "
                "r.top + window.scrollY, r.width, r.height]; })()")
            x, y, w, h = box
            params.update(captureBeyondViewport=True,
                          clip={"x": max(0, x - pad), "y": max(0, y - pad),
                                "width": w + 2 * pad, "height": h + 2 * pad, "scale": 1})
        data = self.call("Page.captureScreenshot", params)["data"]
        Path(path).write_bytes(base64.b64decode(data))

    def close(self) -> None:
        try:
            self._send("Browser.close")
        except (BrowserError, OSError):
            pass
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._log.close()
        for fd in (self._cmd_w, self._out_r):
            try:
                os.close(fd)
            except OSError:
                pass
        shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


PAGE_CHECKS = r"""(function () {
  var sections = document.querySelectorAll("section");
  var v = document.getElementById("verdict");
  var c = document.getElementById("view3d");
  var drawn = 0, total = 0;
  if (c && c.width && c.height) {
    var g = c.getContext("2d"), img = g.getImageData(0, 0, c.width, c.height).data;
    for (var i = 0; i < img.length; i += 4) {
      total++;
      if (Math.abs(img[i] - 0xfb) > 12 || Math.abs(img[i + 1] - 0xfb) > 12 ||
          Math.abs(img[i + 2] - 0xfb) > 12) { drawn++; }
    }
  }
  var panels = Array.prototype.map.call(document.querySelectorAll("canvas[id^=plane-panel]"),
    function (p) { return p.getAttribute("data-rendered"); });
  return {
    first_section: sections.length ? sections[0].id : null,
    verdict_top: v ? v.getBoundingClientRect().top + window.scrollY : null,
    decision: v ? v.getAttribute("data-decision") : null,
    verdict_text: v ? v.innerText : "",
    scroll_width: document.documentElement.scrollWidth,
    body_scroll_width: document.body.scrollWidth,
    inner_width: window.innerWidth,
    canvas_rendered: c ? c.getAttribute("data-rendered") : null,
    canvas_css_width: c ? c.clientWidth : 0,
    canvas_pixels: [c ? c.width : 0, c ? c.height : 0],
    drawn_fraction: total ? drawn / total : 0,
    panels: panels,
    stretched: Array.prototype.filter.call(document.images, function (im) {
      return im.naturalWidth && Math.abs(im.clientWidth / im.clientHeight -
                                         im.naturalWidth / im.naturalHeight) >
             0.02 * im.naturalWidth / im.naturalHeight;
    }).map(function (im) { return im.alt; }),
    images: document.images.length,
    dpr: window.devicePixelRatio
  };
})()"""
"""What the page tests read from a loaded page (one evaluation)."""

KEY_ROTATES = r"""(function () {
  var c = document.getElementById("view3d"), before = c.toDataURL();
  c.focus();
  c.dispatchEvent(new KeyboardEvent("keydown", {key: "ArrowLeft", bubbles: true}));
  var after = c.toDataURL();
  c.dispatchEvent(new KeyboardEvent("keydown", {key: "0", bubbles: true}));
  return {focused: document.activeElement === c, changed: before !== after,
          reset: c.toDataURL() === before, role: c.getAttribute("role"),
          label: c.getAttribute("aria-label") || "", fallback: c.textContent.length};
})()"""
"""Focus the 3-D canvas, press the left arrow (it must redraw turned), then 0 (reset)."""
