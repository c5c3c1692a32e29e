"""The training cache: session logs -> per-session arrays for the model.

A session becomes a ``SessionData``: for each utterance the inputs of
``inputs.SessionInputs`` (frames, head crops, timing, who spoke, text) and, when the
log is annotated, its labels in slot form (``vocabulary``).

Decoding JPEG is the slow part, so decoded sessions are cached on disk (``cache``),
keyed by the sha256 of the log's bytes and the preprocessing settings:
cross-validation, ablations and replays of the same log decode it once.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from mhri_replay.core.cache import (
    BadEntry,
    cache_path,
    discard,
    file_sha256,
    load_npz,
    meta_json,
    save_npz,
)
from mhri_replay.core.errors import ModelError
from mhri_replay.core.limits import MAX_DECODED_SESSION_BYTES
from mhri_replay.core.vocabulary import MAX_HUMANS, N_SLOTS, ROBOT_SLOT, class_name, mask_to_slots
from mhri_replay.inputs import contract as C
from mhri_replay.inputs.session import (
    CAMERAS,
    N_CUES,
    N_PERSON_FEATURES,
    N_TIMING,
    FrameConfig,
    SessionInputs,
    mouth_motion,
    slot_ids,
)
from mhri_replay.inputs.vad import N_AUDIO, speech_activity
from mhri_replay.logs.reader import SessionLog

IGNORE = -100  # target index the losses skip (padding, robot utterances, unlabelled)
INPUTS_VERSION = 5  # of the cached arrays: 2 added the transcript's speaker and text cues,
# 3 the audio cues, 4 frames resized with INTER_LINEAR, 5 the face features


@dataclass
class SessionData:
    """One session in model form. T utterances, S = N_SLOTS slots, K frames a camera."""

    session_id: str
    path: str
    fingerprint: str  # sha256 of the log's bytes
    ids: list[str]  # slot -> participant id (len 1 + humans)
    utterance_ids: list[str]
    texts: list[str]  # the model's text of each utterance (inputs.text_cues)
    frames: np.ndarray  # (T, 2, K, H, W) uint8 (empty without FrameConfig.pixels)
    heads: np.ndarray  # (T, 2, MAX_HUMANS, K, c, c) uint8 head crops (zeros: none)
    timing: np.ndarray  # (T, N_TIMING) float32
    is_robot: np.ndarray  # (T,) bool, the transcript says the robot spoke (an input: the
    # robot knows its own turns without labels)
    speaker: np.ndarray  # (T,) int64 slot, IGNORE when unlabelled
    listeners: np.ndarray  # (T, S) float32 0/1, rows of unlabelled utterances are 0
    labelled: np.ndarray  # (T,) bool, has an annotation
    response: np.ndarray  # (T,) human-slot sets as bitmasks (bit s = slot s), -1 unlabelled
    addresses_robot: np.ndarray  # (T,) bool, label: the robot is a listener
    known_speaker: np.ndarray  # (T,) int64 the transcript's speaker slot (an input), -1 unknown
    cues: np.ndarray  # (T, N_CUES) float32 text cues (inputs.text_cues)
    named: np.ndarray  # (T, MAX_HUMANS) float32 the turn names human slot h
    audio: np.ndarray  # (T, N_AUDIO) float32 audio cues (vad.AUDIO_CUES; zeros: no microphone)
    # (T, MAX_HUMANS, N_PERSON_FEATURES) float32 (inputs.face_features; zeros: none)
    faces: np.ndarray
    video_absent: bool  # the log's video is a placeholder
    extra: dict[str, list] = field(default_factory=dict)  # gaze labels for evaluation

    @property
    def n_humans(self) -> int:
        return len(self.ids) - 1

    def __len__(self) -> int:
        return len(self.utterance_ids)


def load_session(path: str | Path, cfg: FrameConfig = FrameConfig(), cache: bool = True,
                 ) -> SessionData:
    """A log as a SessionData, decoded once and cached (see the module docstring)."""
    path = Path(path)
    log = SessionLog(path)
    fp = file_sha256(path)
    cpath = cache_path(fp, "session", {**asdict(cfg), "inputs": INPUTS_VERSION})
    if cache:
        cached = _cached_session(cpath, log, path, fp, cfg)
        if cached is not None:
            return cached
    data = _read_session(log, fp, cfg)
    if cache:
        meta = {"session_id": data.session_id, "ids": data.ids, "utterance_ids":
                data.utterance_ids, "texts": data.texts, "extra": data.extra,
                "video_absent": data.video_absent}
        save_npz(cpath, meta=np.array(json.dumps(meta)), frames=data.frames, heads=data.heads,
                 timing=data.timing,
                 is_robot=data.is_robot, speaker=data.speaker, listeners=data.listeners,
                 labelled=data.labelled, response=data.response,
                 addresses_robot=data.addresses_robot, known_speaker=data.known_speaker,
                 cues=data.cues, named=data.named, audio=data.audio, faces=data.faces)
    return data


def _meta_ok(meta: dict) -> bool:
    t = meta.get("utterance_ids")

    def strings(v: object) -> bool:
        return isinstance(v, list) and len(v) == len(t) and all(isinstance(x, str) for x in v)
    extra = meta.get("extra")
    return (isinstance(t, list) and isinstance(meta.get("session_id"), str)
            and isinstance(meta.get("video_absent"), bool) and strings(t)
            and strings(meta.get("texts"))
            and isinstance(meta.get("ids"), list) and 2 <= len(meta["ids"]) <= N_SLOTS
            and all(isinstance(x, str) for x in meta["ids"])
            and isinstance(extra, dict) and set(extra) == {"gaze_target", "gaze_category"}
            and strings(extra["gaze_target"]) and isinstance(extra["gaze_category"], list)
            and len(extra["gaze_category"]) == len(t)
            and all(x is None or isinstance(x, str) for x in extra["gaze_category"]))


def _check_values(z: dict[str, np.ndarray], n_ids: int) -> None:
    """Slots within the session's participants and finite numbers: what the model indexes
    and adds with."""
    def within(name: str, lo: int, hi: int, also: int | None = None) -> None:
        v = z[name]
        ok = (v >= lo) & (v < hi) if also is None else ((v >= lo) & (v < hi)) | (v == also)
        if not ok.all():
            raise BadEntry(f"array '{name}' holds values out of range")
    within("speaker", 0, n_ids, IGNORE)
    within("known_speaker", -1, n_ids)
    within("response", -1, 1 << n_ids)
    for name in ("timing", "listeners", "cues", "named", "audio", "faces"):
        if not np.isfinite(z[name]).all():
            raise BadEntry(f"array '{name}' holds a value that is not finite")


def pixel_shapes(t: int, cfg: FrameConfig) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The shapes of a session's frames and head crops: (T, 2, K, H, W) and
    (T, 2, P, K, c, c), empty (no frame decoded) where ``cfg.pixels`` is off."""
    k = cfg.frames_per_camera
    if not cfg.pixels:
        return (t, len(CAMERAS), 0, 0, 0), (t, len(CAMERAS), MAX_HUMANS, k, 0, 0)
    c = cfg.head_crop
    return (t, len(CAMERAS), k, cfg.height, cfg.width), (t, len(CAMERAS), MAX_HUMANS, k, c, c)


