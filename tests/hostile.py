"""Hostile session logs: well-formed MCAP written by the project's own writer, with
contents chosen to be extreme (a crafted file, not a damaged one). Used by the bounds
tests and by bench/bench_fuzz.py.

``hostile_log(path, rng)`` draws one case: every knob below is sometimes sane and
sometimes at or past a limit, so most cases are refused by the reader with one line,
and the rest must replay and evaluate without a traceback.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

T0_NS = 1_700_000_000_000_000_000

NAMES = [
    "Diane",
    "\x1b[31mred\x1b[0m",
    "two\nlines",
    "\u202eevil",
    "x" * 300,
    "",
    "\x07bell",
    "é ü 漢字",
    "\r\roverwrite",
]
TEXTS = [
    "hello robot",
    "",
    "\x1b]0;title\x07",
    "a" * 12_000,
    "word " * 3000,
    "漢字 " * 50,
    "\n\n\n",
    "where is the lab?",
]
FX = [0.0, 64.0, 1e5, 9e5, 1e12, float("inf"), float("nan"), -5.0]
TIMES = [T0_NS, 0, 2**63 - 10**12, 2**64 - 2 * 10**10, 10**9]
VERSIONS = ["1", "1", "1", "1.1", "99", "0", "abc", ""]


def jpeg(width: int, height: int, claimed: tuple[int, int] | None = None) -> bytes:
    """A grey JPEG; ``claimed`` rewrites the size its SOF0 header states."""
    import cv2

    ok, buf = cv2.imencode(".jpg", np.full((height, width, 3), 128, np.uint8))
    data = bytearray(buf.tobytes())
    if claimed is not None:
        sof = data.index(b"\xff\xc0")
        data[sof + 5 : sof + 9] = claimed[1].to_bytes(2, "big") + claimed[0].to_bytes(2, "big")
    return bytes(data)


def pick(rng: np.random.Generator, options: list[Any], sane: float = 0.9) -> Any:
    """The first option with probability ``sane``, else any."""
    return options[0] if rng.random() < sane else options[int(rng.integers(len(options)))]


def write_raw(writer: Any, log_time_ns: int, record: Any) -> None:
    """An utterance or annotation written without the writer's schema check."""
    from mhri_replay.core.constants import (
        SCHEMA_ANNOTATION,
        SCHEMA_UTTERANCE,
        TOPIC_ANNOTATIONS,
        TOPIC_TRANSCRIPT,
    )
    from mhri_replay.logs.format import Utterance

    topic, schema = (
        (TOPIC_TRANSCRIPT, SCHEMA_UTTERANCE)
        if isinstance(record, Utterance)
        else (TOPIC_ANNOTATIONS, SCHEMA_ANNOTATION)
    )
    writer._add(topic, schema, log_time_ns, record.to_json())


