"""The offline model behind an OpenAI-compatible endpoint (``mhri-replay llm-server``).

One loaded model answers many runs: start the server once, then point ``eval``,
``replay`` and ``diff`` at it with ``--llm-url``. It speaks the part of the OpenAI
chat API the LLM method uses (``POST /v1/chat/completions``, ``GET /v1/models``),
always greedy, one generation at a time, with structured output for enum schemas
(``response_format`` json_schema: the answer is constrained to one of the values), and
listens on 127.0.0.1 only: nothing is served to other machines.

Every request is untrusted, and each check is a small method of ``ChatHandler``, in
the order a POST meets them: its Host and Origin (``_foreign``), path, content type,
length, the body (``_body``: at most ``MAX_REQUEST_BYTES``, JSON), the request's fields
(``check_request``: at most 200 messages, 1..256 new tokens, a ``response_format``
schema of one level and at most ``MAX_CHOICES`` answers of ``MAX_CHOICE_CHARS``
characters each, counted on the answers themselves), the prompt's size before the
tokenizer runs and in tokens before anything is generated, then a bounded wait for
the model (``MAX_WAITING``; more get 503) and a deadline for the whole request
(``request_timeout_s``; a generation past it is cut short, finish_reason "length").

Connections (``ChatServer``): a connection's request line, headers and body must all
arrive within ``read_timeout_s`` (``READ_TIMEOUT_S`` unless ``--read-timeout`` says)
however slowly they trickle (one deadline, not a time-out a packet), and an idle
keep-alive connection is closed after it too. At most
``MAX_CONNECTIONS`` are open, and a peer (its address and, from /proc/net/tcp, the user
that owns its socket) holds at most ``MAX_PEER_CONNECTIONS`` of them. When a new
connection finds no slot, an idle one (still reading its request, or kept alive
between requests) is closed for it, the peer's own first when it is over its share,
the longest idle first; when none is idle, the newcomer gets 503 with ``Retry-After``,
never a silent close.

A web page the user opens cannot drive it (as Jupyter's Host and Origin checks and
Ollama's allowed origins guard theirs): the Host header must name 127.0.0.1 or
localhost with the server's own port (DNS rebinding gives another name), an Origin
header, when sent, must be that same origin, and a POST must be ``application/json``
(a page can send text/plain without asking the server first).
"""

from __future__ import annotations

import contextlib
import json
import select
import socket
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from mhri_replay.core.errors import LlmError
from mhri_replay.llm.local import ClientGone, LocalChat, PromptTooLong
from mhri_replay.llm.prompt import schema_choices

HOST = "127.0.0.1"  # loopback only, by design
LOCAL_NAMES = ("127.0.0.1", "localhost")
MAX_REQUEST_BYTES = 1 << 20
MAX_PROMPT_TOKENS = 2048  # the LLM method's prompts are a few hundred tokens
CHARS_PER_TOKEN = 16  # no token spells more: a cheap bound before the tokenizer runs
REQUEST_TIMEOUT_S = 60.0
MAX_WAITING = 8  # requests waiting for the model; more are told to come back (503)
READ_TIMEOUT_S = 10  # to send a request's headers and body, however slowly it trickles
MAX_CONNECTIONS = 32  # open at once
MAX_PEER_CONNECTIONS = 24  # of them, one peer's: another always finds 8
RETRY_AFTER_S = 1  # told to a connection that finds no slot
MAX_CHOICES = 64  # answers a response_format's enum may list (a class a group of humans)
MAX_CHOICE_CHARS = 256  # an answer's characters, as the schema lists it (not JSON-encoded)
MAX_MESSAGES = 200
MAX_NEW_TOKENS = 256
DEFAULT_NEW_TOKENS = 16
ROLES = ("system", "user", "assistant")


class BadRequest(Exception):
    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


def _answer(choice: str) -> str:
    """The answer a JSON-encoded choice stands for: the string itself, or the one value
    of an object (``schema_choices`` encodes both)."""
    value = json.loads(choice)
    return value if isinstance(value, str) else str(next(iter(value.values())))


