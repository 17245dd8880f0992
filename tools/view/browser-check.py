#!/usr/bin/env python3
"""The live view in a real browser: headless Chromium, driven over WebDriver (chromedriver), on
the page of a `ducklane sim --realtime --view` run.

Checks, from the page's DOM and its canvas pixels:
  1. the camera frame updates (new frames drawn, the canvas changes);
  2. the numbers change (the estimate and the cycle count);
  3. an overlay switch changes the picture (same frame, layer off vs on);
  4. a threshold changed through the page's own input changes the mask within a few frames;
  5. the stop button holds the wheels (duties 0) and the start button releases them.

Python's standard library only (WebDriver is JSON over HTTP). Exit 0 when every check passes.
Usage: browser-check.py --binary target/checked/ducklane [--chromium /usr/bin/chromium]
       [--chromedriver /usr/bin/chromedriver] [--screenshot out.png]
"""

import argparse
import base64
import json
import re
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class WebDriver:
    def __init__(self, port):
        self.base = f"http://127.0.0.1:{port}"
        self.session = None

    def call(self, method, path, body=None):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.base + path, data=data, method=method,
                                     headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=60) as r:
                return json.loads(r.read() or b"{}").get("value")
        except urllib.error.HTTPError as e:
            raise RuntimeError(f"WebDriver {method} {path}: {e.code} {e.read()[:500]!r}") from None

    def start(self, chromium):
        caps = {"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {"binary": chromium, "args": [
                "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1280,1100"]},
        }}}
        self.session = self.call("POST", "/session", caps)["sessionId"]

    def s(self, path):
        return f"/session/{self.session}{path}"

    def go(self, url):
        self.call("POST", self.s("/url"), {"url": url})

    def js(self, script, *args):
        return self.call("POST", self.s("/execute/sync"), {"script": script, "args": list(args)})

    def find(self, css):
        el = self.call("POST", self.s("/element"), {"using": "css selector", "value": css})
        return next(iter(el.values()))

    def click(self, css):
        self.call("POST", self.s(f"/element/{self.find(css)}/click"), {})

    def type_into(self, css, text):
        el = self.find(css)
        self.call("POST", self.s(f"/element/{el}/clear"), {})
        self.call("POST", self.s(f"/element/{el}/value"), {"text": text})

    def screenshot(self, path):
        png = base64.b64decode(self.call("GET", self.s("/screenshot")))
        with open(path, "wb") as f:
            f.write(png)

    def quit(self):
        if self.session:
            try:
                self.call("DELETE", self.s(""))
            except Exception:
                pass


CANVAS_HASH = """
const c = document.getElementById('frame'), g = c.getContext('2d');
const d = g.getImageData(0, 0, c.width, c.height).data;
let h = 2166136261;
for (let i = 0; i < d.length; i += 7) { h ^= d[i]; h = Math.imul(h, 16777619) >>> 0; }
return h;
"""


