"""One utterance of a log -> the model's inputs: frames, head crops, timing, who spoke,
what the microphone heard.

``SessionInputs`` is the one path from an utterance window to model inputs; the
training cache (``dataset.load_session``) and streaming (``predict.StreamingPredictor``)
both call it, window by window in utterance order, so training and replay see the
same inputs. It keeps the little state a session needs (the time origin and the end
of the utterances so far, for the gap feature) and nothing else.

Participants are slots (``vocabulary``): slot 0 is the robot, slots 1..4 the humans
in the order the session metadata lists them.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from mhri_replay.core.constants import CAMERA_EYE, CAMERA_SCENE, ROBOT_ID, ROLE_ROBOT
from mhri_replay.core.errors import ConfigError, LogError, ModelError
from mhri_replay.core.limits import MAX_UTTERANCE_FRAME_BYTES
from mhri_replay.core.vocabulary import MAX_HUMANS, ROBOT_SLOT
from mhri_replay.inputs.face_features import N_FACE_FEATURES, face_features
from mhri_replay.inputs.vad import SpeechActivity, no_microphone
from mhri_replay.logs.face_format import FaceBox
from mhri_replay.logs.format import SessionInfo
from mhri_replay.logs.reader import Frame, UtteranceWindow

CAMERAS = (CAMERA_SCENE, CAMERA_EYE)  # the model's camera order
N_PERSON_FEATURES = len(CAMERAS) * N_FACE_FEATURES  # a human's face features (inputs.face_features)
N_TIMING = 4
UNKNOWN_SPEAKER = -1  # the transcript does not say who spoke


@dataclass(frozen=True)
class FrameConfig:
    """How an utterance's video is sampled.

    The defaults keep a session's decoded frames near 1 MB and the CNN cheap on a
    CPU: at 96x72 grey a head of the simulated 160x120 and 128x96 cameras is still
    8-10 pixels tall (at 64x48 the mouth vanishes), and 4 frames spread over the
    window always include its last frame (the end-of-utterance glance).
    """

    frames_per_camera: int = 4
    width: int = 96
    height: int = 72
    head_crop: int = 24  # side of a head crop in pixels (0: none). Heads are cut out of the
    # full-resolution frames where the session's camera calibration and participant
    # positions project them: in a downsampled frame a head is a few pixels, its yaw lost
    pixels: bool = True  # False: the frames are not decoded at all (a model that reads
    # people through the faces topics, ``inputs.face_features``, and no pixels)

    def __post_init__(self) -> None:
        if not isinstance(self.pixels, bool):
            raise ConfigError(f"pixels={self.pixels!r}", "frame configuration", "use true or false")
        if not 1 <= self.frames_per_camera <= 32:
            raise ConfigError(
                f"frames_per_camera={self.frames_per_camera} is out of range",
                "--frames",
                "use 1..32",
            )
        if not (16 <= self.width <= 512 and 16 <= self.height <= 512):
            raise ConfigError(
                f"frame size {self.width}x{self.height} is out of range",
                "--size",
                "use 16..512 pixels a side",
            )
        if self.head_crop and not 8 <= self.head_crop <= 128:
            raise ConfigError(
                f"head_crop={self.head_crop} is out of range",
                "--head-crop",
                "use 0 (off) or 8..128 pixels",
            )
        if self.utterance_bytes > MAX_UTTERANCE_FRAME_BYTES:
            raise ConfigError(
                f"{self.frames_per_camera} frames of {self.width}x{self.height} "
                f"with {self.head_crop}-pixel head crops take "
                f"{self.utterance_bytes:,} bytes an utterance, over the "
                f"{MAX_UTTERANCE_FRAME_BYTES:,} byte limit",
                "--frames",
                "use fewer or smaller frames",
            )

    @property
    def utterance_bytes(self) -> int:
        """Bytes of one utterance's decoded frames and head crops (both cameras), as
        declared: checked against the limit whether or not ``pixels`` decodes them."""
        k = self.frames_per_camera
        return 2 * k * (self.width * self.height + MAX_HUMANS * self.head_crop**2)


def slot_ids(info: SessionInfo) -> list[str]:
    """Participant id of each slot: the robot first, then the humans in metadata order."""
    humans = [p.id for p in info.humans]
    if len(humans) > MAX_HUMANS:
        raise ModelError(
            f"the session has {len(humans)} humans; the model has slots for {MAX_HUMANS}",
            info.session_id,
            "split the session or drop people",
        )
    robot = [p.id for p in info.participants if p.role == ROLE_ROBOT]
    return [robot[0] if robot else ROBOT_ID, *humans]


# -- text: the words that carry addressing -------------------------------------------------
#
# A transcript's own names tie a model to one robot and one group ("Sota", "Ken"), so the
# model reads the text with the robot's names replaced by "robot" and the humans' by
# "name", and gets which human a turn names as a per-slot flag beside a few cues that
# transfer between settings: a question mark (manual transcripts keep it; ASR usually
# drops it), second person, a name.

_TOKEN = re.compile(r"[a-z0-9']+|\?")
ROBOT_WORD, NAME_WORD = "robot", "name"
SECOND_PERSON = frozenset({"you", "your", "you're", "yours", "yourself", "you'll", "you've"})
CUES = ("question", "ends with '?'", "names the robot", "second person", "names a human")
N_CUES = len(CUES)


def _name_words(name: str, pid: str) -> str | None:
    """The word a participant is called by in speech: the first word of its name, when
    it has one (an unnamed participant's name is its id) of at least 2 letters."""
    words = _TOKEN.findall(name.casefold())
    if not words or name == pid or len(words[0]) < 2 or words[0] == "?":
        return None
    return words[0]


def robot_names(info: SessionInfo) -> frozenset[str]:
    """The words that name the robot: "robot" and the robot's name."""
    named = (_name_words(p.name, p.id) for p in info.participants if p.role == ROLE_ROBOT)
    return frozenset({ROBOT_WORD, *filter(None, named)})


def human_names(info: SessionInfo) -> list[str | None]:
    """The word each human slot is called by (None: unnamed)."""
    return [_name_words(p.name, p.id) for p in info.humans[:MAX_HUMANS]]


@dataclass(frozen=True)
class TextCues:
    text: str  # the model's text: lower case, '?' kept, names replaced
    cues: np.ndarray  # (N_CUES,) float32 0/1, in CUES order
    named: np.ndarray  # (MAX_HUMANS,) float32 0/1: the turn names human slot h


def text_cues(text: str, robot: frozenset[str], humans: list[str | None]) -> TextCues:
    """What the model reads of a turn's words (see the comment above)."""
    tokens = _TOKEN.findall(text.casefold())
    named = np.zeros(MAX_HUMANS, np.float32)
    out = []
    for tok in tokens:
        if tok in robot:
            out.append(ROBOT_WORD)
        elif tok in humans:
            named[humans.index(tok)] = 1.0
            out.append(NAME_WORD)
        else:
            out.append(tok)
    cues = np.array(
        [
            ("?" in tokens),
            bool(tokens) and tokens[-1] == "?",
            ROBOT_WORD in out,
            any(t in SECOND_PERSON for t in tokens),
            named.any(),
        ],
        np.float32,
    )
    return TextCues(" ".join(out), cues, named)


def names_robot(text: str, robot: frozenset[str]) -> bool:
    return any(t in robot for t in _TOKEN.findall(text.casefold()))


def placeholder_video(info: SessionInfo) -> bool:
    """The log's cameras are all placeholders (an import with --blank-video): its frames
    carry nothing, and the model leaves them out."""
    placeholders = info.extra.get("placeholder_video") if isinstance(info.extra, dict) else None
    return isinstance(placeholders, list) and set(CAMERAS) <= set(placeholders)


def timing_features(start_s: float, end_s: float, prev_end_s: float | None) -> np.ndarray:
    """(N_TIMING,) float32: duration, gap to the previous utterance (negative = overlap),
    overlap flag, time since the first utterance; scaled to about unit range.
    ``start_s`` and ``end_s`` are seconds since the session's first utterance."""
    gap = 0.0 if prev_end_s is None else start_s - prev_end_s
    return np.array(
        [(end_s - start_s) / 5.0, min(max(gap, -3.0), 6.0) / 2.0, float(gap < 0), start_s / 300.0],
        dtype=np.float32,
    )


@lru_cache(maxsize=1024)
def _spread(n: int, k: int) -> tuple[int, ...]:
    # once for each window length: np.linspace costs more than the rest of a pick
    return tuple(np.linspace(0, n - 1, k).round().astype(int).tolist())


def pick(frames: list[Frame], k: int) -> list[Frame]:
    """k frames spread evenly over the window, the first and the last included."""
    if not frames:
        return []
    return [frames[i] for i in _spread(len(frames), k)]


HeadBox = tuple[float, float, float]  # (u, v, half side) in pixels


def head_boxes(info: SessionInfo, camera: str) -> list[HeadBox | None]:
    """Where each human's head is in a camera: (u, v, half side) in pixels, from the
    pinhole calibration and the participant's position (eye height); None when the
    camera has no calibration or the head is behind it."""
    cam = next((c for c in info.cameras if c.name == camera), None)
    out: list[HeadBox | None] = []
    for p in info.humans[:MAX_HUMANS]:
        uvd = cam.project(p.position) if cam is not None else None
        if uvd is None or uvd[2] <= 0.1:
            out.append(None)
            continue
        u, v, depth = uvd
        out.append((u, v, max(4.0, cam.fx * 0.16 / depth)))  # a 0.32 m box: head and mouth
    return out


# A face detector's box spans brow to chin, about 0.2 m; the calibrated box is 0.32 m.
FACE_TO_HEAD = 1.6


def head_patch(img: np.ndarray, box: HeadBox) -> np.ndarray | None:
    """The square of ``img`` (H, W) a head box covers, at its full resolution; None when
    the head is outside the frame (OpenCV crashes on far centres). A box larger than the
    frame (a camera very close, a long lens) is the frame: the crop never allocates more
    than the image itself. The one crop of the model's head crops and of the speakers'
    mouth motion."""
    import cv2

    u, v, half = box
    rows, cols = img.shape[:2]
    half = min(half, max(rows, cols) / 2)
    if not (-half <= u <= cols + half and -half <= v <= rows + half):
        return None
    side = max(1, int(2 * half))
    return cv2.getRectSubPix(img, (side, side), (u, v))


def tracked_boxes(
    faces: dict[int, list[FaceBox]], humans: list[str]
) -> Callable[[int], list[HeadBox | None]]:
    """Head boxes from a camera's face tracks: at a frame time, each human's tracked face
    widened to the calibrated box's extent; None where the human's face is not tracked."""

    def at(t_ns: int) -> list[HeadBox | None]:
        seen = {b.participant: b for b in faces.get(t_ns, ()) if b.participant}
        return [
            (
                seen[p].center[0],
                seen[p].center[1],
                max(4.0, FACE_TO_HEAD * max(seen[p].w, seen[p].h) / 2),
            )
            if p in seen
            else None
            for p in humans
        ]

    return at


def decode_frames(
    frames: list[Frame],
    cfg: FrameConfig,
    where: str,
    boxes: list[HeadBox | None] | None = None,
    tracked: Callable[[int], list[HeadBox | None]] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(K, H, W) uint8 grey frames and (MAX_HUMANS, K, c, c) head crops; a window without
    frames (a very short utterance) is black. A head is cut where ``boxes`` (the
    calibration) puts it, else where ``tracked`` (the face tracks) puts it in that frame."""
    import cv2

    k, c = cfg.frames_per_camera, cfg.head_crop
    out = np.zeros((k, cfg.height, cfg.width), dtype=np.uint8)
    heads = np.zeros((MAX_HUMANS, k, c, c), dtype=np.uint8)
    for i, f in enumerate(pick(frames, k)):
        img = cv2.imdecode(np.frombuffer(f.data, np.uint8), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise LogError(
                f"the frame of camera '{f.camera}' logged at {f.t_ns} ns is not a decodable image",
                where,
                "the log is damaged; run `mhri-replay recover` or re-record",
            )
        # dst: resized straight into the output, no copy. INTER_LINEAR, not INTER_AREA: at
        # these fractional scales (160x120 or 128x96 to 96x72) it costs 9-14 us a frame
        # against 27-50 us, and the shipped model's figures on eval are the same within 0.1
        cv2.resize(img, (cfg.width, cfg.height), dst=out[i], interpolation=cv2.INTER_LINEAR)
        at = boxes or [None] * MAX_HUMANS
        if tracked is not None and c and any(b is None for b in at):
            at = [b if b is not None else t for b, t in zip(at, tracked(f.t_ns), strict=False)]
        for h, box in enumerate(at):
            patch = head_patch(img, box) if box is not None and c else None
            if patch is not None:
                cv2.resize(patch, (c, c), dst=heads[h, i], interpolation=cv2.INTER_AREA)
    return out, heads


# The mouth in a head crop (rows, columns as shares of the side): below the centre, where
# the calibrated 0.32 m box and a widened face box both put it.
MOUTH_ROWS, MOUTH_COLS = (0.55, 0.85), (0.3, 0.7)
UPPER_ROWS = (0.15, 0.45)  # the eyes and brow: move with the head, not with speech
MOTION_SCALE = 16.0  # grey levels of mean frame-to-frame change that make a cue of 1


def mouth_motion(heads: np.ndarray) -> np.ndarray:
    """(..., 2, P, K, c, c) uint8 head crops -> (..., P) float32 in [0, 1]: how much each
    human's mouth region changes from frame to frame beyond what the upper face does
    (a head turning moves both), averaged over the cameras that see the human; 0 where
    no camera does or the crops are off."""
    *lead, cams, people, k, c, _ = heads.shape
    if c == 0 or k < 2:
        return np.zeros((*lead, people), np.float32)

    def change(rows: tuple[float, float], cols: tuple[float, float]) -> np.ndarray:
        r0, r1 = int(rows[0] * c), max(int(rows[0] * c) + 1, int(rows[1] * c))
        c0, c1 = int(cols[0] * c), max(int(cols[0] * c) + 1, int(cols[1] * c))
        region = heads[..., r0:r1, c0:c1].astype(np.float32)  # (..., 2, P, K, h, w)
        return np.abs(np.diff(region, axis=-3)).mean((-3, -2, -1))  # (..., 2, P)

    motion = np.clip(change(MOUTH_ROWS, MOUTH_COLS) - change(UPPER_ROWS, MOUTH_COLS), 0, None)
    seen = heads.reshape(*lead, cams, people, -1).any(-1)  # (..., 2, P) a crop was cut
    n = seen.sum(-2)  # (..., P)
    total = (motion * seen).sum(-2) / np.maximum(n, 1)
    return np.clip(total / MOTION_SCALE, 0, 1).astype(np.float32)


@dataclass
class UtteranceInputs:
    """The model's inputs of one utterance, before the text and video encoders; by the
    names of ``inputs.contract``: ``contract.utterance_row``."""

    frames: np.ndarray | None  # (2, K, H, W) uint8 grey, cameras in CAMERAS order
    heads: np.ndarray | None  # (2, MAX_HUMANS, K, c, c) uint8 head crops (zeros: none);
    # both None when the frames are not decoded (``SessionInputs(decode=False)``)
    timing: np.ndarray  # (N_TIMING,) float32
    is_robot: bool  # the transcript says the robot spoke (an input: the robot knows its turns)
    speaker: int  # the transcript's speaker as a slot, UNKNOWN_SPEAKER when it has none
    text: str  # the model's text (``text_cues``)
    cues: np.ndarray  # (N_CUES,) float32
    named: np.ndarray  # (MAX_HUMANS,) float32
    audio: np.ndarray  # (N_AUDIO,) float32 audio cues (``vad.AUDIO_CUES``; zeros: no microphone)
    # (MAX_HUMANS, N_PERSON_FEATURES) float32 (``inputs.face_features``; zeros: none)
    faces: np.ndarray
    window: UtteranceWindow | None = None  # what they were made from, and by whom: what a
    session: SessionInputs | None = None  # new input's ``contract.Input.extract`` reads


class SessionInputs:
    """Call it on a session's utterance windows in order: each gives its UtteranceInputs.
    ``speech`` is the log's voice activity (``vad.speech_activity``; None: no microphone);
    ``decode=False`` leaves the frames undecoded (a model that reads neither frames, head
    crops nor mouths)."""

    def __init__(
        self,
        info: SessionInfo,
        cfg: FrameConfig,
        where: str = "",
        speech: SpeechActivity | None = None,
        decode: bool = True,
    ):
        self.cfg = cfg
        self.decode = decode
        self.where = where or info.session_id
        self.ids = slot_ids(info)
        self.boxes = [head_boxes(info, cam) for cam in CAMERAS]
        self.humans = [p.id for p in info.humans[:MAX_HUMANS]]
        self.slot = {pid: i for i, pid in enumerate(self.ids)}
        self.robot_names, self.human_names = robot_names(info), human_names(info)
        self.video_absent = placeholder_video(info)
        self.sizes = {c.name: (c.width, c.height) for c in info.cameras}
        self.speech = speech
        self.origin_ns: int | None = None  # start of the session's first utterance
        self.prev_end_s: float | None = None  # latest end of the utterances so far

    def __call__(self, window: UtteranceWindow) -> UtteranceInputs:
        u = window.utterance
        where = f"{self.where}: utterance '{u.id}'"
        decoded = (
            [
                decode_frames(
                    window.frames.get(cam, []),
                    self.cfg,
                    where,
                    boxes,
                    tracked_boxes(window.faces[cam], self.humans) if cam in window.faces else None,
                )
                for cam, boxes in zip(CAMERAS, self.boxes, strict=True)
            ]
            if self.decode and self.cfg.pixels
            else []
        )
        if self.origin_ns is None:
            self.origin_ns = u.start_ns
        start_s, end_s = (u.start_ns - self.origin_ns) / 1e9, (u.end_ns - self.origin_ns) / 1e9
        timing = timing_features(start_s, end_s, self.prev_end_s)
        self.prev_end_s = end_s if self.prev_end_s is None else max(self.prev_end_s, end_s)
        words = text_cues(u.text, self.robot_names, self.human_names)
        audio = self.speech.cues(u.start_ns, u.end_ns) if self.speech else no_microphone()
        frames = np.stack([d[0] for d in decoded]) if decoded else None
        heads = np.stack([d[1] for d in decoded]) if decoded else None
        times = {c: [f.t_ns for f in window.frames.get(c, ())] for c in CAMERAS}
        faces = face_features(window.faces, times, CAMERAS, self.humans, self.sizes)
        return UtteranceInputs(
            frames,
            heads,
            timing,
            u.speaker == self.ids[ROBOT_SLOT],
            self.slot.get(u.speaker or "", UNKNOWN_SPEAKER),
            words.text,
            words.cues,
            words.named,
            audio,
            faces,
            window,
            self,
        )