def response_choices(body: dict[str, Any]) -> list[str] | None:
    """The answers a request's ``response_format`` allows; None when it allows any text."""
    rf = body.get("response_format")
    if rf is None or (isinstance(rf, dict) and rf.get("type") == "text"):
        return None
    if not (
        isinstance(rf, dict)
        and rf.get("type") == "json_schema"
        and isinstance(rf.get("json_schema"), dict)
    ):
        raise BadRequest(
            400,
            "response_format must be {type: text} or {type: json_schema, "
            "json_schema: {schema: ...}}",
        )
    choices = schema_choices(rf["json_schema"].get("schema"))
    if choices is None:
        raise BadRequest(
            400,
            "this server follows only a string enum schema, or an object "
            "with one string enum property",
        )
    if len(choices) > MAX_CHOICES or any(len(_answer(c)) > MAX_CHOICE_CHARS for c in choices):
        raise BadRequest(
            413,
            f"the schema's enum may list at most {MAX_CHOICES} answers of "
            f"at most {MAX_CHOICE_CHARS} characters",
        )
    return choices


def check_request(
    body: dict[str, Any], served: str
) -> tuple[list[dict[str, str]], int, list[str] | None]:
    """(messages, max new tokens, the allowed answers) of a chat completion request;
    BadRequest otherwise."""
    if not isinstance(body, dict):
        raise BadRequest(400, "the body is not a JSON object")
    model = body.get("model", served)
    if model != served:
        raise BadRequest(404, f"model '{model}' is not served here; this server has '{served}'")
    if body.get("stream"):
        raise BadRequest(400, "streaming is not supported; send stream: false")
    messages = body.get("messages")
    if not isinstance(messages, list) or not 1 <= len(messages) <= MAX_MESSAGES:
        raise BadRequest(400, f"messages must be a list of 1..{MAX_MESSAGES} messages")
    for m in messages:
        if not (
            isinstance(m, dict) and m.get("role") in ROLES and isinstance(m.get("content"), str)
        ):
            raise BadRequest(
                400, f"each message needs a role ({', '.join(ROLES)}) and a text content"
            )
    n = body.get("max_tokens", body.get("max_completion_tokens", DEFAULT_NEW_TOKENS))
    if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= MAX_NEW_TOKENS:
        raise BadRequest(400, f"max_tokens must be an integer in 1..{MAX_NEW_TOKENS}")
    return (
        [{"role": m["role"], "content": m["content"]} for m in messages],
        n,
        response_choices(body),
    )


def allowed_host(host: str | None, port: int) -> bool:
    """A Host (or an Origin's host) that names this server: 127.0.0.1 or localhost with
    its own port."""
    return host in {f"{name}:{port}" for name in LOCAL_NAMES}


def socket_owner(local: tuple[str, int], remote: tuple[str, int]) -> int | None:
    """The user id that owns the client end of a loopback TCP connection (the line of
    /proc/net/tcp whose local address is the client's ``remote`` and whose remote
    address is this server's ``local``); None where it cannot be told."""

    def hexaddr(addr: tuple[str, int]) -> str:
        ip = socket.inet_aton(addr[0])
        return f"{int.from_bytes(ip, 'little'):08X}:{addr[1]:04X}"

    want = (hexaddr(remote), hexaddr(local))
    try:
        with open("/proc/net/tcp", encoding="ascii") as f:
            for line in f:
                parts = line.split()
                if len(parts) > 7 and (parts[1], parts[2]) == want:
                    return int(parts[7])
    except (OSError, ValueError):
        return None
    return None


@dataclass
class Slot:
    """One open connection: its peer, and since when it has been idle (None: a request
    is being answered)."""

    peer: tuple[str, int | None]
    sock: socket.socket
    idle_since: float | None = field(default_factory=time.monotonic)