def wait(what, check, timeout=30.0):
    t0 = time.time()
    while True:
        value = check()
        if value:
            return value
        if time.time() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--binary", required=True)
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--chromedriver", default="/usr/bin/chromedriver")
    ap.add_argument("--screenshot")
    args = ap.parse_args()

    sim = subprocess.Popen(
        [args.binary, "sim", "--realtime", "--view", "127.0.0.1:0", "--runs", "1",
         "--seconds", "90"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    url = None
    for line in sim.stderr:
        m = re.search(r"view: (http://\S+)", line)
        if m:
            url = m.group(1)
            break
    if url is None:
        print("the simulator printed no view URL", file=sys.stderr)
        return 1
    port = free_port()
    driver_proc = subprocess.Popen([args.chromedriver, f"--port={port}"],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wd = WebDriver(port)
    checks = []
    try:
        wait("chromedriver", lambda: _up(port), 20)
        wd.start(args.chromium)
        wd.go(url)

        # 1. The frame updates.
        wait("a first frame", lambda: wd.js("return window.ducklane.framesDrawn") >= 1)
        n0, h0 = wd.js("return window.ducklane.framesDrawn"), wd.js(CANVAS_HASH)
        wait("more frames", lambda: wd.js("return window.ducklane.framesDrawn") >= n0 + 5)
        h1 = wd.js(CANVAS_HASH)
        assert h1 != h0, "the canvas did not change over five frames"
        checks.append(f"frame updates: {wd.js('return window.ducklane.framesDrawn') - n0} "
                      f"frames drawn, canvas {h0:08x} -> {h1:08x}")

        # 2. The numbers change.
        read = "return [window.ducklane.state.cycle, document.getElementById('offset').textContent," \
               " document.getElementById('h-cycles') && document.getElementById('h-cycles').textContent]"
        a = wd.js(read)
        time.sleep(1.5)
        b = wd.js(read)
        assert b[0] > a[0] and b[2] != a[2], f"the numbers did not change: {a} -> {b}"
        checks.append(f"numbers change: cycle {a[0]} -> {b[0]}, offset {a[1]} -> {b[1]} cm")

        # 2b. What perception learned of the camera and the lane is shown.
        learned = wd.js("return [document.getElementById('learned-pitch').textContent,"
                        " document.getElementById('learned-lane').textContent]")
        assert re.fullmatch(r"[+-]\d+\.\d\d° \(\d+ frames\)", learned[0]) and \
            re.fullmatch(r"\d+\.\d cm \(configured \d+\.\d\)", learned[1]), \
            f"the learned camera and lane are not shown: {learned}"
        checks.append(f"learned: camera pitch {learned[0]}, lane width {learned[1]}")

        # 2c. The health table lists every stage of the report, in the report's order.
        stages = wd.js("return [...document.querySelectorAll('#health-stages td:first-child')]"
                       ".map((td) => td.textContent)")
        want = ["capture", "vision", "control", "actuation", "compute", "frame_age", "pickup_age",
                "jitter"]
        assert stages == want, f"the health table's stages are {stages}, not {want}"
        checks.append(f"health stages: {', '.join(stages)}")

        # 3. An overlay switch changes the picture (within one script: the same frame), on a
        #    frame where that overlay has something to show (in a bend the yellow mask can be
        #    empty; switching it then changes nothing, rightly).
        def toggled():
            return wd.js("""
                const hash = () => { %s };
                const m = window.ducklane.shot.markings;
                const segments = ["yellow", "white"].some((k) => m[k] && m[k].segments.length > 0);
                const yellowPx = Number(document.getElementById('mask-yellow-px').textContent);
                if (!segments || !(yellowPx > 0)) return null;
                const flip = (layer) => {
                    const box = document.querySelector('[data-layer="' + layer + '"]');
                    const on = hash(); box.click(); const off = hash(); box.click();
                    return [on, off, hash()];
                };
                return [flip("segments"), flip("mask_yellow"), window.ducklane.shot.number];""" % CANVAS_HASH)
        segments, yellow, number = wait("a frame with segments and a yellow mask", toggled)
        for name, (on, off, again) in (("segments", segments), ("yellow mask", yellow)):
            assert on != off and on == again, f"{name} switch on frame {number}: {[on, off, again]}"
        checks.append(f"overlay switches change the picture: segments, yellow mask (frame {number})")

        # 4. A threshold changed through the page changes the mask within a few frames.
        count = lambda: int(wd.js("return document.getElementById('mask-yellow-px').textContent") or 0)
        before = wait("a yellow mask", count)
        shot0 = wd.js("return window.ducklane.shot.number")
        wd.type_into('input[data-key="vision.yellow_hsv_low"]', "14, 250, 250\n")
        wait("the change accepted", lambda: "applied" in wd.js(
            "return document.getElementById('tune-msg').textContent"), 10)
        def shrunk():
            n = count()
            return (n,) if n < before / 4 else None
        (after,) = wait("the mask to shrink", shrunk, 10)
        shots = wd.js("return window.ducklane.shot.number") - shot0
        checks.append(f"threshold through the page: yellow mask {before} px -> "
                      f"{after} px within {shots} frames")
        assert shots <= 10, f"the mask changed only after {shots} frames"

        # 5. Stop and start.
        wd.click("#stop")
        wait("the hold", lambda: wd.js(
            "const s = window.ducklane.state; return s.held && s.duty.left === 0 && s.duty.right === 0"))
        assert "held" in wd.js("return document.getElementById('status').textContent")
        wd.click("#start")
        wait("driving again", lambda: wd.js(
            "const s = window.ducklane.state; return !s.held && s.duty.left > 0.05"))
        checks.append("stop holds the wheels at 0, start releases them")
        if args.screenshot:
            wd.screenshot(args.screenshot)
    except Exception as e:
        print(f"FAIL: {e}", file=sys.stderr)
        if args.screenshot:
            try:
                wd.screenshot(args.screenshot)
            except Exception:
                pass
        for c in checks:
            print(f"  passed before: {c}")
        return 1
    finally:
        wd.quit()
        driver_proc.terminate()
        sim.terminate()
        sim.wait(10)
    for c in checks:
        print(f"PASS {c}")
    return 0


def _up(port):
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/status", timeout=2) as r:
            return json.loads(r.read())["value"].get("ready")
    except Exception:
        return False


if __name__ == "__main__":
    sys.exit(main())
