"""The model's inputs, named in one place: what the dataset gives, training batches,
prediction streams and the network reads.

A session's inputs are a mapping from these names to arrays (numpy) or tensors (torch),
one row an utterance (T rows), but for the names in ``PER_SESSION`` (one value a
session); a batch adds a leading session axis. ``INPUTS`` says each one's shape and
type; training adds the ``TARGETS`` (``engine.train.training_item``). A new input is
one entry here, its column in ``inputs.dataset.SessionData`` (and the cache), its row
in ``inputs.session.SessionInputs`` (streaming), and where the network reads it
(``model.network``, ``model.streaming``; README, 'Where a change goes').

``check_length`` is the one check of a session's length against a model's
``n_positions``, with one message, wherever a session meets a model.
"""

from __future__ import annotations

from dataclasses import dataclass

from mhri_replay.core.errors import ModelError


@dataclass(frozen=True)
class Input:
    """One named input: its shape for one session (T utterances) and its type."""

    name: str
    shape: str
    dtype: str
    what: str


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

INPUTS: dict[str, Input] = {i.name: i for i in (
    Input(VIDEO, "(T, 2, K, H, W) or (T, Nv, Dv)", "uint8 or float32",
          "frames of both cameras, or a frozen encoder's tokens"),
    Input(HEADS, "(T, 2, P, K, c, c)", "uint8", "each human's head crops (zeros: none)"),
    Input(FACES, "(T, P, N_PERSON_FEATURES)", "float32", "each human from the faces pass"),
    Input(TEXT, "(T, Dt)", "float32", "the text encoder's features"),
    Input(TIMING, "(T, N_TIMING)", "float32", "inputs.session.timing_features"),
    Input(IS_ROBOT, "(T,)", "bool", "the transcript says the robot spoke"),
    Input(KNOWN_SPEAKER, "(T,)", "int64", "the transcript's speaker slot, -1 unknown"),
    Input(CUES, "(T, N_CUES)", "float32", "text cues (inputs.session.CUES)"),
    Input(NAMED, "(T, P)", "float32", "the turn names human h"),
    Input(AUDIO, "(T, N_AUDIO)", "float32", "audio cues (zeros: no microphone)"),
    Input(MOUTH, "(T, P)", "float32", "each human's mouth motion"),
    Input(VIDEO_ABSENT, "()", "bool", "the log's video is a placeholder"),
)}
PER_SESSION = (VIDEO_ABSENT,)  # one value a session: stacked in a batch, not padded

# What training adds to a session's inputs: the masks and the targets.
SLOT_MASK = "slot_mask"
CLASS_MASK = "class_mask"
SPEAKER = "speaker"
LISTENERS = "listeners"
RESPONSE = "response"
SPEAKER_PRIOR = "speaker_prior"
RESPONSE_PRIOR = "response_prior"
TARGETS: dict[str, Input] = {i.name: i for i in (
    Input(SLOT_MASK, "(S,)", "bool", "the slots the session fills"),
    Input(CLASS_MASK, "(R,)", "bool", "the response classes possible in the session"),
    Input(SPEAKER, "(T,)", "int64", "the speaker slot, IGNORE unlabelled"),
    Input(LISTENERS, "(T, S)", "float32", "the listeners, 0/1"),
    Input(RESPONSE, "(T,)", "int64", "the response class, IGNORE unlabelled"),
    Input(SPEAKER_PRIOR, "(T, S)", "float32", "the speaker prior of the KL term"),
    Input(RESPONSE_PRIOR, "(T, R)", "float32", "the response prior of the KL term"),
)}
PER_SESSION_TARGETS = (SLOT_MASK, CLASS_MASK)


def check_length(n: int, n_positions: int, where: str | None) -> None:
    """Refuse a session whose utterance ``n`` (1-based: its length, or the utterance a
    stream has reached) is past the ``n_positions`` a model holds."""
    if n > n_positions:
        raise ModelError(f"the session reaches utterance {n}; the model holds at most "
                         f"{n_positions} utterances a session (n_positions)", where,
                         "split the session into shorter logs")


__all__ = ["AUDIO", "CLASS_MASK", "CUES", "FACES", "HEADS", "INPUTS", "IS_ROBOT",
           "KNOWN_SPEAKER", "LISTENERS", "MOUTH", "NAMED", "PER_SESSION",
           "PER_SESSION_TARGETS", "RESPONSE", "RESPONSE_PRIOR", "SLOT_MASK", "SPEAKER",
           "SPEAKER_PRIOR", "TARGETS", "TEXT", "TIMING", "VIDEO", "VIDEO_ABSENT", "Input",
           "check_length"]
