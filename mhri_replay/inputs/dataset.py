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
from mhri_replay.core.vocabulary import N_SLOTS, ROBOT_SLOT, class_name, mask_to_slots
from mhri_replay.inputs import contract as C
from mhri_replay.inputs.contract import IGNORE
from mhri_replay.inputs.session import CAMERAS, FrameConfig, SessionInputs, slot_ids
from mhri_replay.inputs.vad import speech_activity
from mhri_replay.logs.reader import SessionLog

INPUTS_VERSION = 5  # of the cached arrays: 2 added the transcript's speaker and text cues,
# 3 the audio cues, 4 frames resized with INTER_LINEAR, 5 the face features. The columns
# themselves are ``contract.cached()``: a new or changed one is a new key (``schema_key``)


@dataclass
class SessionData:
    """One session in model form. T utterances, S = N_SLOTS slots; its arrays are the
    cache's columns by name (``contract.cached()``: the inputs the log gives, shapes and
    types in ``contract.INPUTS``, and the labels, ``contract.LABELS``), also read as
    attributes (``data.speaker``)."""

    session_id: str
    path: str
    fingerprint: str  # sha256 of the log's bytes
    ids: list[str]  # slot -> participant id (len 1 + humans)
    utterance_ids: list[str]
    texts: list[str]  # the model's text of each utterance (inputs.text_cues)
    arrays: dict[str, np.ndarray]  # contract.cached()'s columns by name
    extra: dict[str, list] = field(default_factory=dict)  # gaze labels for evaluation

    def __getattr__(self, name: str) -> np.ndarray:
        arrays = self.__dict__.get("arrays")
        if arrays is None or name not in arrays:
            raise AttributeError(name)
        return arrays[name]

    @property
    def n_humans(self) -> int:
        return len(self.ids) - 1

    def __len__(self) -> int:
        return len(self.utterance_ids)


def session_key(cfg: FrameConfig) -> dict:
    """What keys a session's cache entry beside the log's bytes: the frame sampling, the
    extraction's version and the columns (``contract.schema_key``)."""
    return {**asdict(cfg), "inputs": INPUTS_VERSION, "columns": C.schema_key()}


def load_session(
    path: str | Path,
    cfg: FrameConfig = FrameConfig(),
    cache: bool = True,
) -> SessionData:
    """A log as a SessionData, decoded once and cached (see the module docstring)."""
    path = Path(path)
    log = SessionLog(path)
    fp = file_sha256(path)
    cpath = cache_path(fp, "session", session_key(cfg))
    if cache:
        cached = _cached_session(cpath, log, path, fp, cfg)
        if cached is not None:
            return cached
    data = _read_session(log, fp, cfg)
    if cache:
        meta = {
            "session_id": data.session_id,
            "ids": data.ids,
            "utterance_ids": data.utterance_ids,
            "texts": data.texts,
            "extra": data.extra,
        }
        save_npz(cpath, meta=np.array(json.dumps(meta)), **data.arrays)
    return data


def _meta_ok(meta: dict) -> bool:
    t = meta.get("utterance_ids")

    def strings(v: object) -> bool:
        return isinstance(v, list) and len(v) == len(t) and all(isinstance(x, str) for x in v)

    extra = meta.get("extra")
    return (
        isinstance(t, list)
        and isinstance(meta.get("session_id"), str)
        and strings(t)
        and strings(meta.get("texts"))
        and isinstance(meta.get("ids"), list)
        and 2 <= len(meta["ids"]) <= N_SLOTS
        and all(isinstance(x, str) for x in meta["ids"])
        and isinstance(extra, dict)
        and set(extra) == {"gaze_target", "gaze_category"}
        and strings(extra["gaze_target"])
        and isinstance(extra["gaze_category"], list)
        and len(extra["gaze_category"]) == len(t)
        and all(x is None or isinstance(x, str) for x in extra["gaze_category"])
    )


def _check_values(z: dict[str, np.ndarray], n_ids: int) -> None:
    """Slots within the session's participants and finite numbers: what the model indexes
    and adds with."""

    def within(name: str, lo: int, hi: int, also: int | None = None) -> None:
        v = z[name]
        ok = (v >= lo) & (v < hi) if also is None else ((v >= lo) & (v < hi)) | (v == also)
        if not ok.all():
            raise BadEntry(f"array '{name}' holds values out of range")

    within(C.SPEAKER, 0, n_ids, IGNORE)
    within(C.KNOWN_SPEAKER, -1, n_ids)
    within(C.RESPONSE, -1, 1 << n_ids)
    for item in C.cached():
        if np.dtype(item.dtype).kind == "f" and not np.isfinite(z[item.name]).all():
            raise BadEntry(f"array '{item.name}' holds a value that is not finite")


