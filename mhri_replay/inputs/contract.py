"""The model's inputs, as one typed schema: what the cache stores, streaming extracts,
training pads and the network and its folded step read, all derived from here.

Each ``Input`` says its name, dtype and shape (one utterance's, or one session's for a
``per_session`` input), the ``ModelConfig`` flag that makes a model read it, where its
value comes from (``extract``: a row of ``session.UtteranceInputs``; ``derive``: made
from other inputs, as the mouth motion from the head crops) and what fills a row with
nothing (``fill``: the zero arrays and the padding). ``check(x)`` tests an array
against it. A session's inputs are a mapping from these names to arrays (numpy) or
tensors (torch): T rows (one an utterance) but for the per-session ones; a batch adds a
leading session axis (``ModelInputs``). ``INPUTS`` lists them, in the order the cue vector
concatenates its ``cue`` inputs; ``LABELS`` are the cache's label columns, ``TARGETS``
what training adds to a session's inputs (``engine.train.training_item``).

A new input is one entry of ``INPUTS`` (with its ``extract``), its flag in
``model.config.ModelConfig``, and its ``train`` option; an input that joins the cue
vector (``cue=True``) is read by the network and its folded step as it is (docs/
architecture.md, 'Where a change goes: a new model input').

``check_length`` is the one check of a session's length against a model's
``n_positions``, with one message, wherever a session meets a model.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any, TypedDict

import numpy as np

from mhri_replay.core.errors import ModelError
from mhri_replay.core.vocabulary import MAX_HUMANS, N_SLOTS
from mhri_replay.inputs.session import (
    CAMERAS,
    N_CUES,
    N_PERSON_FEATURES,
    N_TIMING,
    UtteranceInputs,
    mouth_motion,
)
from mhri_replay.inputs.vad import N_AUDIO

IGNORE = -100  # target index the losses skip (padding, robot utterances, unlabelled)

# A size the schema does not fix: set by the frame sampling, the text encoder or a
# frozen video encoder (``sizes``).
SIZES = {
    "Kv": "frames a camera decoded for the video (0: no pixels)",
    "H": "frame height",
    "W": "frame width",
    "K": "frames a camera of the head crops",
    "c": "head crop side (0: none)",
    "Dt": "text features",
    "Nv": "video tokens an utterance",
    "Dv": "video token size",
}
Size = int | str  # fixed, or a name of SIZES


@dataclass(frozen=True)
class Input:
    """One named array of a session: its dtype and shape (one utterance's, or the
    session's for ``per_session``), what enables it in a model, where it comes from and
    what fills a row with nothing."""

    name: str
    dtype: str  # numpy's name: float32, uint8, bool, int64
    shape: tuple[Size, ...]  # one utterance's (per_session: the session's)
    what: str
    per_session: bool = False  # one value a session: stacked in a batch, not padded
    flag: str | None = None  # the ModelConfig field that makes a model read it (None:
    # every model, or ``when`` says)
    when: Callable[[Any], bool] | None = None  # a ModelConfig -> read, where one flag does
    # not say it
    cue: bool = False  # joins the model's cue vector (``ModelConfig.n_cues``) after the
    # text cues, in INPUTS order
    seen: bool = False  # what the cameras see: nothing of it from a placeholder video
    fill: int | float | bool = 0  # a row with nothing (the zero arrays, the padding)
    extract: Callable[[Any], np.ndarray | None] | None = None  # one utterance's row from its
    # ``session.UtteranceInputs`` (per_session: the value from ``session.SessionInputs``);
    # None: not a column of the cache
    derive: Callable[[Mapping[str, np.ndarray]], np.ndarray] | None = None  # from other
    # inputs (any leading axes): those of ``needs``
    needs: tuple[str, ...] = ()
    encoded: tuple[str, tuple[Size, ...]] | None = None  # dtype and shape a frozen encoder
    # gives instead (the video's tokens)

    def enabled(self, cfg: Any) -> bool:
        """A model of configuration ``cfg`` reads this input (a flag it lacks: no)."""
        if self.when is not None:
            return bool(self.when(cfg))
        return self.flag is None or bool(getattr(cfg, self.flag, False))

    def row_shape(
        self, sizes: Mapping[str, int] | None = None, encoded: bool = False
    ) -> tuple[int, ...]:
        """The shape with the named sizes of ``sizes`` (``sizes(...)``)."""
        shape = self.encoded[1] if encoded and self.encoded else self.shape
        return tuple(s if isinstance(s, int) else int((sizes or {})[s]) for s in shape)

    @property
    def size(self) -> int:
        """Numbers in one row (fixed sizes only: a cue input's width)."""
        return int(np.prod([s for s in self.shape if isinstance(s, int)], dtype=np.int64))

    def problem(self, x: Any, lead: int = 0, sizes: Mapping[str, int] | None = None) -> str | None:
        """What is wrong with ``x`` as this input with ``lead`` leading axes (T, or B and
        T): its dtype, its shape (named sizes only when ``sizes`` has them), values that
        are not finite; None when nothing is."""
        a = np.asarray(x)
        forms = [(self.dtype, self.shape)] + ([self.encoded] if self.encoded else [])
        for dtype, shape in forms:
            want = tuple(s if isinstance(s, int) else (sizes or {}).get(s) for s in shape)
            if (
                a.dtype == np.dtype(dtype)
                and a.ndim == lead + len(want)
                and all(w is None or s == w for s, w in zip(a.shape[lead:], want, strict=True))
            ):
                if a.dtype.kind == "f" and not np.isfinite(a).all():
                    return f"'{self.name}' holds a value that is not finite"
                return None
        return f"'{self.name}' is {a.dtype} {a.shape[lead:]} a row, not " + " or ".join(
            f"{d} {s}" for d, s in forms
        )

    def check(
        self,
        x: Any,
        lead: int = 0,
        sizes: Mapping[str, int] | None = None,
        where: str | None = None,
    ) -> Any:
        """``x`` when ``problem`` finds nothing; else one ModelError."""
        what = self.problem(x, lead, sizes)
        if what:
            raise ModelError(
                f"the model input {what}",
                where,
                "the log or its cache entry is damaged; check it with mhri-replay info",
            )
        return x


class ModelInputs(TypedDict, total=False):
    """A session's (or a batch's, or one utterance's) inputs by name: the mapping
    ``WhomToRespond.forward`` and ``StreamingStep`` take. Values are tensors or arrays;
    the keys are ``INPUTS``' names (tests/inputs/test_contract.py ties the two)."""

    video: Any
    heads: Any
    faces: Any
    text: Any
    timing: Any
    is_robot: Any
    known_speaker: Any
    cues: Any
    named: Any
    audio: Any
    mouth: Any
    video_absent: Any


# The names, each spelled once.
VIDEO = "video"
HEADS = "heads"
FACES = "faces"
TEXT = "text"
TIMING = "timing"
IS_ROBOT = "is_robot"
KNOWN_SPEAKER = "known_speaker"
CUES = "cues"
NAMED = "named"
AUDIO = "audio"
MOUTH = "mouth"
VIDEO_ABSENT = "video_absent"

_CAMS, P = len(CAMERAS), MAX_HUMANS


def _video_read(cfg: Any) -> bool:
    return cfg.use_video and cfg.video != "none"


_INPUTS: list[Input] = [
    Input(
        VIDEO,
        "uint8",
        (_CAMS, "Kv", "H", "W"),
        "frames of both cameras (a frozen encoder: its tokens)",
        when=_video_read,
        seen=True,
        extract=lambda u: u.frames,
        encoded=("float32", ("Nv", "Dv")),
    ),
    Input(
        HEADS,
        "uint8",
        (_CAMS, P, "K", "c", "c"),
        "each human's head crops (zeros: none)",
        when=lambda cfg: cfg.use_video and cfg.people == "crops",
        seen=True,
        extract=lambda u: u.heads,
    ),
    Input(
        FACES,
        "float32",
        (P, N_PERSON_FEATURES),
        "each human from the faces pass (zeros: none)",
        when=lambda cfg: cfg.use_video and cfg.people == "faces",
        seen=True,
        extract=lambda u: u.faces,
    ),
    Input(
        TEXT,
        "float32",
        ("Dt",),
        "the text encoder's features (of session.text_cues' text)",
        flag="use_text",
    ),
    Input(TIMING, "float32", (N_TIMING,), "session.timing_features", extract=lambda u: u.timing),
    Input(
        IS_ROBOT,
        "bool",
        (),
        "the transcript says the robot spoke",
        extract=lambda u: np.asarray(u.is_robot),
    ),
    Input(
        KNOWN_SPEAKER,
        "int64",
        (),
        "the transcript's speaker slot, -1 unknown",
        fill=-1,
        extract=lambda u: np.asarray(u.speaker, np.int64),
    ),
    Input(CUES, "float32", (N_CUES,), "text cues (session.CUES)", extract=lambda u: u.cues),
    Input(NAMED, "float32", (P,), "the turn names human h", extract=lambda u: u.named),
    Input(
        AUDIO,
        "float32",
        (N_AUDIO,),
        "audio cues (vad.AUDIO_CUES; zeros: no microphone)",
        flag="audio_cues",
        cue=True,
        extract=lambda u: u.audio,
    ),
    Input(
        MOUTH,
        "float32",
        (P,),
        "each human's mouth motion (session.mouth_motion)",
        flag="mouth_cues",
        cue=True,
        seen=True,
        derive=lambda x: mouth_motion(x[HEADS]),
        needs=(HEADS,),
    ),
    Input(
        VIDEO_ABSENT,
        "bool",
        (),
        "the log's video is a placeholder",
        per_session=True,
        extract=lambda s: np.asarray(s.video_absent),
    ),
]
INPUTS: dict[str, Input] = {i.name: i for i in _INPUTS}

# The cache's label columns (``dataset.SessionData``), beside the inputs it stores.
SPEAKER = "speaker"
LISTENERS = "listeners"
LABELLED = "labelled"
RESPONSE = "response"
ADDRESSES_ROBOT = "addresses_robot"
LABELS: dict[str, Input] = {
    i.name: i
    for i in (
        Input(SPEAKER, "int64", (), "the speaker slot, IGNORE unlabelled", fill=IGNORE),
        Input(LISTENERS, "float32", (N_SLOTS,), "the listeners, 0/1 (0: unlabelled)"),
        Input(LABELLED, "bool", (), "the utterance has an annotation"),
        Input(
            RESPONSE,
            "int64",
            (),
            "the human slots to respond to as a bitmask (bit s: slot s), -1 unlabelled",
            fill=-1,
        ),
        Input(ADDRESSES_ROBOT, "bool", (), "the robot is a listener"),
    )
}

# What training adds to a session's inputs: the masks and the targets.
SLOT_MASK = "slot_mask"
CLASS_MASK = "class_mask"
SPEAKER_PRIOR = "speaker_prior"
RESPONSE_PRIOR = "response_prior"
TARGETS: dict[str, Input] = {
    i.name: i
    for i in (
        Input(SLOT_MASK, "bool", (N_SLOTS,), "the slots the session fills", per_session=True),
        Input(
            CLASS_MASK,
            "bool",
            ("R",),
            "the response classes possible in the session",
            per_session=True,
        ),
        Input(SPEAKER, "int64", (), "the speaker slot, IGNORE unlabelled", fill=IGNORE),
        Input(LISTENERS, "float32", (N_SLOTS,), "the listeners, 0/1"),
        Input(RESPONSE, "int64", (), "the response class, IGNORE unlabelled", fill=IGNORE),
        Input(SPEAKER_PRIOR, "float32", (N_SLOTS,), "the speaker prior of the KL term"),
        Input(RESPONSE_PRIOR, "float32", ("R",), "the response prior of the KL term"),
    )
}


def per_session() -> tuple[str, ...]:
    """The names of one value a session (inputs and targets): stacked, not padded."""
    return tuple(k for k, i in {**INPUTS, **TARGETS}.items() if i.per_session)


def fill(name: str) -> int | float | bool:
    """What pads ``name`` past a session's end (a target's, else an input's fill)."""
    item = TARGETS.get(name) or INPUTS.get(name)
    return item.fill if item is not None else 0


def cached() -> list[Input]:
    """The cache's columns: the inputs with an ``extract``, then the labels."""
    return [i for i in INPUTS.values() if i.extract is not None] + list(LABELS.values())


def cue_inputs(cfg: Any) -> list[Input]:
    """The inputs that join the cue vector of a model of configuration ``cfg``, in order."""
    return [i for i in INPUTS.values() if i.cue and i.enabled(cfg)]


def n_cue_inputs(cfg: Any) -> int:
    """The cue vector's length past the text cues (``ModelConfig.n_cues``)."""
    return sum(i.size for i in cue_inputs(cfg))


def reads(cfg: Any) -> frozenset[str]:
    """The inputs a model of configuration ``cfg`` reads."""
    return frozenset(k for k, i in INPUTS.items() if i.enabled(cfg))


def sizes(
    frames: Any,
    text_dim: int | None = None,
    video_tokens: int | None = None,
    video_dim: int | None = None,
) -> dict[str, int]:
    """The named sizes (``SIZES``) of a frame sampling (``session.FrameConfig``) and,
    where given, of the encoders."""
    k = frames.frames_per_camera
    out = {"K": k, "Kv": 0, "H": 0, "W": 0, "c": 0}
    if frames.pixels:
        out.update(Kv=k, H=frames.height, W=frames.width, c=frames.head_crop)
    for key, v in (("Dt", text_dim), ("Nv", video_tokens), ("Dv", video_dim)):
        if v is not None:
            out[key] = v
    return out


def config_sizes(cfg: Any) -> dict[str, int]:
    """``sizes`` of a ``ModelConfig``."""
    return sizes(cfg.frames, cfg.text_dim, cfg.video_tokens, cfg.video_dim)


def empty(
    item: Input,
    lead: tuple[int, ...],
    sizes: Mapping[str, int] | None = None,
    encoded: bool = False,
) -> np.ndarray:
    """An array of ``item`` with nothing: ``lead`` leading axes, filled with its fill."""
    dtype = item.encoded[0] if encoded and item.encoded else item.dtype
    return np.full((*lead, *item.row_shape(sizes, encoded)), item.fill, np.dtype(dtype))


def zeros(t: int, sizes: Mapping[str, int]) -> dict[str, np.ndarray]:
    """The cache's columns of a session of ``t`` utterances, each row empty (``fill``)."""
    return {i.name: empty(i, () if i.per_session else (t,), sizes) for i in cached()}


def npz_spec(t: int, sizes: Mapping[str, int]) -> dict[str, tuple[str, tuple[int, ...]]]:
    """The cache entry's arrays (``core.cache.load_npz``'s spec) of ``t`` utterances."""
    return {
        i.name: (np.dtype(i.dtype).str, (*(() if i.per_session else (t,)), *i.row_shape(sizes)))
        for i in cached()
    }


def schema_key() -> list:
    """What the cache's key holds of the schema: a new or changed column is a new entry."""
    return [[i.name, i.dtype, list(i.shape), i.per_session] for i in cached()]


def utterance_row(u: UtteranceInputs, names: frozenset[str] | None = None) -> dict[str, np.ndarray]:
    """One utterance's extracted inputs (of ``names``; None: all), by name; an input the
    utterance has none of (frames not decoded) is left out."""
    out = {}
    for i in INPUTS.values():
        if i.extract is not None and not i.per_session and (names is None or i.name in names):
            v = i.extract(u)
            if v is not None:
                out[i.name] = v
    return out


def session_values(make: Any) -> dict[str, np.ndarray]:
    """The per-session inputs of a ``session.SessionInputs``."""
    return {i.name: i.extract(make) for i in INPUTS.values() if i.per_session and i.extract}


def needed(names: frozenset[str]) -> frozenset[str]:
    """``names`` and the inputs their derived ones are made from."""
    return names | {n for k in names for n in INPUTS[k].needs}


def derived(
    x: Mapping[str, np.ndarray], names: frozenset[str] | None = None
) -> dict[str, np.ndarray]:
    """The derived inputs (of ``names``; None: all) made from ``x``."""
    return {
        i.name: i.derive(x)
        for i in INPUTS.values()
        if i.derive is not None and (names is None or i.name in names)
    }


@contextlib.contextmanager
def added(*items: Input) -> Iterator[None]:
    """``INPUTS`` with ``items`` added for the block (a test's toy input), then as it was."""
    saved = dict(INPUTS)
    try:
        INPUTS.update({i.name: i for i in items})
        yield
    finally:
        INPUTS.clear()
        INPUTS.update(saved)


def check_length(n: int, n_positions: int, where: str | None) -> None:
    """Refuse a session whose utterance ``n`` (1-based: its length, or the utterance a
    stream has reached) is past the ``n_positions`` a model holds."""
    if n > n_positions:
        raise ModelError(
            f"the session reaches utterance {n}; the model holds at most "
            f"{n_positions} utterances a session (n_positions)",
            where,
            "split the session into shorter logs",
        )


__all__ = [
    "ADDRESSES_ROBOT",
    "AUDIO",
    "CLASS_MASK",
    "CUES",
    "FACES",
    "HEADS",
    "IGNORE",
    "INPUTS",
    "IS_ROBOT",
    "KNOWN_SPEAKER",
    "LABELLED",
    "LABELS",
    "LISTENERS",
    "MOUTH",
    "NAMED",
    "RESPONSE",
    "RESPONSE_PRIOR",
    "SIZES",
    "SLOT_MASK",
    "SPEAKER",
    "SPEAKER_PRIOR",
    "TARGETS",
    "TEXT",
    "TIMING",
    "VIDEO",
    "VIDEO_ABSENT",
    "Input",
    "ModelInputs",
    "added",
    "cached",
    "check_length",
    "config_sizes",
    "cue_inputs",
    "derived",
    "empty",
    "needed",
    "fill",
    "n_cue_inputs",
    "npz_spec",
    "per_session",
    "reads",
    "schema_key",
    "session_values",
    "sizes",
    "utterance_row",
    "zeros",
]