def _cached_session(cpath: Path, log: SessionLog, path: Path, fp: str, cfg: FrameConfig
                    ) -> SessionData | None:
    """The cache entry of a session when it passes every check (``core.cache``): arrays
    of the shapes the log's utterances and ``cfg`` make, metadata of the right types."""
    t = len(log.labels()[0])  # the honest size: the log's own utterances
    frames, heads = pixel_shapes(t, cfg)
    spec = {"meta": ("U", ()), "frames": ("u1", frames), "heads": ("u1", heads),
            "timing": ("<f4", (t, N_TIMING)), "is_robot": ("?", (t,)),
            "speaker": ("<i8", (t,)), "listeners": ("<f4", (t, N_SLOTS)),
            "labelled": ("?", (t,)), "response": ("<i8", (t,)),
            "addresses_robot": ("?", (t,)), "known_speaker": ("<i8", (t,)),
            "cues": ("<f4", (t, N_CUES)), "named": ("<f4", (t, MAX_HUMANS)),
            "audio": ("<f4", (t, N_AUDIO)),
            "faces": ("<f4", (t, MAX_HUMANS, N_PERSON_FEATURES))}
    z = load_npz(cpath, spec)
    if z is None:
        return None
    try:
        meta = meta_json(str(z["meta"]), lambda m: _meta_ok(m) and len(m["utterance_ids"]) == t)
        _check_values(z, len(meta["ids"]))
        _check_labels(z, meta, log)
    except BadEntry as e:
        return discard(cpath, str(e))
    return SessionData(meta["session_id"], str(path), fp, meta["ids"], meta["utterance_ids"],
                       meta["texts"], z["frames"], z["heads"], z["timing"], z["is_robot"],
                       z["speaker"], z["listeners"], z["labelled"], z["response"],
                       z["addresses_robot"], z["known_speaker"], z["cues"], z["named"],
                       z["audio"], z["faces"], meta["video_absent"], meta["extra"])