def pixel_shapes(t: int, cfg: FrameConfig) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The shapes of a session's frames and head crops: (T, 2, K, H, W) and
    (T, 2, P, K, c, c), empty (no frame decoded) where ``cfg.pixels`` is off."""
    sizes = C.sizes(cfg)
    return ((t, *C.INPUTS[C.VIDEO].row_shape(sizes)), (t, *C.INPUTS[C.HEADS].row_shape(sizes)))


def _cached_session(
    cpath: Path, log: SessionLog, path: Path, fp: str, cfg: FrameConfig
) -> SessionData | None:
    """The cache entry of a session when it passes every check (``core.cache``): arrays
    of the shapes the log's utterances and ``cfg`` make, metadata of the right types."""
    t = len(log.labels()[0])  # the honest size: the log's own utterances
    z = load_npz(cpath, {"meta": ("U", ()), **C.npz_spec(t, C.sizes(cfg))})
    if z is None:
        return None
    try:
        meta = meta_json(str(z.pop("meta")), lambda m: _meta_ok(m) and len(m["utterance_ids"]) == t)
        _check_values(z, len(meta["ids"]))
        _check_labels(z, meta, log)
    except BadEntry as e:
        return discard(cpath, str(e))
    return SessionData(
        meta["session_id"],
        str(path),
        fp,
        meta["ids"],
        meta["utterance_ids"],
        meta["texts"],
        z,
        meta["extra"],
    )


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
        if (
            bool(z[C.LABELLED][i]) != (a is not None)
            or int(z[C.SPEAKER][i]) != speaker
            or int(z[C.RESPONSE][i]) != response
            or not np.array_equal(z[C.LISTENERS][i], listeners)
            or bool(z[C.ADDRESSES_ROBOT][i])
            != bool(a is not None and ids[ROBOT_SLOT] in a.listeners)
            or bool(z[C.IS_ROBOT][i]) != (u.speaker == ids[ROBOT_SLOT])
        ):
            raise BadEntry(f"its labels of utterance {i + 1} contradict the log's")


def _read_session(log: SessionLog, fp: str, cfg: FrameConfig) -> SessionData:
    make_inputs = SessionInputs(log.info, cfg, log.where, speech_activity(log))
    ids = make_inputs.ids
    slot = {pid: i for i, pid in enumerate(ids)}
    utts, _ = log.labels()
    t_len = len(utts)
    decoded = cfg.utterance_bytes if cfg.pixels else 0  # no pixels: no frame decoded
    if t_len * decoded > MAX_DECODED_SESSION_BYTES:
        raise ModelError(
            f"decoding {t_len} utterances at {cfg.frames_per_camera} frames of "
            f"{cfg.width}x{cfg.height} takes {t_len * decoded:,} bytes, "
            f"over the {MAX_DECODED_SESSION_BYTES:,} byte limit of a session",
            log.where,
            "split the session, or use a model with smaller frames",
        )
    z = C.zeros(t_len, C.sizes(cfg))  # every column, rows empty (contract.Input.fill)
    z.update(C.session_values(make_inputs))
    texts = [""] * t_len
    extra: dict[str, list] = {"gaze_target": [], "gaze_category": []}
    for w in log.windows(CAMERAS):
        a, i = w.annotation, w.index
        x = make_inputs(w)
        for name, row in C.utterance_row(x).items():
            z[name][i] = row
        texts[i] = x.text
        extra["gaze_target"].append(a.gaze_target if a else "")
        extra["gaze_category"].append(a.gaze_category if a else None)
        if a is None:
            continue
        z[C.LABELLED][i] = True
        z[C.SPEAKER][i] = speaker = slot[a.speaker]
        for p in a.listeners:
            z[C.LISTENERS][i, slot[p]] = 1.0
        z[C.ADDRESSES_ROBOT][i] = ids[ROBOT_SLOT] in a.listeners
        if speaker != ROBOT_SLOT:  # robot turns have no response target
            z[C.RESPONSE][i] = sum(1 << slot[p] for p in a.respond_to)
    return SessionData(
        log.info.session_id or log.path.stem,
        str(log.path),
        fp,
        ids,
        [u.id for u in utts],
        texts,
        z,
        extra,
    )


def response_targets(data: SessionData, classes: list[tuple[int, ...]]) -> np.ndarray:
    """(T,) class index of each utterance's response label; IGNORE for robot turns and
    unlabelled utterances (the multi-ignore rule)."""
    index = {sum(1 << s for s in c): k for k, c in enumerate(classes)}
    out = np.full(len(data), IGNORE, np.int64)
    for t, m in enumerate(data.response):
        if m < 0:
            continue
        if int(m) not in index:
            raise ModelError(
                f"utterance '{data.utterance_ids[t]}' is labelled to respond to "
                f"{class_name(mask_to_slots(int(m)), data.ids)}, which is not a "
                f"response class of the model",
                data.path,
                "train a model on logs with as many humans as these",
            )
        out[t] = index[int(m)]
    return out


def model_inputs(data: SessionData, text, video=None) -> dict[str, np.ndarray]:
    """A cached session's model inputs (``contract.INPUTS``, T utterances) as arrays:
    its columns, the frames or a frozen encoder's tokens (``video``, an
    ``encoders.HFFrozenVideo``; None: the frames), the ``text`` encoder's features, and
    the derived inputs (``contract.Input.derive``)."""
    from mhri_replay.inputs.encoders import text_features, video_features

    x = {k: data.arrays[k] for k in C.INPUTS if k in data.arrays}
    if video is not None:
        x[C.VIDEO] = video_features(data.path, data.fingerprint, video)
    x[C.TEXT] = text_features(data.texts, data.path, data.fingerprint, text)
    x.update(C.derived(x))
    return {k: x[k] for k in C.INPUTS}


def corpus_fingerprint(sessions: list[SessionData]) -> str:
    """sha256 over the sorted log fingerprints: the same logs give the same value."""
    return hashlib.sha256("".join(sorted(s.fingerprint for s in sessions)).encode()).hexdigest()
