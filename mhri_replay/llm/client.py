"""Asking a chat model: an OpenAI-compatible endpoint, or the offline model in-process.

``HttpChat`` posts to ``URL/chat/completions`` of any OpenAI-compatible server (a
llama.cpp or vLLM server, ``mhri-replay llm-server``, a hosted service), greedy
(temperature 0) with a small ``max_tokens``; the key, if the endpoint needs one, comes
from an environment variable only (``MHRI_LLM_API_KEY``), never from a file or a log.
``LocalChat`` (``llm_local``) runs the offline model in this process behind the same
``chat(messages)``.

A request that fails raises ``AnswerFailure`` with one line saying what happened: a
time-out, a refused connection, an HTTP error status, a redirect, a malformed HTTP reply
(a bad status line, a header line past 64 KiB, more than 100 headers), a body that is
not a chat completion. The caller records it as that utterance's failure ("no
decision") and goes on. ``--llm-timeout`` is a deadline for the whole request, not only
for each read of the socket, and a reply is read to at most ``MAX_BODY_BYTES``.
Redirects are never followed, so the key is sent to the endpoint's host only.
"""

from __future__ import annotations

import contextlib
import http.client
import json
import os
import socket
import threading
import time
import urllib.parse
from dataclasses import dataclass
from typing import Any, Protocol

from mhri_replay.core.errors import LlmError, printable

API_KEY_ENV = "MHRI_LLM_API_KEY"
MAX_BODY_BYTES = 1 << 20  # a chat completion of a few tokens is a few hundred bytes


class AnswerFailure(Exception):
    """One request that gave no answer; ``str()`` is the one line shown."""


@dataclass(frozen=True)
class Reply:
    text: str
    seconds: float  # wall time of the request (the generation, for the offline model)


class Chat(Protocol):
    """What the LLM method needs of a model: a name for tables, who it is for the
    cache key, where it runs for messages, and one greedy chat turn."""

    name: str
    identity: dict[str, Any]
    where: str

    def chat(
        self,
        messages: list[dict[str, str]],
        max_tokens: int,
        timeout_s: float,
        schema: dict | None = None,
    ) -> Reply:
        """One greedy turn; ``schema``: the JSON schema the answer must follow."""
        ...


def without_userinfo(url: str) -> str:
    """``url`` without its user information (``http://user:pw@host/`` -> ``http://host/``):
    the URL that is shown, written to ``--json`` and keyed in the answer cache."""
    try:
        parts = urllib.parse.urlsplit(url)
    except ValueError:
        return url.rpartition("@")[2]
    if "@" not in parts.netloc:
        return url
    return urllib.parse.urlunsplit(parts._replace(netloc=parts.netloc.rpartition("@")[2]))


def check_url(url: str) -> str:
    """``url`` without a trailing slash; refuses anything but http(s) with a host."""
    try:
        parts = urllib.parse.urlsplit(url)
        host = parts.hostname
    except ValueError:
        parts, host = None, None
    if parts is None or parts.scheme not in ("http", "https") or not host:
        raise LlmError(
            f"'{printable(without_userinfo(url), 200)}' is not an http(s) URL",
            "--llm-url",
            "give the endpoint's base URL, e.g. http://127.0.0.1:8080/v1",
        )
    return url.rstrip("/")


def completion_text(body: bytes) -> str:
    """The assistant's text of an OpenAI chat completion; ``AnswerFailure`` otherwise."""
    try:
        d = json.loads(body)
    except (ValueError, RecursionError):
        raise AnswerFailure(f"malformed answer: not JSON ({body[:80]!r})") from None
    try:
        content = d["choices"][0]["message"]["content"]
    except (KeyError, IndexError, TypeError):
        raise AnswerFailure(
            f"malformed answer: no choices[0].message.content in {json.dumps(d)[:120]}"
        ) from None
    if not isinstance(content, str):
        raise AnswerFailure(f"malformed answer: content is {type(content).__name__}, not text")
    return content


