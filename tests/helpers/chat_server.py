"""A real HTTP server on 127.0.0.1 that speaks the chat-completions protocol,
scripted per request, for the tests of the OpenAI-compatible client.

Each request takes the next step of the script:
  ("content", text)            200 with a chat completion whose content is text
  ("status", code[, headers])  that status with a JSON error body
  ("sleep", seconds, text)     wait, then answer like "content"
  ("garbage", bytes)           200 with a body that is not a chat completion
  ("auto",)                    a valid answer made from the request's JSON schema
When the script is used up, every request gets ("auto",).
"""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


def from_schema(schema: dict, text: str = "ok"):
    """The simplest value that satisfies a strict JSON schema (strings: text)."""
    if "anyOf" in schema:
        return from_schema(schema["anyOf"][0], text)
    if "enum" in schema:
        return schema["enum"][0]
    t = schema.get("type")
    if t == "object":
        return {k: from_schema(v, text) for k, v in schema.get("properties", {}).items()}
    if t == "array":
        return []
    if t == "string":
        return text
    if t == "integer":
        return 0
    if t == "boolean":
        return False
    return None


class ChatServer:
    def __init__(self, script: list[tuple] | None = None, text: str = "ok"):
        self.script = list(script or [])
        self.text = text
        self.requests: list[dict] = []
        self.headers: list[dict] = []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):  # keep test output clean
                pass

            def do_POST(self):
                length = int(self.headers.get("content-length", 0))
                body = json.loads(self.rfile.read(length) or b"{}")
                server.requests.append(body)
                server.headers.append(dict(self.headers))
                if self.path.rstrip("/") != "/v1/chat/completions":
                    return self._send(404, {"error": {"message": f"no route {self.path}"}})
                step = server.script.pop(0) if server.script else ("auto",)
                kind = step[0]
                if kind == "status":
                    return self._send(step[1], {"error": {"message": f"scripted {step[1]}"}},
                                      step[2] if len(step) > 2 else {})
                if kind == "garbage":
                    return self._send_raw(200, step[1])
                if kind == "sleep":
                    time.sleep(step[1])
                    return self._completion(body, step[2])
                if kind == "content":
                    return self._completion(body, step[1])
                schema = body.get("response_format", {}).get("json_schema", {}).get("schema", {})
                return self._completion(body, json.dumps(from_schema(schema, server.text)))

            def _completion(self, body, content):
                try:
                    self._send(200, {
                        "id": "chatcmpl-test", "object": "chat.completion", "created": int(time.time()),
                        "model": body.get("model", "test"),
                        "choices": [{"index": 0, "finish_reason": "stop",
                                     "message": {"role": "assistant", "content": content}}],
                        "usage": {"prompt_tokens": 100, "completion_tokens": 20, "total_tokens": 120},
                    })
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up first (a timeout test)

            def _send(self, code, obj, headers=None):
                self._send_raw(code, json.dumps(obj).encode(), headers)

            def _send_raw(self, code, data, headers=None):
                self.send_response(code)
                self.send_header("content-type", "application/json")
                self.send_header("content-length", str(len(data)))
                for k, v in (headers or {}).items():
                    self.send_header(k, v)
                self.end_headers()
                self.wfile.write(data)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.port = self.httpd.server_address[1]
        self.base_url = f"http://127.0.0.1:{self.port}/v1"
        self._thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def __enter__(self) -> ChatServer:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


if __name__ == "__main__":  # run standalone: python tests/helpers/chat_server.py
    with ChatServer() as s:
        print(s.base_url, flush=True)
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            pass
