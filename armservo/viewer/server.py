"""The loopback Meshcat server process and the windows that talk to it.

meshcat's own ``meshcat.Visualizer()`` binds its HTTP port on every interface (0.0.0.0
and ::), so this module starts its own server that binds both the ZeroMQ and the HTTP
port to 127.0.0.1 (:func:`start_loopback_server`). :class:`ServerWindow` talks to a
server; :class:`RecordingWindow` stands in for one in headless mode: it keeps the
scene tree in memory and starts a short-lived server only to produce the static HTML.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import meshcat
import umsgpack
import zmq
from meshcat.servers.tree import SceneTree, find_node

__all__ = ["RecordingWindow", "ServerWindow", "start_loopback_server", "stop_process"]

_REQUEST_TIMEOUT_MS = 60_000

# The loopback server, run as ``python -c``: meshcat's ZMQWebSocketBridge with the
# HTTP listener bound to 127.0.0.1 (meshcat binds it to all interfaces). It exits
# by itself when its parent process dies, so a killed run leaks nothing.
_SERVER_SCRIPT = r"""
import os, sys
import tornado.ioloop
import meshcat.servers.zmqserver as zs

class LoopbackBridge(zs.ZMQWebSocketBridge):
    def make_app(self):
        app = super().make_app()
        listen = app.listen
        def listen_loopback(port, **kwargs):
            kwargs.setdefault("address", self.host)
            return listen(port, **kwargs)
        app.listen = listen_loopback
        return app

parent = int(sys.argv[1])
bridge = LoopbackBridge(host="127.0.0.1")
print("zmq_url=" + bridge.zmq_url, flush=True)
print("web_url=" + bridge.web_url, flush=True)
null = os.open(os.devnull, os.O_WRONLY)
os.dup2(null, 1)

def check_parent():
    if os.getppid() != parent:
        bridge.ioloop.stop()

tornado.ioloop.PeriodicCallback(check_parent, 1000).start()
bridge.run()
"""


def start_loopback_server(timeout: float = 30.0) -> tuple[subprocess.Popen, str, str]:
    """Start a meshcat server bound to 127.0.0.1.

    Parameters
    ----------
    timeout : float
        Seconds to wait for the server to print its addresses.

    Returns
    -------
    (subprocess.Popen, str, str)
        The server process, its ZeroMQ address and its web address.

    Raises
    ------
    RuntimeError
        If the server exits or does not answer in time.
    """
    env = dict(os.environ)
    meshcat_site = str(Path(meshcat.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (meshcat_site, env.get("PYTHONPATH")) if p)
    proc = subprocess.Popen(
        [sys.executable, "-u", "-c", _SERVER_SCRIPT, str(os.getpid())],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        env=env,
        start_new_session=True,  # a Ctrl-C in the caller's terminal is the caller's
    )
    urls: dict[str, str] = {}
    deadline = time.monotonic() + timeout
    assert proc.stdout is not None
    while len(urls) < 2:
        line = proc.stdout.readline().decode("utf-8").strip()
        if "=" in line:
            key, value = line.split("=", 1)
            urls[key] = value
        elif proc.poll() is not None or time.monotonic() > deadline:
            stop_process(proc)
            raise RuntimeError(f"the meshcat server did not start (exit code {proc.poll()})")
    proc.stdout.close()
    return proc, urls["zmq_url"], urls["web_url"]


def stop_process(proc: subprocess.Popen | None) -> None:
    """Terminate a process (kill it after 5 s) and reap it; None or exited: nothing."""
    if proc is None or proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


class ServerWindow(meshcat.visualizer.ViewerWindow):
    """A meshcat window talking to a server, which it may own (then it stops it)."""

    def __init__(
        self, zmq_url: str, server_proc: subprocess.Popen | None = None, web_url: str | None = None
    ) -> None:
        # ViewerWindow.__init__ would print the URL: set its fields ourselves.
        self.server_proc = server_proc
        self.zmq_url = zmq_url
        self.zmq_socket = None
        self.connect_zmq()
        if web_url is None:
            web_url = self.request_web_url()
            self.connect_zmq()  # meshcat reconnects after asking for the URL too
        self.web_url = web_url

    def connect_zmq(self) -> None:
        """(Re)open the request socket, with a reply timeout."""
        if self.zmq_socket is not None:
            self.zmq_socket.close(linger=0)
        self.zmq_socket = self.context.socket(zmq.REQ)
        self.zmq_socket.setsockopt(zmq.LINGER, 0)
        self.zmq_socket.setsockopt(zmq.RCVTIMEO, _REQUEST_TIMEOUT_MS)
        self.zmq_socket.connect(self.zmq_url)

    def send_frames(self, frames: list[bytes]) -> None:
        """Send one raw command (type, path, msgpack data) and wait for the reply."""
        self.zmq_socket.send_multipart(frames)
        self.zmq_socket.recv()

    def close(self) -> None:
        """Close the socket and stop the server if this window owns it."""
        if self.zmq_socket is not None:
            self.zmq_socket.close(linger=0)
            self.zmq_socket = None
        stop_process(self.server_proc)


class RecordingWindow:
    """Headless stand-in for a meshcat window: keeps the scene tree in memory.

    It mirrors the server's bookkeeping (the last transform, object and properties of
    each node) and only starts a loopback server when the static HTML is asked for.
    """

    server_proc = None
    web_url = None

    def __init__(self) -> None:
        self.tree = SceneTree()

    def send(self, command: Any) -> None:
        """Apply one meshcat command (anything with ``lower()``) to the in-memory tree."""
        data = command.lower()
        path = [p for p in data["path"].split("/") if p]
        frames = [data["type"].encode("utf-8"), data["path"].encode("utf-8"), umsgpack.packb(data)]
        kind = data["type"]
        if kind == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                self.tree = SceneTree()
            return
        node = find_node(self.tree, path)
        if kind == "set_transform":
            node.transform = frames
        elif kind == "set_object":
            node.object = frames
            node.properties = []
        elif kind == "set_property":
            node.properties.append(frames)
        elif kind == "set_animation":
            node.animation = frames
        else:  # pragma: no cover - meshcat has no other scene command
            raise ValueError(f"unsupported meshcat command {kind!r}")

    def _walk(self):
        stack = [self.tree]
        while stack:
            node = stack.pop()
            yield node
            stack.extend(reversed(list(node.values())))

    def get_scene(self) -> str:
        """Replay the tree into a short-lived loopback server and return its HTML."""
        proc, zmq_url, web_url = start_loopback_server()
        window = ServerWindow(zmq_url, proc, web_url)
        try:
            for node in self._walk():
                for frames in [node.object] + node.properties + [node.transform, node.animation]:
                    if frames is not None:
                        window.send_frames(frames)
            return window.get_scene()
        finally:
            window.close()

    def close(self) -> None:
        """Forget the scene."""
        self.tree = SceneTree()