class ChatServer(ThreadingHTTPServer):
    """A thread a connection, at most ``MAX_CONNECTIONS`` at once and
    ``MAX_PEER_CONNECTIONS`` a peer; idle connections give way to new ones, and a
    connection that finds no slot gets 503 with Retry-After (the module docstring)."""

    daemon_threads = True
    # the listen backlog: a burst of connections waits to be admitted or refused, not
    # dropped for the kernel to retry a second later (socketserver's default is 5)
    request_queue_size = 2 * MAX_CONNECTIONS

    def __init__(
        self,
        chat: LocalChat,
        port: int,
        max_prompt_tokens: int = MAX_PROMPT_TOKENS,
        request_timeout_s: float = REQUEST_TIMEOUT_S,
        read_timeout_s: float = READ_TIMEOUT_S,
    ):
        self.chat = chat
        self.max_prompt_tokens = max_prompt_tokens
        self.request_timeout_s = request_timeout_s
        self.read_timeout_s = read_timeout_s
        self.waiting = threading.BoundedSemaphore(MAX_WAITING)
        self.slots: dict[int, Slot] = {}  # by id() of the connection's socket
        self.lock = threading.Lock()
        super().__init__((HOST, port), ChatHandler)

    # -- slots -----------------------------------------------------------------------------
    def _peer(self, request: socket.socket, client_address: Any) -> tuple[str, int | None]:
        return client_address[0], socket_owner(self.server_address[:2], client_address[:2])

    def _victim(self, peer: tuple[str, int | None]) -> Slot | None:
        """The idle slot to close for a newcomer of ``peer``, or None: the peer's own
        longest idle when it holds its share, else anyone's longest idle."""
        mine = [s for s in self.slots.values() if s.peer == peer]
        pool = (
            mine
            if len(mine) >= MAX_PEER_CONNECTIONS
            else (list(self.slots.values()) if len(self.slots) >= MAX_CONNECTIONS else None)
        )
        if pool is None:
            return None
        idle = [s for s in pool if s.idle_since is not None]
        return min(idle, key=lambda s: s.idle_since or 0.0) if idle else None

    def _admit(self, request: socket.socket, peer: tuple[str, int | None]) -> bool:
        with self.lock:
            full = (
                len(self.slots) >= MAX_CONNECTIONS
                or sum(s.peer == peer for s in self.slots.values()) >= MAX_PEER_CONNECTIONS
            )
            if full:
                victim = self._victim(peer)
                if victim is None:
                    return False
                self.slots.pop(id(victim.sock), None)
                with contextlib.suppress(OSError):
                    victim.sock.shutdown(socket.SHUT_RDWR)  # its thread ends on EOF
            self.slots[id(request)] = Slot(peer, request)
            return True

    def slot(self, request: socket.socket) -> Slot | None:
        return self.slots.get(id(request))

    def _refuse(self, request: socket.socket) -> None:
        """503 with Retry-After, then the connection closed."""
        body = json.dumps(
            {
                "error": {
                    "message": f"all {MAX_CONNECTIONS} connections are busy; "
                    f"retry after {RETRY_AFTER_S} s",
                    "type": "server_busy",
                    "code": 503,
                }
            }
        ).encode()
        head = (
            f"HTTP/1.1 503 Service Unavailable\r\nRetry-After: {RETRY_AFTER_S}\r\n"
            f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n"
            "Connection: close\r\n\r\n"
        ).encode()
        with contextlib.suppress(OSError):
            request.settimeout(1.0)  # a reply of a few hundred bytes: the buffer takes it
            request.sendall(head + body)
        self.shutdown_request(request)

    def process_request(self, request: Any, client_address: Any) -> None:
        if not self._admit(request, self._peer(request, client_address)):
            self._refuse(request)
            return
        try:
            super().process_request(request, client_address)
        except BaseException:
            self._release(request)
            raise

    def process_request_thread(self, request: Any, client_address: Any) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._release(request)

    def _release(self, request: socket.socket) -> None:
        with self.lock:
            slot = self.slots.get(id(request))
            if slot is not None and slot.sock is request:
                del self.slots[id(request)]


