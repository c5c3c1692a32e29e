"""Every knob of the scenario simulator, in one typed, documented, self-checking config.

Defaults reproduce the paper's corpus (Zhu, Miyoshi, Okafuji 2025, section IV-A) and
the calibration in the simulator spec (docs/simulator.md): 60 sessions, about 82 minutes, about
1,111
utterances, 16.7 % casual sessions, about 10 % multi-listener utterances, 15-20 %
misaligned gaze, and a gaze if-then rule near 30.0 / 65.5 / 59.5 %. Each cue is only
partly reliable; its reliability is a knob here so that it can be recalibrated.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from mhri_replay.core.errors import InputError
from mhri_replay.core.vocabulary import MAX_HUMANS


@dataclass
class SimConfig:
    # --- corpus --------------------------------------------------------------------
    seed: int = 0
    """Seeds everything; a session's randomness depends only on (seed, session index)."""
    humans: int = 2
    """Humans a session (1-4); the paper has two."""
    humans_max: int = 0
    """Above ``humans``: each session has ``humans`` to ``humans_max`` humans, drawn from
    (seed, session index) (``--humans 1-4``); 0 = every session has ``humans``."""
    manual_transcripts: float = 0.0
    """Share of sessions whose transcript is a manual one (the words as said, cased,
    questions ending in '?') rather than ASR output; drawn from (seed, session index)."""
    casual_share: float = 0.167
    """Share of casual (open chat) sessions; the paper: 10 of 60 = 16.7 %."""

    # --- scene (metres, degrees) -------------------------------------------------------
    human_distance: tuple[float, float] = (1.0, 1.3)
    """Range of a human's distance from the robot (docs/simulator.md, 'Scene')."""
    human_bearing: tuple[float, float] = (25.0, 40.0)
    """Range of the absolute bearing of the two humans, either side of the robot."""
    robot_height: float = 1.0
    """Sota is about 1 m tall (on its stand); its eyes are a little below."""
    human_height: tuple[float, float] = (1.5, 1.8)
    """Range of the humans' eye height."""

    # --- cameras ---------------------------------------------------------------------
    fps: float = 10.0
    """Frame rate of both cameras (the paper samples video at about 10 fps)."""
    scene_size: tuple[int, int] = (160, 120)
    """Scene camera (width, height) in pixels: the whole group, from about 3.5 m."""
    scene_distance: float = 3.5
    scene_camera_height: float = 2.2
    scene_fov_deg: float = 40.0
    """Horizontal field of view of the scene camera."""
    eye_size: tuple[int, int] = (128, 96)
    """Robot-eye camera (width, height), at the robot's eye level, facing the humans."""
    eye_fov_deg: float = 96.0
    jpeg_quality: int = 50
    """Moderate, so that a 3-minute session stays near 2 MB."""
    pixel_noise: float = 2.0
    """Standard deviation of the per-frame pixel noise (0-255 scale)."""

    # --- the faces topics, as the faces pass would see the 3-D heads (docs/simulator.md) --
    faces_jitter: float = 0.015
    """Noise of a detected box's position and size, as a share of its height (measured on
    the real clip, detection on every frame: 0.6-2.1 %)."""
    faces_landmark_jitter: float = 0.01
    """Noise of each landmark, as a share of the box's height (real clip: 0.7-1.2 %)."""
    faces_miss: float = 0.03
    """Chance a visible face is missed on a key frame (real clip: 0 of 112; 0.03 is the
    95 % upper bound of that count)."""
    faces_stray_per_min: float = 1.0
    """Spurious detections that last long enough to become a track, a minute a camera."""
    faces_switch_per_min: float = 0.5
    """Identity switches (two people's tracks swapped for 1-3 s), a minute a camera."""
    faces_min_px: float = 6.0
    """Faces shorter than this (pixels) are not found."""
    faces_rate_hz: float = 0.0
    """Key frames the faces pass detects a second (``record faces --faces-rate``); 0: the
    pass's default (3 a second). The fps gives landmarks on every frame: mouth motion at
    the camera's rate, not aliased at 3 Hz (docs/model.md, 'Where the points are lost')."""
    lighting_jitter: float = 0.08
    """Per-session brightness change, +- this fraction."""
    passer_by_rate: float = 0.02
    """Chance a second that a passer-by starts crossing the scene camera's background."""

    # --- timing (seconds) ----------------------------------------------------------------
    utterance_median_s: float = 3.4
    """Median human utterance length (lognormal); with robot turns the mean is ~4.4 s."""
    utterance_sigma: float = 0.38
    """Lognormal sigma of human utterance lengths."""
    robot_turn_s: tuple[float, float] = (5.0, 7.0)
    """Range of a robot turn's length."""
    human_gap_s: float = 0.2
    """Mean gap between human turns."""
    overlap_share: float = 0.12
    """Share of human-after-human turns that start slightly before the previous ends."""
    robot_latency_s: tuple[float, float] = (0.6, 1.2)
    """Range of the robot's answer latency."""
    gaze_shift_s: tuple[float, float] = (0.15, 0.3)
    """Range of a gaze shift's duration."""

    # --- conversation -----------------------------------------------------------------
    robot_greets_first: float = 0.35
    """Share of sessions where the robot opens; otherwise the humans notice it first."""
    human_greets: float = 0.3
    """When the humans notice the robot: chance that one greets it (vs. the robot opening)."""
    offer_help: float = 0.5
    """When the robot opened: chance it offers help after the humans greet it back."""
    request_blocks: tuple[int, int] = (1, 3)
    """Range of request blocks in a task session."""
    hold_rate: float = 0.15
    """Chance that a later request to the robot is held by a human continuation (0.25
    before the real mpgt dialogues, where 71 % of questions are answered: 0.15 moves the
    simulator's 47 % to 52 % with the gaze rule still at the paper's figures)."""
    hold_rate_first: float = 0.60
    """Chance that the session's first request is held (first requests are held more)."""
    discussion_turns: tuple[int, int] = (1, 2)
    """Range of human-human turns after the robot's answer."""
    about_robot_share: float = 0.35
    """Share of human-human discussion turns that talk about the robot."""
    indirect_need: float = 0.3
    """Chance a request block ends with an indirect need said between the humans."""
    indirect_takeup: float = 0.6
    """Chance the robot takes up an indirect need proactively."""
    ack: float = 0.5
    """Chance the requester acknowledges the robot's answer."""
    ack_reply: float = 0.4
    """Chance the robot replies to an acknowledgement ("okay, thanks"); 0.55 before the
    real mpgt dialogues, where the robot answers 52 % of thanks (the simulator 77 %)."""
    followup: float = 0.25
    """Chance of a follow-up question to the robot after the discussion."""
    closing_thanks_both: float = 0.5
    """Chance that the partner thanks the robot too at the end, before its goodbye (the
    first thanks then goes unanswered); 0.25 before the real mpgt dialogues, where a
    thanks is often followed by the other person's."""
    casual_questions: tuple[int, int] = (3, 5)
    """Range of questions to the robot in a casual session."""
    casual_reaction: float = 0.35
    """Chance the robot reacts to a comment about it between the humans."""
    respond_to_both: float = 0.2
    """Chance a robot answer addresses both humans when both took part in the request
    (0.25 before closing_thanks_both rose: the multi-listener share stays near 10 %)."""
    multi_listener_human: float = 0.06
    """Chance a human turn to the robot is also addressed to the partner."""

    # --- gaze (docs/simulator.md, 'Gaze') -----------------------------------------------------
    gaze_to_robot_when_addressed: float = 0.87
    """Addressed to the robot: dominant gaze at the robot; the rest partner or nobody."""
    gaze_none_when_addressed: float = 0.5
    """Of the addressed-to-robot rest: share looking at nobody (else the partner)."""
    gaze_about_robot: tuple[float, float] = (0.62, 0.30)
    """Talk about the robot between the humans: (partner, robot); the rest nobody."""
    gaze_partner_other: float = 0.96
    """Other human-human talk: dominant gaze at the partner; the rest nobody or robot."""
    look_away_start: float = 0.4
    """Long utterances (> 3 s): chance to start looking at nobody for 0.4-1 s."""
    end_glance: float = 0.5
    """Misaligned utterance: chance the last half second goes to the true addressee."""
    head_pose_confusion: float = 0.15
    """Chance an utterance's rendered head yaw is turned halfway toward another target."""
    listener_at_speaker: float = 0.8
    """Chance a listener looks at the speaker during an utterance."""
    anticipate_next: float = 0.6
    """Chance the unaddressed human's end-of-utterance gaze goes to whoever speaks next."""
    pre_speech_hit: float = 0.5
    """Chance a human about to continue shows a small mouth opening just before."""
    pre_speech_false_alarm: float = 0.08
    """Chance of that mouth opening in a human who does not speak next."""
    mouth_hz: tuple[float, float] = (4.0, 6.0)
    """Range of the speaking mouth's open-close rate."""

    # --- text (docs/simulator.md, 'Which cue lives where') ----------------------------------------
    addressing_words_robot: float = 0.60
    """Chance of robot-addressing words ("excuse me", "can you", a vocative) to the robot."""
    addressing_words_other: float = 0.08
    """Chance of such words in a human-human turn."""
    hold_marker: float = 0.5
    """Chance a held utterance carries a hold marker ("and...", "um", "right?")."""
    disfluency: float = 0.2
    """Chance of a filler ("uh", "um") inserted in an utterance."""
    word_error_rate: float = 0.25
    """Mean per-session ASR word error rate."""
    wer_spread: float = 0.05
    """Per-session spread (standard deviation) of the word error rate."""
    wer_overlap_extra: float = 0.10
    """Extra word error rate in overlapping speech."""
    wer_far_extra: float = 0.05
    """Extra word error rate for the human farther from the robot's microphone."""
    label_noise: float = 0.03
    """Chance an annotator's response label is replaced by another plausible one."""

    def __post_init__(self) -> None:
        def bad(name: str, what: str) -> InputError:
            return InputError(
                f"{name}={getattr(self, name)!r}: {what}",
                "simulator config",
                "fix the value (mhri-replay record synth --config KEY=VALUE)",
            )

        if not 1 <= self.humans <= MAX_HUMANS:
            raise bad("humans", f"must be between 1 and {MAX_HUMANS}")
        if self.humans_max and not self.humans <= self.humans_max <= MAX_HUMANS:
            raise bad("humans_max", f"must be 0 or between humans and {MAX_HUMANS}")
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("seed",):
                continue
            if isinstance(v, tuple):
                if len(v) != 2 or (f.name not in _SIZES and v[0] > v[1]):
                    raise bad(f.name, "must be a (low, high) pair with low <= high")
                if any(x < 0 for x in v):
                    raise bad(f.name, "must not be negative")
            elif isinstance(v, float) and v < 0:
                raise bad(f.name, "must not be negative")
        probabilities = [
            f.name for f in fields(self) if f.type == "float" and f.name not in _NOT_PROBABILITIES
        ]
        for name in probabilities:
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise bad(name, "is a probability: must be between 0 and 1")
        if sum(self.gaze_about_robot) > 1.0:
            raise bad("gaze_about_robot", "the two shares must sum to at most 1")
        if self.fps <= 0 or self.fps > 60:
            raise bad("fps", "must be in (0, 60]")
        if not 10 <= self.jpeg_quality <= 100:
            raise bad("jpeg_quality", "must be between 10 and 100")
        for name in ("scene_size", "eye_size"):
            w, h = getattr(self, name)
            if not (32 <= w <= 1920 and 24 <= h <= 1080):
                raise bad(name, "must be (width, height) within 32x24 .. 1920x1080")
        if self.request_blocks[0] < 1 or self.casual_questions[0] < 1:
            raise bad(
                "request_blocks" if self.request_blocks[0] < 1 else "casual_questions",
                "needs at least 1",
            )
        if not 1.0 <= self.scene_fov_deg <= 150 or not 1.0 <= self.eye_fov_deg <= 150:
            raise bad("scene_fov_deg", "fields of view must be between 1 and 150 degrees")
        if self.utterance_median_s <= 0.3:
            raise bad("utterance_median_s", "must be over 0.3 s")