def _check_labels(z: dict[str, np.ndarray], meta: dict, log: SessionLog) -> None:
    """The entry's labels against the log's own (a few hundred utterances: cheap): a
    well-formed entry that contradicts its log (its slots, utterances, speakers,
    listeners or responses) is damaged, so every training on it would fail or learn
    wrong labels."""
    ids = slot_ids(log.info)
    utts, anns = log.labels()
    if meta["ids"] != ids or meta["utterance_ids"] != [u.id for u in utts]:
        raise BadEntry("its participants or utterances are not the log's")
    slot = {pid: i for i, pid in enumerate(ids)}
    for i, u in enumerate(utts):
        a = anns.get(u.id)
        speaker = IGNORE if a is None else slot[a.speaker]
        listeners = np.zeros(N_SLOTS, np.float32)
        response = -1
        if a is not None:
            listeners[[slot[p] for p in a.listeners]] = 1.0
            if speaker != ROBOT_SLOT:
                response = sum(1 << slot[p] for p in a.respond_to)
        if (bool(z["labelled"][i]) != (a is not None) or int(z["speaker"][i]) != speaker
                or int(z["response"][i]) != response
                or not np.array_equal(z["listeners"][i], listeners)
                or bool(z["addresses_robot"][i]) != bool(a is not None and ids[ROBOT_SLOT]
                                                         in a.listeners)
                or bool(z["is_robot"][i]) != (u.speaker == ids[ROBOT_SLOT])):
            raise BadEntry(f"its labels of utterance {i + 1} contradict the log's")