class HttpChat:
    """A model behind an OpenAI-compatible chat endpoint."""

    def __init__(self, url: str, model: str, key_env: str = API_KEY_ENV):
        full = check_url(url)
        parts = urllib.parse.urlsplit(full)
        # User information in the URL is a credential: sent as Basic authentication
        # (where no key is set), never shown, written or keyed.
        self._basic = None
        if parts.username is not None:
            import base64

            pair = (
                f"{urllib.parse.unquote(parts.username)}:"
                f"{urllib.parse.unquote(parts.password or '')}"
            )
            self._basic = base64.b64encode(pair.encode()).decode("ascii")
        self.url = without_userinfo(full)
        if not model:
            raise LlmError(
                "no model name given for the endpoint",
                "--llm-model",
                "give the name the server knows the model by",
            )
        self.name = model
        self.where = f"{self.url} ({model})"
        self.identity = {"endpoint": self.url, "model": model}
        self._key = os.environ.get(key_env) or None

    def chat(
        self,
        messages: list[dict[str, str]],
        max_tokens: int,
        timeout_s: float,
        schema: dict | None = None,
    ) -> Reply:
        request: dict[str, Any] = {
            "model": self.name,
            "messages": messages,
            "max_tokens": max_tokens,
            "temperature": 0,
            "stream": False,
        }
        if schema is not None:
            request["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": "answer", "strict": True, "schema": schema},
            }
        body = json.dumps(request).encode()
        headers = {"Content-Type": "application/json"}
        if self._key:
            headers["Authorization"] = f"Bearer {self._key}"
        elif self._basic:
            headers["Authorization"] = f"Basic {self._basic}"
        t0 = time.perf_counter()
        status, reason, location, data = self._post("/chat/completions", body, headers, timeout_s)
        seconds = time.perf_counter() - t0
        if 300 <= status < 400:
            to = f" to {printable(location, 120)}" if location else ""
            raise AnswerFailure(
                f"the endpoint answered {status} {printable(reason, 80)}, a "
                f"redirect{to}; "
                "redirects are not followed (give the final URL)"
            )
        if status >= 400 or status < 200:
            # The reason phrase and the body are the peer's: printable, one line.
            detail = printable(" ".join(data[:200].decode("utf-8", "replace").split()), 200)
            raise AnswerFailure(
                f"HTTP {status} {printable(reason, 80)}" + (f": {detail}" if detail else "")
            )
        if len(data) > MAX_BODY_BYTES:
            raise AnswerFailure(f"malformed answer: more than {MAX_BODY_BYTES} bytes")
        return Reply(completion_text(data), seconds)

    def _post(
        self, path: str, body: bytes, headers: dict[str, str], timeout_s: float
    ) -> tuple[int, str, str | None, bytes]:
        """(status, reason, Location, at most MAX_BODY_BYTES + 1 bytes of body) of one POST,
        within ``timeout_s`` in all: a timer shuts the socket when the deadline passes, so
        a server that trickles its answer a byte at a time is cut off too. Redirects are
        not followed (the key is never sent anywhere else)."""
        parts = urllib.parse.urlsplit(self.url)
        cls = http.client.HTTPSConnection if parts.scheme == "https" else http.client.HTTPConnection
        try:
            conn = cls(parts.hostname, parts.port, timeout=timeout_s)
        except (http.client.InvalidURL, ValueError) as e:
            raise AnswerFailure(f"the endpoint URL cannot be used ({e})") from None
        expired = threading.Event()
        held: list[socket.socket] = []  # the socket, kept: a response that closes the
        # connection takes it from ``conn`` once its headers are read

        def cut() -> None:
            expired.set()
            for sock in [*held, *([conn.sock] if conn.sock is not None else [])]:
                with contextlib.suppress(OSError):
                    sock.shutdown(socket.SHUT_RDWR)

        timer = threading.Timer(timeout_s, cut)
        timer.daemon = True
        timer.start()
        try:
            conn.connect()
            held.append(conn.sock)
            if expired.is_set():  # the deadline passed while it connected
                cut()
            conn.request("POST", parts.path.rstrip("/") + path, body, headers)
            resp = conn.getresponse()
            data = resp.read(MAX_BODY_BYTES + 1)
            if expired.is_set():  # cut at the deadline: what was read is part of an answer
                raise AnswerFailure(f"timed out: no whole answer within {timeout_s:g} s")
            return resp.status, resp.reason, resp.getheader("Location"), data
        except TimeoutError:
            raise AnswerFailure(f"timed out: no answer within {timeout_s:g} s") from None
        except ConnectionRefusedError:
            raise AnswerFailure("connection refused: is the server running?") from None
        except (http.client.HTTPException, ValueError) as e:
            if expired.is_set():
                raise AnswerFailure(f"timed out: no whole answer within {timeout_s:g} s") from None
            what = " ".join(f"{type(e).__name__} {e}".split())
            raise AnswerFailure(
                f"the endpoint {self.url} answered with a malformed HTTP reply "
                f"({printable(what, 120)})"
            ) from None
        except OSError as e:
            if expired.is_set():
                raise AnswerFailure(f"timed out: no whole answer within {timeout_s:g} s") from None
            raise AnswerFailure(f"the connection failed ({e.strerror or e})") from None
        finally:
            timer.cancel()
            conn.close()
