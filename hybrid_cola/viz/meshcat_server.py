"""A meshcat 0.3.2 server that listens on the loopback interface only.

meshcat's own launcher (`python -m meshcat.servers.zmqserver`) binds its ZMQ socket to 127.0.0.1
but lets tornado's web server listen on every interface (0.0.0.0 and ::), so anyone on the network
can open the page and read the scene. This module runs the same `ZMQWebSocketBridge` with the web
server bound to `HOST` as well.

Run as a script (`python -u hybrid_cola/viz/meshcat_server.py`; `start_server` does it): it prints

    zmq_url=tcp://127.0.0.1:<zmq port>
    web_url=http://127.0.0.1:<web port>/static/

on stdout (the two lines meshcat's launcher prints), then serves until it is killed or its stdin
reaches end-of-file (the process that started it exited). Everything printed after the two lines
goes to stderr.

Only the standard library, tornado, zmq and meshcat are imported, so that the server starts fast.
"""

from __future__ import annotations

import atexit
import os
import select
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

HOST = "127.0.0.1"
_STDERR_TAIL_CHARS = 2000
_RUNNING: set[subprocess.Popen] = set()  # servers started by this process and not stopped yet


class ServerStartError(RuntimeError):
    """The meshcat server process did not print its URLs in time, or exited first."""


def _bridge_classes():
    """(LoopbackApplication, LoopbackBridge): imported lazily, the user's process needs neither."""
    with warnings.catch_warnings():  # meshcat 0.3.2 imports the deprecated zmq.eventloop.ioloop
        warnings.simplefilter("ignore", DeprecationWarning)
        import tornado.web
        from meshcat.servers import zmqserver

    class LoopbackApplication(tornado.web.Application):
        """tornado Application whose `listen(port)` binds `bind_address` (meshcat passes no address)."""

        def __init__(self, bind_address: str, handlers: list):
            super().__init__(handlers)
            self.bind_address = bind_address

        def listen(self, port: int, address: str | None = None, **kwargs):
            if address not in (None, self.bind_address):
                raise ValueError(f"this server listens on {self.bind_address} only, not {address}")
            return super().listen(port, address=self.bind_address, **kwargs)

    class LoopbackBridge(zmqserver.ZMQWebSocketBridge):
        """meshcat's bridge with its web server on `HOST` (its ZMQ socket binds `host` already)."""

        def __init__(self) -> None:
            super().__init__(zmq_url=None, host=HOST, port=None)

        def make_app(self):
            # the handlers of meshcat 0.3.2's ZMQWebSocketBridge.make_app
            return LoopbackApplication(self.host, [
                (r"/static/(.*)", zmqserver.StaticFileHandlerNoCache,
                 {"path": zmqserver.VIEWER_ROOT, "default_filename": zmqserver.VIEWER_HTML}),
                (r"/", zmqserver.WebSocketHandler, {"bridge": self}),
            ])

    return LoopbackApplication, LoopbackBridge


def main() -> None:
    """Serve on 127.0.0.1 until killed or until stdin closes."""
    _, LoopbackBridge = _bridge_classes()
    bridge = LoopbackBridge()
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # nobody reads stdout any more

    def on_stdin(fd: int, events: int) -> None:
        if not os.read(fd, 4096):  # end-of-file: the parent process is gone
            bridge.ioloop.stop()

    bridge.ioloop.add_handler(sys.stdin.fileno(), on_stdin, bridge.ioloop.READ)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


def start_server(timeout_s: float = 30.0) -> tuple[subprocess.Popen, str, str]:
    """Start this module as a subprocess and wait for its URLs.

    The subprocess runs in its own session (a Ctrl-C in the terminal does not reach it); it is
    killed at interpreter exit unless `stop_server` stopped it before, and it exits by itself when
    this process dies (its stdin, a pipe from this process, closes).

    Args:
        timeout_s: give up when the two URL lines have not arrived within this time (s).

    Returns:
        (process, zmq_url "tcp://127.0.0.1:<port>", web_url "http://127.0.0.1:<port>/static/").

    Raises:
        ServerStartError: the server exited or stayed silent; the message ends with its stderr.
    """
    import meshcat  # only to put its folder on the child's PYTHONPATH, as meshcat's launcher does

    env = dict(os.environ)
    meshcat_parent = str(Path(meshcat.__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join([meshcat_parent] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    stderr_file = tempfile.TemporaryFile()
    proc = subprocess.Popen([sys.executable, "-u", str(Path(__file__).resolve())], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=stderr_file, env=env, start_new_session=True)
    proc.stderr_file = stderr_file  # closed by stop_server
    _RUNNING.add(proc)
    try:
        lines = _read_url_lines(proc, timeout_s)
    except ServerStartError:
        stop_server(proc)
        raise
    return proc, lines["zmq_url"], lines["web_url"]


def _read_url_lines(proc: subprocess.Popen, timeout_s: float) -> dict[str, str]:
    """{"zmq_url": ..., "web_url": ...} from the server's stdout, read without blocking past timeout_s."""
    fd = proc.stdout.fileno()
    deadline = time.monotonic() + timeout_s
    buffer = b""
    while True:
        lines = dict(line.split("=", 1) for line in buffer.decode("utf-8", "replace").splitlines() if "=" in line)
        if "zmq_url" in lines and "web_url" in lines:
            return lines
        left_s = deadline - time.monotonic()
        if left_s <= 0:
            raise ServerStartError(f"the meshcat server printed no URLs within {timeout_s:g} s{_stderr_tail(proc)}")
        ready, _, _ = select.select([fd], [], [], left_s)
        if ready:
            chunk = os.read(fd, 4096)
            if not chunk:  # stdout closed before both lines: the server is exiting
                proc.wait(timeout=5)
                raise ServerStartError(f"the meshcat server exited with code {proc.returncode}{_stderr_tail(proc)}")
            buffer += chunk


def _stderr_tail(proc: subprocess.Popen) -> str:
    f = getattr(proc, "stderr_file", None)
    if f is None or f.closed:
        return ""
    f.seek(0)
    text = f.read().decode("utf-8", "replace").strip()
    return f": {text[-_STDERR_TAIL_CHARS:]}" if text else ""


def stop_server(proc: subprocess.Popen) -> None:
    """Kill a server started by `start_server` (if still running) and close its pipes. Idempotent."""
    _RUNNING.discard(proc)
    if proc.poll() is None:
        proc.kill()
        proc.wait(timeout=10)
    for f in (proc.stdin, proc.stdout, getattr(proc, "stderr_file", None)):
        if f is not None and not f.closed:
            f.close()


@atexit.register
def _stop_all() -> None:
    for proc in list(_RUNNING):
        stop_server(proc)


if __name__ == "__main__":
    main()
