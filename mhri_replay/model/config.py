"""The model's configuration, without torch: what a checkpoint's ``model_args`` and a
weights-only file describe, read by the network (``model.network``) and by its folded
streaming step (``model.streaming``) alike."""

from __future__ import annotations

from dataclasses import dataclass, field

from mhri_replay.core.errors import ConfigError
from mhri_replay.core.limits import MAX_POSITIONS
from mhri_replay.core.vocabulary import MAX_HUMANS
from mhri_replay.inputs.contract import n_cue_inputs
from mhri_replay.inputs.session import CUES, N_CUES, FrameConfig

NEG = -1e9  # logit of an absent slot or an impossible response class

# -- the layout model/network.py and model/streaming.py share ---------------------------
# The cue vector (``ModelConfig.n_cues``): the text cues in inputs.session.CUES order,
# then the audio cues and each human's mouth motion when the model reads them.
CUE_ENDS_WITH_QUESTION = CUES.index("ends with '?'")
# M_r's per-human cues, in this order; the last two are the flags the transcript and the
# words give (``ADDRESS_FLAGS``), the others M_s's distributions.
ADDRESS_CUES = (
    "P(speaker = h)",
    "P(listener: robot)",
    "P(listener: h)",
    "the transcript says h spoke",
    "the turn names h",
)
N_ADDRESS_CUES = len(ADDRESS_CUES)
ADDRESS_FLAGS = slice(N_ADDRESS_CUES - 2, N_ADDRESS_CUES)  # (spoke, named)
# What the session says before a turn, computed from the robot's turns (no new input):
# the previous turn was the robot's; turns since the robot last spoke, clipped at
# TURNS_SINCE_CLIP and scaled to 0..1 (1: it has not spoken); the robot's last turn
# ended with '?'. The wide path reads [text features, cues, TURN_CONTEXT].
TURN_CONTEXT = (
    "previous turn the robot's",
    "turns since the robot spoke",
    "the robot's last turn ended with '?'",
)
N_TURN_CONTEXT = len(TURN_CONTEXT)
TURNS_SINCE_CLIP = 5


def cnn_grid(height: int, width: int) -> tuple[int, int]:
    """Token grid of SmallCNN: a 4x4 stride-4 stem, then a stride-2 convolution."""
    height, width = height // 4, width // 4
    return (height + 1) // 2, (width + 1) // 2


# What a model file means by a field it does not state: the files written before the
# field existed (or before its default became the shipped recipe's) had these values.
UNSTATED = {
    "video": "cnn",
    "people": "crops",
    "wide": False,
    "wide_text": False,
    "audio_cues": False,
    "mouth_cues": False,
}


@dataclass
class ModelConfig:
    """Architecture; the defaults are the shipped model's recipe (no frames, people
    through the faces pass, the wide path; the training half is ``engine.train``'s
    ``TrainConfig``). The paper uses a GPT-2 backbone with dropout 0.1 over frozen
    InternVideo2 and text features; here everything is small enough to train on a CPU
    in minutes (about 0.3 M parameters with the CNNs)."""

    n_responses: int = 4  # "none", A, B, A+B for two humans
    d_model: int = 64
    n_head: int = 4
    n_layer: int = 2
    n_queries: int = 4  # text-conditioned queries over the frame tokens
    dropout: float = 0.1  # paper
    n_positions: int = 512  # longest session, in utterances
    text_dim: int = 512
    video: str = "none"  # "none": no frame tokens (the people's slot tokens are the video);
    # "cnn": SmallCNN on frames; "features": frozen tokens (Nv, video_dim)
    people: str = "faces"  # a human's slot token from "faces": the faces pass's tracks and
    # landmarks (FaceEncoder over inputs.face_features), or "crops": head crops (HeadCropEncoder)
    video_dim: int = 32  # CNN channels, or the frozen encoder's feature size
    video_tokens: int = 216  # tokens an utterance (set from the frame size for the CNN)
    frames: FrameConfig = field(default_factory=FrameConfig)  # with head crops, slot tokens
    use_text: bool = True
    use_video: bool = True
    response_state: int = 4  # M_r sees this narrow projection of the state beside P(speaker)
    # and P(listeners): with about a thousand labelled utterances a full-width state lets it
    # memorise sessions instead of leaning on the scene recognition
    audio_cues: bool = False  # the N_AUDIO audio cues join the text cues (off: the models
    # trained before they existed load and decide as they did)
    mouth_cues: bool = False  # and each human's mouth motion (inputs.mouth_motion)
    wide: bool = True  # a linear path from [cues, turn context] to the "respond at all"
    # logit (a model file that does not state it has none: ``UNSTATED``)
    wide_text: bool = False  # the wide path also reads the text features

    @property
    def n_wide(self) -> int:
        """Inputs of the wide path: the text features (when the model reads text), the
        cue vector and the turn context; 0 without it."""
        text = self.text_dim * (self.use_text and self.wide_text)
        return (text + self.n_cues + N_TURN_CONTEXT) * self.wide

    @property
    def n_cues(self) -> int:
        """Length of the cue vector: the text cues, then the inputs that join it where the
        model reads them (``contract.cue_inputs``: the audio cues, each human's mouth
        motion)."""
        return N_CUES + n_cue_inputs(self)

    def __post_init__(self) -> None:
        def bad(what: str, hint: str) -> ConfigError:
            return ConfigError(what, "model configuration", hint)

        if self.d_model % self.n_head:
            raise bad(
                f"d_model={self.d_model} is not a multiple of n_head={self.n_head}",
                "choose n_head dividing d_model",
            )
        if not (self.use_text or self.use_video):
            raise bad(
                "use_text and use_video are both off: the model would see nothing but timing",
                "keep at least one",
            )
        for name in ("audio_cues", "mouth_cues", "use_text", "use_video", "wide", "wide_text"):
            if not isinstance(getattr(self, name), bool):
                raise bad(f"{name}={getattr(self, name)!r}", "use true or false")
        if self.video not in ("cnn", "features", "none"):
            raise bad(f"video='{self.video}'", "use 'cnn', 'features' or 'none'")
        if self.people not in ("crops", "faces"):
            raise bad(f"people='{self.people}'", "use 'crops' or 'faces'")
        if (
            self.n_responses < 2
            or self.n_responses & (self.n_responses - 1)
            or self.n_responses > 2**MAX_HUMANS
        ):
            raise bad(
                f"n_responses={self.n_responses}",
                f"use 2**humans classes ('none' and every set of 1..{MAX_HUMANS} humans)",
            )
        if not 0.0 <= self.dropout < 1.0:
            raise bad(f"dropout={self.dropout}", "use 0 <= dropout < 1")
        if not 1 <= self.n_positions <= MAX_POSITIONS:
            raise bad(f"n_positions={self.n_positions}", f"use 1..{MAX_POSITIONS} utterances")
        if self.video == "cnn":
            h, w = cnn_grid(self.frames.height, self.frames.width)
            self.video_tokens = 2 * h * w
        elif self.video == "none":
            self.video_tokens = 0
