"""Headless Chromium (Debian's ``chromium``) driven over the DevTools protocol, for tests that check
what a web page shows: open a URL, run JavaScript in the page, wait for a condition, screenshot.

The protocol runs over a websocket (aiohttp's client); the browser gets a throwaway profile and is
killed on exit. ``ensure_chromium`` apt-installs the browser when it is missing (CI starts bare).
"""
from __future__ import annotations

import asyncio
import base64
import itertools
import json
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

INSTALL = ("apt-get install -y -qq --no-install-recommends chromium || "
           "{ apt-get update -qq && apt-get install -y -qq --no-install-recommends chromium; }")


def ensure_chromium() -> str:
    path = shutil.which("chromium")
    if path is None:
        done = subprocess.run(["bash", "-c", INSTALL], capture_output=True, text=True)
        path = shutil.which("chromium")
        assert path is not None, f"could not apt-get chromium: {done.stderr[-2000:]}"
    return path


class Chromium:
    """``async with Chromium() as page``: one tab of a fresh headless browser."""

    def __init__(self, width: int = 1600, height: int = 1000):
        self.width, self.height, self._ids = width, height, itertools.count(1)

    async def __aenter__(self) -> Chromium:
        import aiohttp

        self._profile = tempfile.mkdtemp(prefix="chromium-")
        self._process = await asyncio.create_subprocess_exec(
            ensure_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
            f"--window-size={self.width},{self.height}", "--remote-debugging-port=0",
            f"--user-data-dir={self._profile}", "about:blank",
            stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE)
        port = await self._devtools_port()
        self._http = aiohttp.ClientSession()
        async with self._http.get(f"http://127.0.0.1:{port}/json/list") as response:
            page = next(t for t in await response.json() if t["type"] == "page")
        self._ws = await self._http.ws_connect(page["webSocketDebuggerUrl"], max_msg_size=0)
        await self.send("Emulation.setDeviceMetricsOverride", width=self.width, height=self.height,
                        deviceScaleFactor=1, mobile=False)
        await self.send("Page.enable")
        return self

    async def _devtools_port(self, timeout: float = 30) -> int:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            line = await asyncio.wait_for(self._process.stderr.readline(), deadline - time.monotonic())
            found = re.search(rb"DevTools listening on ws://[^:]+:(\d+)/", line)
            if found:
                return int(found.group(1))
            assert line, "chromium exited before it opened its DevTools port"
        raise TimeoutError("chromium did not open its DevTools port")

    async def __aexit__(self, *exc) -> None:
        try:
            await self._ws.close()
            await self._http.close()
        finally:
            self._process.kill()
            await self._process.wait()
            shutil.rmtree(self._profile, ignore_errors=True)

    async def send(self, method: str, **params) -> dict:
        """One protocol command; its result (events that arrive meanwhile are dropped)."""
        message_id = next(self._ids)
        await self._ws.send_str(json.dumps({"id": message_id, "method": method, "params": params}))
        while True:
            reply = json.loads((await self._ws.receive()).data)
            if reply.get("id") == message_id:
                assert "error" not in reply, (method, reply["error"])
                return reply["result"]

    async def goto(self, url: str) -> None:
        await self.send("Page.navigate", url=url)

    async def evaluate(self, expression: str):
        result = await self.send("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        assert "exceptionDetails" not in result, (expression, result["exceptionDetails"])
        return result["result"].get("value")

    async def wait_for(self, expression: str, timeout: float = 60):
        """Polls ``expression`` in the page until it is truthy; returns its value."""
        deadline = time.monotonic() + timeout
        guarded = f"(() => {{ try {{ return ({expression}); }} catch (e) {{ return false; }} }})()"  # mid-load
        while True:
            value = await self.evaluate(guarded)
            if value:
                return value
            if time.monotonic() > deadline:
                text = await self.evaluate("document.body ? document.body.innerText.slice(0, 3000) : ''")
                raise TimeoutError(f"{expression} stayed false; the page shows:\n{text}")
            await asyncio.sleep(0.5)

    async def text(self) -> str:
        return await self.evaluate("document.body.innerText")

    async def screenshot(self, path: Path) -> Path:
        data = (await self.send("Page.captureScreenshot", format="png"))["data"]
        path.write_bytes(base64.b64decode(data))
        return path
