"""Names shared across the project: topics, schemas, metadata keys, entity paths.

Everything that a log, a checkpoint or a Rerun recording spells out lives here, so
that writers, readers and the viewer cannot drift apart; the label vocabulary (slots,
response classes, gaze categories, failure kinds) is in ``vocabulary``.
"""

from __future__ import annotations

LOG_FORMAT_VERSION = "1"
MCAP_PROFILE = "mhri"

# --- topics -------------------------------------------------------------------
TOPIC_SCENE_CAMERA = "/camera/scene/compressed"
TOPIC_EYE_CAMERA = "/camera/robot_eye/compressed"
TOPIC_AUDIO = "/audio/mic"
TOPIC_TRANSCRIPT = "/transcript"
TOPIC_ANNOTATIONS = "/annotations"
TOPIC_CAPTURE_STATS = "/capture/stats"
# Face tracks, one foxglove.ImageAnnotations per frame beside each camera's images.
TOPIC_SCENE_FACES = "/camera/scene/faces"
TOPIC_EYE_FACES = "/camera/robot_eye/faces"

CAMERA_SCENE = "scene"
CAMERA_EYE = "robot_eye"
CAMERA_TOPICS = {CAMERA_SCENE: TOPIC_SCENE_CAMERA, CAMERA_EYE: TOPIC_EYE_CAMERA}
FACE_TOPICS = {CAMERA_SCENE: TOPIC_SCENE_FACES, CAMERA_EYE: TOPIC_EYE_FACES}
REQUIRED_TOPICS = (TOPIC_SCENE_CAMERA, TOPIC_EYE_CAMERA, TOPIC_TRANSCRIPT)

# --- schemas --------------------------------------------------------------------
SCHEMA_COMPRESSED_IMAGE = "foxglove.CompressedImage"
SCHEMA_RAW_AUDIO = "foxglove.RawAudio"
SCHEMA_IMAGE_ANNOTATIONS = "foxglove.ImageAnnotations"
SCHEMA_UTTERANCE = "mhri.Utterance"
SCHEMA_ANNOTATION = "mhri.Annotation"
SCHEMA_CAPTURE_STATS = "mhri.CaptureStats"

# --- metadata records -------------------------------------------------------------
METADATA_SESSION = "mhri.session"

# --- participants and labels ------------------------------------------------------
ROLE_HUMAN = "human"
ROLE_ROBOT = "robot"
ROBOT_ID = "robot"

SCENARIO_TASK = "task"
SCENARIO_CASUAL = "casual"
SCENARIOS = (SCENARIO_TASK, SCENARIO_CASUAL)

SOURCE_ASR = "asr"
SOURCE_MANUAL = "manual"
SOURCE_SIMULATED = "simulated"
TRANSCRIPT_SOURCES = (SOURCE_ASR, SOURCE_MANUAL, SOURCE_SIMULATED)

# --- Rerun recordings of a replay (entity paths follow the scene) -------------------------
RERUN_APP_ID = "mhri-replay"
TIMELINE_SESSION = "session_time"  # duration since the session's first message
TIMELINE_UTTERANCE = "utterance"  # sequence: the utterance's index in its session
TIMELINE_FAILURE = "failure"  # sequence: a failure's rank (failures --save), 1 = worst
ENTITY_CAMERAS = {CAMERA_SCENE: "cameras/scene", CAMERA_EYE: "cameras/robot_eye"}
ENTITY_ARROWS_TRUE = "cameras/scene/addressing/true"  # speaker -> listeners, annotated
ENTITY_ARROWS_PRED = "cameras/scene/addressing/predicted"
ENTITY_HEADS = "cameras/scene/participants"
ENTITY_FACES = "faces"  # cameras/<camera>/faces: one box per tracked face, labelled
ENTITY_AUDIO = "audio"  # the session's microphone, playable in the viewer
ENTITY_SPEECH = "speech"  # voice activity on the microphone: 1 in speech, 0 out of it
ENTITY_TRANSCRIPT = "transcript"
ENTITY_TRANSCRIPT_RECENT = "transcript_recent"  # text document: the last lines, wrapped
ENTITY_FAILURES = "failures"  # failures/<utterance id>: one warning each
ENTITY_CURRENT = "utterance"  # text document: truth against prediction of the current one
ENTITY_SCORES = "scores"  # scores/{speaker,listeners,response}/<class>: probabilities
ENTITY_TRUTH = "truth"  # truth/{speaker,listeners,response}/<class>: 1 when true, else 0
ENTITY_TSNE = "tsne"  # tsne/{scene,response}/{reference,session,failures,current}
TSNE_MAPS = ("scene", "response")
ENTITY_MODELS = "models"  # diff: models/<name>/... one subtree per model
ENTITY_DISAGREEMENTS = "disagreements"  # diff: disagreements/<utterance id>
ENTITY_LANES = "decisions"  # diff: decisions/<k>_<row>: a lane of response decisions each
ENTITY_LEGEND = "classes"  # diff: the class colours, once, as a text document
ENTITY_RANKING = "ranking"  # failures --save: the ranked list, the current one marked
ENTITY_WINDOW = "window"  # failures --save: the response probabilities around the failure

# (schema name, message encoding) each known topic must have.
TOPIC_SCHEMAS = {
    TOPIC_SCENE_CAMERA: (SCHEMA_COMPRESSED_IMAGE, "protobuf"),
    TOPIC_EYE_CAMERA: (SCHEMA_COMPRESSED_IMAGE, "protobuf"),
    TOPIC_AUDIO: (SCHEMA_RAW_AUDIO, "protobuf"),
    TOPIC_SCENE_FACES: (SCHEMA_IMAGE_ANNOTATIONS, "protobuf"),
    TOPIC_EYE_FACES: (SCHEMA_IMAGE_ANNOTATIONS, "protobuf"),
    TOPIC_TRANSCRIPT: (SCHEMA_UTTERANCE, "json"),
    TOPIC_ANNOTATIONS: (SCHEMA_ANNOTATION, "json"),
    TOPIC_CAPTURE_STATS: (SCHEMA_CAPTURE_STATS, "json"),
}