def _read_session(log: SessionLog, fp: str, cfg: FrameConfig) -> SessionData:
    make_inputs = SessionInputs(log.info, cfg, log.where, speech_activity(log))
    ids = make_inputs.ids
    slot = {pid: i for i, pid in enumerate(ids)}
    utts, _ = log.labels()
    t_len = len(utts)
    decoded = cfg.utterance_bytes if cfg.pixels else 0  # no pixels: no frame decoded
    if t_len * decoded > MAX_DECODED_SESSION_BYTES:
        raise ModelError(f"decoding {t_len} utterances at {cfg.frames_per_camera} frames of "
                         f"{cfg.width}x{cfg.height} takes {t_len * decoded:,} bytes, "
                         f"over the {MAX_DECODED_SESSION_BYTES:,} byte limit of a session",
                         log.where, "split the session, or use a model with smaller frames")
    frames_shape, heads_shape = pixel_shapes(t_len, cfg)
    frames, heads = np.zeros(frames_shape, np.uint8), np.zeros(heads_shape, np.uint8)
    timing = np.zeros((t_len, N_TIMING), np.float32)
    is_robot = np.zeros(t_len, bool)
    speaker = np.full(t_len, IGNORE, np.int64)
    listeners = np.zeros((t_len, N_SLOTS), np.float32)
    labelled = np.zeros(t_len, bool)
    response = np.full(t_len, -1, np.int64)
    addresses_robot = np.zeros(t_len, bool)
    known_speaker = np.zeros(t_len, np.int64)
    cues = np.zeros((t_len, N_CUES), np.float32)
    named = np.zeros((t_len, MAX_HUMANS), np.float32)
    audio = np.zeros((t_len, N_AUDIO), np.float32)
    faces = np.zeros((t_len, MAX_HUMANS, N_PERSON_FEATURES), np.float32)
    texts = [""] * t_len
    extra: dict[str, list] = {"gaze_target": [], "gaze_category": []}
    for w in log.windows(CAMERAS):
        a, i = w.annotation, w.index
        x = make_inputs(w)
        if cfg.pixels:
            frames[i], heads[i] = x.frames, x.heads
        timing[i], is_robot[i] = x.timing, x.is_robot
        known_speaker[i], cues[i], named[i], texts[i] = x.speaker, x.cues, x.named, x.text
        audio[i], faces[i] = x.audio, x.faces
        extra["gaze_target"].append(a.gaze_target if a else "")
        extra["gaze_category"].append(a.gaze_category if a else None)
        if a is None:
            continue
        labelled[i] = True
        speaker[i] = slot[a.speaker]
        for p in a.listeners:
            listeners[i, slot[p]] = 1.0
        addresses_robot[i] = ids[ROBOT_SLOT] in a.listeners
        if speaker[i] != ROBOT_SLOT:  # robot turns have no response target
            response[i] = sum(1 << slot[p] for p in a.respond_to)
    return SessionData(log.info.session_id or log.path.stem, str(log.path), fp, ids,
                       [u.id for u in utts], texts, frames, heads, timing, is_robot, speaker,
                       listeners, labelled, response, addresses_robot, known_speaker, cues, named,
                       audio, faces, make_inputs.video_absent, extra)


def response_targets(data: SessionData, classes: list[tuple[int, ...]]) -> np.ndarray:
    """(T,) class index of each utterance's response label; IGNORE for robot turns and
    unlabelled utterances (the multi-ignore rule)."""
    index = {sum(1 << s for s in c): k for k, c in enumerate(classes)}
    out = np.full(len(data), IGNORE, np.int64)
    for t, m in enumerate(data.response):
        if m < 0:
            continue
        if int(m) not in index:
            raise ModelError(f"utterance '{data.utterance_ids[t]}' is labelled to respond to "
                             f"{class_name(mask_to_slots(int(m)), data.ids)}, which is not a "
                             f"response class of the model", data.path,
                             "train a model on logs with as many humans as these")
        out[t] = index[int(m)]
    return out


def model_inputs(data: SessionData, text, video=None) -> dict[str, np.ndarray]:
    """A cached session's model inputs (``contract.INPUTS``, T utterances) as arrays:
    the frames, or a frozen encoder's features (``video``, an ``encoders.HFFrozenVideo``;
    None: the frames), the ``text`` encoder's features, and the session's other columns."""
    from mhri_replay.inputs.encoders import text_features, video_features

    frames = data.frames if video is None else video_features(data.path, data.fingerprint,
                                                              video)
    return {C.VIDEO: frames, C.HEADS: data.heads,
            C.TEXT: text_features(data.texts, data.path, data.fingerprint, text),
            C.TIMING: data.timing, C.IS_ROBOT: data.is_robot,
            C.KNOWN_SPEAKER: data.known_speaker, C.CUES: data.cues, C.NAMED: data.named,
            C.AUDIO: data.audio, C.MOUTH: mouth_motion(data.heads), C.FACES: data.faces,
            C.VIDEO_ABSENT: np.asarray(data.video_absent)}


def corpus_fingerprint(sessions: list[SessionData]) -> str:
    """sha256 over the sorted log fingerprints: the same logs give the same value."""
    return hashlib.sha256("".join(sorted(s.fingerprint for s in sessions)).encode()).hexdigest()