def hostile_log(path: Path, rng: np.random.Generator) -> dict[str, Any]:
    """Write one hostile case to ``path``; returns what was drawn."""
    from mhri_replay.core.vocabulary import GAZE_CATEGORIES
    from mhri_replay.logs.format import Annotation, Camera, Participant, SessionInfo, Utterance
    from mhri_replay.logs.writer import SessionWriter

    n_humans = int(pick(rng, [2, 0, 1, 3, 4, 5, 8], 0.7))
    ids = [f"H{k}" for k in range(n_humans)]
    parts = tuple(
        [
            Participant(
                p,
                "human",
                pick(rng, NAMES, 0.8),
                (
                    pick(rng, [1.5, 0.11, 999.0, -3.0]),
                    pick(rng, [0.3 * k, 1e9, -0.2 * k, 900.0]),
                    0.0,
                ),
            )
            for k, p in enumerate(ids)
        ]
        + [Participant("robot", "robot", "Robot")]
    )
    fx = pick(rng, FX, 0.5)
    claimed = pick(rng, [None, (65000, 65000), (9000, 10), (0, 0)])
    w, h = 32, 24
    fps = float(pick(rng, [10.0, 0.0, 1000.0, 3.0], 0.95))
    cams = tuple(
        Camera(
            name,
            topic,
            pick(rng, [w, 0, 100_000], 0.97),
            h,
            fps,
            "cam",
            fx=fx,
            fy=fx,
            cx=w / 2,
            cy=h / 2,
        )
        for name, topic in (
            ("scene", "/camera/scene/compressed"),
            ("robot_eye", "/camera/robot_eye/compressed"),
        )
    )
    info = SessionInfo(
        "hostile",
        "task",
        parts,
        cams,
        source="simulated",
        format_version=pick(rng, VERSIONS),
        created="2023-11-14T22:13:20Z",
    )
    t0 = int(pick(rng, TIMES))
    seconds = float(pick(rng, [3.0, 0.2, 8.0]))
    n_utts = int(pick(rng, [int(seconds / 0.6), 0, 1, 520, 30], 0.7))
    speakers = [*ids, "robot"]
    only_robot = rng.random() < 0.1
    utts, anns = [], {}
    span = max(int(seconds * 1e9) - 200_000_000, 10)
    for k in range(n_utts):
        start = t0 + 100_000_000 + (k * span) // max(n_utts, 1)
        end = start + max(span // max(n_utts, 1) - 10, 1)
        if rng.random() < 0.02:
            start, end = end, start  # reversed
        spk = speakers[k % len(speakers)]
        u = Utterance(
            f"u{k:04d}",
            start,
            end,
            spk,
            pick(rng, TEXTS, 0.95),
            "simulated",
            float(pick(rng, [0.9, 0.0, 1.0])),
        )
        utts.append(u)
        if only_robot and spk != "robot":
            continue
        if rng.random() < 0.1:
            continue  # unannotated
        others = [p for p in speakers if p != spk]
        humans_not_speaking = [p for p in ids if p != spk] or ids
        respond = spk != "robot" and bool(humans_not_speaking) and rng.random() < 0.5
        respond_to = tuple(humans_not_speaking[:1]) if respond else ()
        if respond and rng.random() < 0.1:
            respond_to = respond_to * 2  # one id twice
        listeners = tuple(pick(rng, [others, [], others * 2, ["robot"]], 0.95))
        anns[u.id] = Annotation(
            u.id,
            spk,
            listeners,
            pick(rng, [others[0] if others else "none", "none"]),
            None if spk == "robot" else pick(rng, list(GAZE_CATEGORIES)),
            respond,
            respond_to,
        )
    frames = []
    n_frames = int(seconds * 10)
    img = jpeg(w, h, claimed)
    for i in range(n_frames):
        t = t0 + i * 100_000_000
        for cam in ("scene", "robot_eye"):
            frames.append((t, cam, img if rng.random() > 0.01 else b"\xff\xd8garbage"))
    if rng.random() < 0.03:
        frames.append((2**64 - 1, "scene", img))  # a log time of 2^64-1
    events: list[tuple[int, int, str, Any]] = [(t, 0, "frame", (c, t, d)) for t, c, d in frames]
    events += [(max(u.end_ns, u.start_ns), 2, "utt", u) for u in utts]
    events.sort(key=lambda e: (e[0], e[1]))
    with SessionWriter(path, info) as wr:
        for _, _, kind, x in events:
            if kind == "frame":
                wr.write_image(*x)
            else:
                # Raw, as another tool would write them: the project's writer refuses
                # messages that do not match their schema.
                write_raw(wr, x.end_ns, x)
                if x.id in anns:
                    write_raw(wr, max(x.end_ns, x.start_ns), anns[x.id])
    return {
        "humans": n_humans,
        "fx": fx,
        "claimed": claimed,
        "t0": t0,
        "utterances": n_utts,
        "version": info.format_version,
        "only_robot": only_robot,
        "names": json.dumps([p.name for p in parts])[:80],
    }


# --- the hostile-input suite (tests/apps/test_hostile.py) ---------------------------------------


def rewrite_log(
    made: Any,
    path: Path,
    blocks: list[tuple[int, bytes, int]] = (),
    utterances: bool = True,
    faces: list[tuple[str, int, bytes]] = (),
) -> Path:
    """``made`` (conftest.write_log) written again with the audio ``blocks`` (log time,
    pcm-s16, stated rate), the raw faces messages ``faces`` (camera, log time, the
    message's bytes: ``face_message``) and, with ``utterances`` False, a declared but
    empty transcript."""
    from mhri_replay.core.constants import FACE_TOPICS, SCHEMA_IMAGE_ANNOTATIONS
    from mhri_replay.logs.writer import SessionWriter

    events: list[tuple[int, int, str, Any]] = [
        (t, 0, "frame", (c, t, j)) for c, t, j in made.frames
    ]
    events += [(t, 1, "audio", (t, pcm, rate)) for t, pcm, rate in blocks]
    events += [(t, 0, "faces", (c, t, data)) for c, t, data in faces]
    if utterances:
        events += [(u.end_ns, 2, "utt", u) for u in made.utterances]
    events.sort(key=lambda e: (e[0], e[1]))
    with SessionWriter(path, made.info) as wr:
        wr.declare_transcript()
        for _, _, kind, x in events:
            if kind == "frame":
                wr.write_image(*x)
            elif kind == "audio":
                wr.write_audio(*x)
            elif kind == "faces":
                c, t, data = x
                wr._add(FACE_TOPICS[c], SCHEMA_IMAGE_ANNOTATIONS, t, data)
            else:
                wr.write_utterance(x)
                wr.write_annotation(made.annotations[x.id], x.end_ns)
    return path


def face_message(
    t_ns: int,
    corners: list[tuple[float, float]],
    participant: str,
    landmarks: list[tuple[float, float]] | None = None,
) -> bytes:
    """One faces message of one face, its values as given (a log another tool wrote:
    the project's writer would not write a value out of range)."""
    from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
    from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation

    msg = ImageAnnotations()
    parts = [(PointsAnnotation.Type.LINE_LOOP, corners, None)]
    if landmarks is not None:
        parts.append((PointsAnnotation.Type.POINTS, landmarks, "landmarks"))
    for kind, points, part in parts:
        p = msg.points.add(type=kind)
        p.timestamp.FromNanoseconds(t_ns)
        for x, y in points:
            p.points.add(x=x, y=y)
        for k, v in (("participant", participant), ("track", "1"), ("score", "0.9")):
            p.metadata.add(key=k, value=v)
        if part:
            p.metadata.add(key="part", value=part)
    return msg.SerializeToString()


def raw_http_server(reply: bytes, trickle_s: float = 0.0) -> tuple[int, list[bytes]]:
    """A server on 127.0.0.1 that answers every connection with the bytes ``reply`` (a
    byte each ``trickle_s`` seconds when given) and closes it; returns its port and the
    requests it got. It lives as long as the test process (daemon threads)."""
    import socket
    import threading
    import time

    got: list[bytes] = []
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)

    def answer(conn: socket.socket) -> None:
        with conn:
            try:
                conn.settimeout(30)
                got.append(conn.recv(1 << 16))
                if reply is None:
                    time.sleep(3600)  # accepts and never answers
                if trickle_s:
                    for b in reply:
                        conn.sendall(bytes([b]))
                        time.sleep(trickle_s)
                else:
                    conn.sendall(reply)
            except OSError:
                pass

    def loop() -> None:
        while True:
            conn, _ = srv.accept()
            threading.Thread(target=answer, args=(conn,), daemon=True).start()

    threading.Thread(target=loop, daemon=True).start()
    return srv.getsockname()[1], got


def completion(content: str) -> bytes:
    """An HTTP/1.1 reply holding an OpenAI chat completion of ``content``."""
    body = json.dumps(
        {"choices": [{"index": 0, "message": {"role": "assistant", "content": content}}]}
    ).encode()
    return (
        b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: "
        + str(len(body)).encode()
        + b"\r\nConnection: close\r\n\r\n"
        + body
    )