_SIZES = {"scene_size", "eye_size", "gaze_about_robot"}  # pairs, not ranges
_NOT_PROBABILITIES = {
    "robot_height",
    "scene_distance",
    "scene_camera_height",
    "scene_fov_deg",
    "eye_fov_deg",
    "fps",
    "pixel_noise",
    "utterance_median_s",
    "utterance_sigma",
    "human_gap_s",
    "faces_stray_per_min",
    "faces_switch_per_min",
    "faces_min_px",
    "faces_rate_hz",
}


def parse_overrides(config: SimConfig, pairs: list[str]) -> SimConfig:
    """Apply ``KEY=VALUE`` overrides (``--config hold_rate=0.3``); ranges as ``lo,hi``."""
    values: dict[str, Any] = {f.name: getattr(config, f.name) for f in fields(config)}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        key = key.strip().replace("-", "_")
        if not sep:
            raise InputError(
                f"config override '{pair}' is not KEY=VALUE",
                "--config",
                "write it like --config hold_rate=0.3",
            )
        if key not in values:
            raise InputError(
                f"unknown config key '{key}'", "--config", f"keys: {', '.join(sorted(values))}"
            )
        current = values[key]
        try:
            if isinstance(current, tuple):
                parts = [p for p in raw.replace(" ", "").split(",") if p]
                cast = type(current[0])
                values[key] = tuple(cast(float(p)) if cast is int else cast(p) for p in parts)
            elif isinstance(current, int):
                values[key] = int(raw)
            else:
                values[key] = float(raw)
        except ValueError:
            raise InputError(
                f"config value '{raw}' for '{key}' is not a number",
                "--config",
                f"'{key}' takes a value like {current!r}",
            ) from None
    return SimConfig(**values)
