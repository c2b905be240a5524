"""Screenshots of a MeshCat page (live URL or saved HTML) with headless Chromium.

The page is driven through the Chrome DevTools protocol (a websocket, spoken with tornado,
which meshcat already depends on): navigate, poll a JavaScript condition until the scene has
arrived, then capture. A plain ``chromium --screenshot`` races meshcat's websocket and
captures an empty scene.

Chromium flags are those measured to render WebGL here (``coal-facts.md``): ``--headless
--no-sandbox --disable-gpu --disable-quic --no-first-run --disable-background-networking
--disable-component-update --disable-sync --user-data-dir=<fresh tmp dir>``.
"""

from __future__ import annotations

import asyncio
import base64
import json
import os
import re
import shutil
import signal
import subprocess
import tempfile
import time
import urllib.request
from collections.abc import Sequence
from pathlib import Path

from tornado.websocket import websocket_connect

from .server import ViewerError

__all__ = [
    "BrowserNotFoundError",
    "find_chromium",
    "meshcat_scene_ready_js",
    "screenshot",
]

_CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
    "--remote-debugging-address=127.0.0.1",
    "--remote-debugging-port=0",
)


class BrowserNotFoundError(ViewerError):
    """No Chromium executable on the PATH (Debian: ``apt-get install -y chromium``)."""


def find_chromium() -> str | None:
    """Path of a Chromium/Chrome executable on the PATH (``$HRICA_CHROMIUM`` first), or None."""
    env = os.environ.get("HRICA_CHROMIUM")
    if env:
        return shutil.which(env)
    for name in _CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


def meshcat_scene_ready_js(paths: Sequence[str]) -> str:
    """A JavaScript expression true once every MeshCat ``path`` holds an object.

    Args:
        paths: Scene paths as given to ``vis[path]``, e.g. ``"robot/visuals/torso_0"``
            (relative to ``/meshcat``) or a full ``"/meshcat/..."`` path.
    """
    lists = []
    for p in paths:
        parts = [s for s in p.split("/") if s]
        if not parts or parts[0] != "meshcat":
            parts = ["meshcat", *parts]
        lists.append(parts)
    return (
        "(function(){try{if(typeof viewer==='undefined')return false;"
        f"for(const path of {json.dumps(lists)}){{let n=viewer.scene_tree;"
        "for(const k of path){n=n.children[k];if(n===undefined)return false;}"
        "if(n.children['<object>']===undefined&&n.object.type==='Group'"
        "&&n.object.children.length===0)return false;}return true;}catch(e){return false;}})()"
    )


def screenshot(
    target: str | os.PathLike[str],
    png: str | os.PathLike[str] | None = None,
    *,
    width: int = 1024,
    height: int = 768,
    ready_js: str | None = None,
    settle: float = 1.0,
    timeout: float = 60.0,
    chromium: str | None = None,
) -> Path:
    """Load ``target`` in headless Chromium, wait for the scene, save a PNG and return its path.

    Args:
        target: A URL (``http://...``, ``file://...``) or the path of an HTML file.
        png: Output file; a new temporary file when None.
        width: Viewport width [px].
        height: Viewport height [px].
        ready_js: JavaScript expression polled until true before capturing (e.g.
            :func:`meshcat_scene_ready_js`); None waits for the page's ``load`` only.
        settle: Extra real time [s] after ``ready_js`` so that WebGL draws the last frame.
        timeout: Seconds for the whole attempt.
        chromium: Executable; default :func:`find_chromium`.

    Raises:
        BrowserNotFoundError: No Chromium is installed.
        ViewerError: The browser failed, or ``ready_js`` stayed false until ``timeout``.
    """
    exe = chromium or find_chromium()
    if exe is None:
        raise BrowserNotFoundError(
            "headless screenshots need Chromium: install it (Debian: "
            "`apt-get install -y chromium`) or set HRICA_CHROMIUM to its executable"
        )
    url = str(target)
    if not re.match(r"^[a-z]+://", url):
        path = Path(url).resolve()
        if not path.is_file():
            raise ViewerError(f"no HTML file at {path}")
        url = path.as_uri()
    out = Path(png) if png is not None else Path(tempfile.mkstemp(suffix=".png")[1])
    profile = tempfile.mkdtemp(prefix="hrica-chromium-")
    log_path = Path(profile) / "stderr.log"
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(
            [exe, *_FLAGS, f"--user-data-dir={profile}", f"--window-size={width},{height}"],
            stdout=subprocess.DEVNULL,
            stderr=log,
            start_new_session=True,
        )
    try:
        deadline = time.monotonic() + timeout
        port = _devtools_port(proc, log_path, deadline)
        data = asyncio.run(_capture(port, url, width, height, ready_js, settle, deadline, timeout))
        out.write_bytes(data)
        return out
    finally:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        shutil.rmtree(profile, ignore_errors=True)


def _devtools_port(proc: subprocess.Popen[bytes], log: Path, deadline: float) -> int:
    pattern = re.compile(rb"DevTools listening on ws://[^:]+:(\d+)/")
    while time.monotonic() < deadline:
        m = pattern.search(log.read_bytes())
        if m:
            return int(m.group(1))
        if proc.poll() is not None:
            tail = log.read_bytes()[-2000:].decode("utf-8", "replace")
            raise ViewerError(f"chromium exited with code {proc.returncode}: {tail}")
        time.sleep(0.05)
    raise ViewerError("chromium did not open its DevTools port in time")


async def _capture(
    port: int,
    url: str,
    width: int,
    height: int,
    ready_js: str | None,
    settle: float,
    deadline: float,
    timeout: float,
) -> bytes:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
        targets = json.loads(r.read())
    pages = [t for t in targets if t.get("type") == "page"]
    if not pages:
        raise ViewerError(f"chromium has no page target: {targets}")
    ws = await websocket_connect(pages[0]["webSocketDebuggerUrl"], max_message_size=1 << 30)
    counter = 0

    async def call(method: str, **params: object) -> dict:
        nonlocal counter
        counter += 1
        await ws.write_message(json.dumps({"id": counter, "method": method, "params": params}))
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise ViewerError(f"timeout ({timeout} s) waiting for DevTools {method}")
            msg = await asyncio.wait_for(ws.read_message(), remaining)
            if msg is None:
                raise ViewerError("the DevTools connection closed")
            reply = json.loads(msg)
            if reply.get("id") == counter:
                if "error" in reply:
                    raise ViewerError(f"DevTools {method} failed: {reply['error']}")
                return reply.get("result", {})

    try:
        await call(
            "Emulation.setDeviceMetricsOverride",
            width=width, height=height, deviceScaleFactor=1, mobile=False,
        )  # fmt: skip
        await call("Page.enable")
        await call("Page.navigate", url=url)
        condition = ready_js or "document.readyState === 'complete'"
        while True:
            res = await call("Runtime.evaluate", expression=condition, returnByValue=True)
            if res.get("result", {}).get("value") is True:
                break
            if time.monotonic() > deadline:
                raise ViewerError(f"the page {url} never satisfied {condition[:120]!r}")
            await asyncio.sleep(0.1)
        await asyncio.sleep(settle)
        shot = await call("Page.captureScreenshot", format="png")
        return base64.b64decode(shot["data"])
    finally:
        ws.close()