class ChatHandler(BaseHTTPRequestHandler):
    """One connection's requests; each check of the module docstring is one method."""

    server: ChatServer
    protocol_version = "HTTP/1.1"
    timeout = READ_TIMEOUT_S  # a client that trickles its request is dropped (the server's)

    def setup(self) -> None:
        self.timeout = self.server.read_timeout_s
        super().setup()

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 (stdlib name)
        pass  # one line a request would drown the run's own output

    # -- the connection --------------------------------------------------------------------
    def handle_one_request(self) -> None:
        """One request, whose request line, headers and body must all arrive within
        the server's read_timeout_s (``timeout`` alone bounds each wait for a packet: a byte every
        few seconds would hold the connection for minutes); an idle keep-alive
        connection is closed after it too, and is idle (may give way) until it is read."""
        self._cut_off = False
        self._set_idle(True)
        self._timer = threading.Timer(self.server.read_timeout_s, self._cut)
        self._timer.daemon = True
        self._timer.start()
        try:
            super().handle_one_request()
        except OSError:  # cut off at the deadline, given way, or the client went away
            self.close_connection = True
        finally:
            self._timer.cancel()
        if self._cut_off:
            self.close_connection = True

    def _set_idle(self, idle: bool) -> None:
        with self.server.lock:  # not given way to while it turns busy
            slot = self.server.slot(self.connection)
            if slot is not None:
                slot.idle_since = time.monotonic() if idle else None

    def finish(self) -> None:
        with contextlib.suppress(OSError):  # a connection cut off or closed by the client
            super().finish()

    def _cut(self) -> None:
        self._cut_off = True
        with contextlib.suppress(OSError):
            self.connection.shutdown(socket.SHUT_RDWR)

    def _read(self) -> None:
        """The request has been read: generating is bounded by its own deadline, and the
        connection no longer gives way to a newcomer."""
        self._timer.cancel()
        self._set_idle(False)

    def _gone(self) -> bool:
        """The client closed its connection (a time-out on its side)."""
        try:
            ready, _, _ = select.select([self.connection], [], [], 0)
            return bool(ready) and not self.connection.recv(1, socket.MSG_PEEK)
        except OSError:
            return True

    # -- replies ---------------------------------------------------------------------------
    def _send(self, status: int, payload: dict[str, Any]) -> None:
        data = json.dumps(payload).encode()
        # A client that stopped waiting (its time-out) is not told anything.
        with contextlib.suppress(BrokenPipeError, ConnectionResetError):
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            if status == 503:
                self.send_header("Retry-After", str(RETRY_AFTER_S))
            self.end_headers()
            self.wfile.write(data)

    def _error(self, status: int, message: str) -> None:
        self._send(
            status, {"error": {"message": message, "type": "invalid_request_error", "code": status}}
        )

    # -- the checks, in order --------------------------------------------------------------
    def _foreign(self) -> bool:
        """Refuse (403) a request a web page could have made: another Host (DNS
        rebinding) or another Origin."""
        port = self.server.server_address[1]
        origin = self.headers.get("Origin")
        if not allowed_host(self.headers.get("Host"), port):
            self._error(403, f"the Host header must be 127.0.0.1:{port} or localhost:{port}")
            return True
        if origin is not None and not (
            origin.startswith("http://")
            and allowed_host(origin.removeprefix("http://").rstrip("/"), port)
        ):
            self._error(403, "requests from web pages are not served")
            return True
        return False

    def _length(self) -> int | None:
        """The body's length, when the path, content type and Content-Length are right."""
        if self.path.rstrip("/") != "/v1/chat/completions":
            self._error(404, f"no such path {self.path}; post to /v1/chat/completions")
            return None
        ctype = (self.headers.get("Content-Type") or "").split(";", 1)[0].strip().lower()
        if ctype != "application/json":
            self._error(415, "the body must be sent as application/json")
            return None
        try:
            length = int(self.headers.get("Content-Length", ""))
        except ValueError:
            self._error(411, "a Content-Length header is required")
            return None
        if not 0 < length <= MAX_REQUEST_BYTES:
            self._error(413, f"the body must be 1..{MAX_REQUEST_BYTES} bytes")
            return None
        return length

    def _body(self, length: int) -> tuple[list[dict[str, str]], int, list[str] | None] | None:
        """The request's messages, new tokens and allowed answers, read and checked."""
        try:
            raw = self.rfile.read(length)
            self._read()
            if self._cut_off or len(raw) < length:
                self.close_connection = True
                return None  # cut off at the read deadline: the connection is closed
            request = check_request(json.loads(raw), self.server.chat.name)
        except (ValueError, RecursionError):
            self._error(400, "the body is not JSON")
            return None
        except BadRequest as e:
            self._error(e.status, str(e))
            return None
        except TimeoutError:
            self._error(408, f"the body did not arrive within {self.server.read_timeout_s:g} s")
            return None
        chars = sum(len(m["content"]) for m in request[0])
        limit = self.server.max_prompt_tokens
        if chars > CHARS_PER_TOKEN * limit:
            self._error(413, f"the prompt is {chars:,} characters, more than {limit} tokens can be")
            return None
        return request

    def _generate(
        self,
        messages: list[dict[str, str]],
        max_tokens: int,
        choices: list[str] | None,
        deadline: float,
    ) -> tuple[str, str, int] | None:
        """(text, finish reason, prompt tokens), after a bounded wait for the model."""
        srv = self.server
        if not srv.waiting.acquire(blocking=False):
            self._error(503, f"{MAX_WAITING} requests are waiting already; try again later")
            return None
        try:
            return srv.chat.generate(
                messages, max_tokens, choices, srv.max_prompt_tokens, deadline, self._gone
            )
        except ClientGone:
            return None  # nobody is waiting for the answer
        except PromptTooLong as e:
            self._error(
                413,
                f"the prompt is {e.args[0]} tokens, more than the "
                f"{srv.max_prompt_tokens} this server takes",
            )
        except TimeoutError:
            self._error(
                503,
                f"the model was busy for the whole {srv.request_timeout_s:g} s "
                "deadline; try again later",
            )
        finally:
            srv.waiting.release()
        return None

    # -- the methods -----------------------------------------------------------------------
    def do_GET(self) -> None:  # noqa: N802 (stdlib name)
        self._read()
        if self._foreign():
            return
        if self.path.rstrip("/") != "/v1/models":
            self._error(404, f"no such path {self.path}; try /v1/models")
            return
        self._send(
            200,
            {
                "object": "list",
                "data": [
                    {"id": self.server.chat.name, "object": "model", "owned_by": "mhri-replay"}
                ],
            },
        )

    def do_POST(self) -> None:  # noqa: N802 (stdlib name)
        deadline = time.monotonic() + self.server.request_timeout_s
        if self._foreign() or (length := self._length()) is None:
            return
        if (request := self._body(length)) is None:
            return
        if (answer := self._generate(*request, deadline)) is None:
            return
        text, finish, n_prompt = answer
        chat = self.server.chat
        n_out = len(chat.tokenizer.encode(text, add_special_tokens=False))
        self._send(
            200,
            {
                "id": f"chatcmpl-{uuid.uuid4().hex[:24]}",
                "object": "chat.completion",
                "created": int(time.time()),
                "model": chat.name,
                "choices": [
                    {
                        "index": 0,
                        "message": {"role": "assistant", "content": text},
                        "finish_reason": finish,
                    }
                ],
                "usage": {
                    "prompt_tokens": n_prompt,
                    "completion_tokens": n_out,
                    "total_tokens": n_prompt + n_out,
                },
            },
        )


def serve(
    chat: LocalChat,
    port: int,
    echo: Callable[[str], Any] = print,
    max_prompt_tokens: int = MAX_PROMPT_TOKENS,
    request_timeout_s: float = REQUEST_TIMEOUT_S,
    read_timeout_s: float = READ_TIMEOUT_S,
) -> None:
    """Serve ``chat`` on 127.0.0.1:``port`` (0: a free port) until interrupted."""
    try:
        server = ChatServer(chat, port, max_prompt_tokens, request_timeout_s, read_timeout_s)
    except OSError as e:
        raise LlmError(
            f"cannot listen on {HOST}:{port} ({e.strerror or e})",
            "--port",
            "choose a free port, or 0 for any",
        ) from None
    echo(f"serving {chat.name} on http://{HOST}:{server.server_address[1]}/v1 (Ctrl-C stops)")
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        echo("stopped")
    finally:
        server.server_close()


__all__ = [
    "ChatHandler",
    "ChatServer",
    "MAX_CONNECTIONS",
    "MAX_PEER_CONNECTIONS",
    "READ_TIMEOUT_S",
    "check_request",
    "response_choices",
    "serve",
]
