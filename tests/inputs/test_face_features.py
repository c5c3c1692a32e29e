"""People through the faces pass: landmarks found on real faces and stored with each face,
the head pose they give checked against frames labelled by eye, the simulator's faces
topics, and the one function from a faces topic to the model's slot features."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import REAL

from mhri_replay.core.errors import LogError
from mhri_replay.inputs.face_features import FACE_FEATURES, N_FACE_FEATURES, face_features
from mhri_replay.inputs.session import CAMERAS, FrameConfig, SessionInputs
from mhri_replay.logs.face_format import FaceBox, decode_faces, encode_faces, head_pose
from mhri_replay.logs.reader import SessionLog

GIF = REAL / "faces" / "two_people_head_pose.gif"  # a woman left, a man right, 56 frames

# Frames of the clip labelled by eye, by where each face is turned as seen in the image
# (the heads mostly tilt; these frames are the clearest turns): the woman (left) turns
# towards the image's left in frames 14 and 40 and faces the camera in frame 5 (she
# never turns towards the image's right); the man (right) turns towards the image's
# left in frames 2 and 4, is between in frame 10 and turns towards the image's right in
# frames 19 and 23.
WOMAN = {"left": (14, 40), "frontal": (5,)}
MAN = {"left": (2, 4), "frontal": (10,), "right": (19, 23)}


@pytest.fixture(scope="module")
def clip_faces():
    """Each frame's detections on the real clip: (boxes (N, 4), scores (N,), landmarks
    (N, 10)), left to right."""
    import cv2

    from mhri_replay.recorders.face_detector import FaceDetector

    cap = cv2.VideoCapture(str(GIF))
    det, out = FaceDetector(), []
    while (ok := cap.read())[0]:
        boxes, scores, points = det.detect(ok[1])
        order = np.argsort(boxes[:, 0])
        out.append((boxes[order], scores[order], points[order]))
    cap.release()
    return out


def test_the_detector_gives_five_landmarks_inside_each_face(clip_faces):
    assert len(clip_faces) == 56
    for boxes, _, points in clip_faces:
        assert boxes.shape == (2, 4) and points.shape == (2, 10)
        for (x, y, w, h), p in zip(boxes, points, strict=True):
            xs, ys = p[0::2], p[1::2]
            assert ((x <= xs) & (xs <= x + w) & (y <= ys) & (ys <= y + h)).all()
            assert xs[0] < xs[1] and xs[3] < xs[4]  # image-left eye and mouth corner first
            assert ys[:2].max() < ys[2] < ys[3:].min()  # eyes above the nose above the mouth


def test_the_yaw_proxy_orders_the_frames_labelled_by_eye(clip_faces):
    def yaw(person: int, frame: int) -> float:
        return head_pose(tuple(clip_faces[frame][2][person]))[0]

    for person, labels in ((0, WOMAN), (1, MAN)):
        ranked = [labels[k] for k in ("left", "frontal", "right") if k in labels]
        for lower, upper in zip(ranked, ranked[1:], strict=False):
            assert max(yaw(person, f) for f in lower) < min(yaw(person, f) for f in upper), (
                person,
                lower,
                upper,
            )


def test_landmarks_and_pose_round_trip_through_the_faces_message():
    lm = (10.0, 20.0, 30.0, 20.0, 22.0, 30.0, 12.0, 40.0, 28.0, 40.0)
    boxes = [FaceBox(1, "A", 0, 0, 40, 50, 0.9, lm), FaceBox(2, None, 50, 0, 40, 50, 0.8)]
    back = decode_faces(encode_faces(5, boxes), "here")
    assert back[0].landmarks == pytest.approx(lm) and back[1].landmarks is None
    yaw, pitch, _ = back[0].pose
    assert yaw > 0 and pitch == pytest.approx(0.0)  # the nose right of centre, halfway down
    assert back[1].pose is None
    from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations

    msg = ImageAnnotations()
    msg.ParseFromString(encode_faces(5, boxes))
    del msg.points[1].points[-1]  # the first face's landmarks: four, not five
    with pytest.raises(LogError, match="landmarks"):
        decode_faces(msg.SerializeToString(), "here")


def test_face_features_say_seen_where_and_how_turned():
    lm = (10.0, 20.0, 30.0, 20.0, 26.0, 30.0, 12.0, 40.0, 28.0, 40.0)
    times = [0, 100, 200, 300]
    faces = {"scene": {t: [FaceBox(1, "A", 0, 0, 40, 50, 0.9, lm)] for t in times[:3]}}
    f = face_features(faces, {"scene": times}, CAMERAS, ["A", "B"], {"scene": (100, 100)})
    assert f.shape == (4, 2 * N_FACE_FEATURES)
    a = dict(zip(FACE_FEATURES, f[0, :N_FACE_FEATURES], strict=True))
    assert a["tracked"] == 1 and a["seen"] == pytest.approx(0.75) and a["seen_end"] == 0.75
    assert a["x"] == pytest.approx(-0.6) and a["yaw"] > 0 and a["turning"] == 0
    b = f[1, :N_FACE_FEATURES]
    assert b[0] == 1 and not b[1:].any()  # tracked camera, B never seen
    assert not f[2:].any() and not f[:, N_FACE_FEATURES:].any()  # no such human, no eye faces


@pytest.mark.slow
def test_the_simulator_writes_faces_topics_with_landmarks_that_follow_the_heads(tmp_path):
    from mhri_replay.cli import main

    out = tmp_path / "c"
    assert main(["record", "synth", "--sessions", "1", "--seed", "3", "--out", str(out)]) == 0
    log = SessionLog(out / "session_000.mcap")
    assert set(log.face_cameras) == set(CAMERAS)
    humans = {p.id for p in log.info.humans}
    n, with_landmarks, assigned = 0, 0, 0
    for _, _, boxes in log.faces():
        n += 1
        with_landmarks += all(b.landmarks is not None for b in boxes)
        assigned += sum(b.participant in humans for b in boxes)
    assert with_landmarks == n and assigned > n * 0.7
    inputs = SessionInputs(log.info, FrameConfig(pixels=False))
    rows = np.stack([inputs(w).faces for w in log.windows(CAMERAS)])  # (T, P, F)
    seen = rows[:, : len(humans), [1, 1 + N_FACE_FEATURES]]
    assert rows[:, : len(humans), 0].all() and seen.mean() > 0.6
