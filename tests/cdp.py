"""A minimal Chrome DevTools Protocol client for the report.html tests (websocket-client, dev extra).

:class:`Page` starts headless Chromium with every host unresolvable, opens one tab at an exact
1280×800 viewport, records every network request the page makes, and evaluates JavaScript in
it (promises awaited), in real time: no virtual-time budget, so the page's own timings are wall
clock.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import time
from pathlib import Path

CHROMIUM = next((p for p in (shutil.which("chromium"), shutil.which("chromium-browser"), "/usr/bin/chromium")
                 if p and Path(p).exists()), None)
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync", "--disable-default-apps",
         "--no-pings", "--disable-domain-reliability",
         "--disable-features=NetworkTimeServiceQuerying,OptimizationHints,MediaRouter,Translate",
         "--host-resolver-rules=MAP * ~NOTFOUND", "--remote-debugging-port=0", "--remote-allow-origins=*"]


class Page:
    def __init__(self, profile: Path, width: int = 1280, height: int = 800, timeout_s: float = 60.0) -> None:
        import websocket

        self.timeout_s = timeout_s
        self.proc = subprocess.Popen([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", "about:blank"],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        url = None
        t_end = time.monotonic() + timeout_s
        while url is None and time.monotonic() < t_end:
            line = self.proc.stderr.readline()
            if not line and self.proc.poll() is not None:
                break
            m = re.search(r"DevTools listening on (ws://\S+)", line)
            url = m.group(1) if m else None
        if url is None:
            self.close()
            raise RuntimeError("chromium did not open its DevTools port")
        self.ws = websocket.create_connection(url, timeout=timeout_s)
        self.next_id = 0
        self.events: list[dict] = []
        target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        self.session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        self.call("Emulation.setDeviceMetricsOverride", {"width": width, "height": height, "deviceScaleFactor": 1,
                                                         "mobile": False}, self.session)
        self.call("Network.enable", {}, self.session)
        self.call("Page.enable", {}, self.session)

    def call(self, method: str, params: dict, session: str | None = None) -> dict:
        self.next_id += 1
        msg = {"id": self.next_id, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        self.ws.send(json.dumps(msg))
        while True:
            reply = json.loads(self.ws.recv())
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self.events.append(reply)

    def open(self, url: str) -> None:
        self.call("Page.navigate", {"url": url}, self.session)

    def evaluate(self, expression: str) -> object:
        res = self.call("Runtime.evaluate", {"expression": expression, "awaitPromise": True, "returnByValue": True},
                        self.session)
        if "exceptionDetails" in res:
            raise RuntimeError(f"{expression}: {res['exceptionDetails']}")
        return res.get("result", {}).get("value")

    def wait_for(self, expression: str) -> None:
        t_end = time.monotonic() + self.timeout_s
        while not self.evaluate(expression):
            if time.monotonic() > t_end:
                raise TimeoutError(expression)
            time.sleep(0.05)

    def screenshot(self) -> bytes:
        """The viewport as PNG."""
        import base64

        return base64.b64decode(self.call("Page.captureScreenshot", {"format": "png"}, self.session)["data"])

    def pdf(self) -> bytes:
        """The page printed as the browser's print does (print media, CSS page size)."""
        import base64

        res = self.call("Page.printToPDF", {"preferCSSPageSize": True, "printBackground": False}, self.session)
        return base64.b64decode(res["data"])

    def requests(self) -> list[str]:
        """Every URL the page asked for (Network.requestWillBeSent)."""
        return [e["params"]["request"]["url"] for e in self.events if e.get("method") == "Network.requestWillBeSent"]

    def close(self) -> None:
        try:
            self.ws.close()
        except OSError:  # the browser may be gone already
            pass
        self.proc.kill()
        self.proc.wait(timeout=10)

    def __enter__(self) -> Page:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
