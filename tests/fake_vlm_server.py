"""A local OpenAI-compatible chat-completions server for tests (loopback only).

It replies to ``POST /v1/chat/completions`` from a queue of :class:`Reply`
objects, in order, and records every request (path, headers, parsed JSON body).
When the queue is empty it answers HTTP 500 "no recorded reply left", so a test
that makes more calls than it planned fails loudly. Or it replies by a ``rule``:
``rule(request_number, body) -> Reply`` (0-based count, parsed JSON body), for tests
that cannot know how many calls come (one per simulated rollout, say). Use it as a context manager;
leaving it stops the server and its threads."""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any


@dataclass
class Reply:
    """One recorded answer: HTTP ``status``, ``body`` (dict → JSON, str/bytes
    verbatim), sent after ``delay_s`` seconds."""

    status: int = 200
    body: Any = None
    delay_s: float = 0.0
    headers: dict[str, str] = field(default_factory=dict)


def chat(content: str) -> Reply:
    """A well-formed chat-completions answer whose message text is ``content``."""
    return Reply(200, {"id": "fake-1", "object": "chat.completion", "model": "fake",
                       "choices": [{"index": 0, "message": {"role": "assistant", "content": content},
                                    "finish_reason": "stop"}]})


@dataclass
class Recorded:
    path: str
    headers: dict[str, str]
    body: Any


class FakeVLMServer:
    def __init__(self, replies: list[Reply] | None = None, *, echo_authorization: bool = False, rule=None):
        self.replies: list[Reply] = list(replies or [])
        self.rule = rule
        self.requests: list[Recorded] = []
        self.echo_authorization = echo_authorization
        self._lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):  # keep test output clean
                pass

            def do_POST(self):
                length = int(self.headers.get("Content-Length", 0))
                raw = self.rfile.read(length)
                try:
                    body = json.loads(raw)
                except json.JSONDecodeError:
                    body = raw
                with server._lock:
                    server.requests.append(Recorded(self.path, dict(self.headers.items()), body))
                    if server.rule is not None:
                        reply = server.rule(len(server.requests) - 1, body)
                    else:
                        reply = server.replies.pop(0) if server.replies else Reply(500, "no recorded reply left")
                if self.path != "/v1/chat/completions":
                    reply = Reply(404, {"error": {"message": f"unknown path {self.path}"}})
                payload = reply.body
                if server.echo_authorization and reply.status >= 400:
                    payload = {"error": {"message": f"bad credentials: {self.headers.get('Authorization')}"}}
                data = payload if isinstance(payload, bytes) else (
                    payload.encode() if isinstance(payload, str) else json.dumps(payload).encode())
                time.sleep(reply.delay_s)
                try:
                    self.send_response(reply.status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    for k, v in reply.headers.items():
                        self.send_header(k, v)
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):  # the client gave up (timeout test)
                    pass

        self._httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._httpd.daemon_threads = True
        self._httpd.block_on_close = False
        self._thread = threading.Thread(target=self._httpd.serve_forever, kwargs={"poll_interval": 0.05},
                                        daemon=True)

    @property
    def base_url(self) -> str:
        host, port = self._httpd.server_address[:2]
        return f"http://{host}:{port}/v1"

    def __enter__(self) -> "FakeVLMServer":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=2.0)
