"""The faces as columns: what the viewer shows of each frame's faces, read back from the
.rrd with Rerun's own reader, is what the log holds (boxes, colours, labels, landmarks,
head-pose arrows), frame by frame, and it arrives in a few chunks, not one a frame."""

from __future__ import annotations

import bisect
from collections import defaultdict
from pathlib import Path

import pytest
from conftest import SAMPLE_LOGS

from mhri_replay.cli import main
from mhri_replay.logs.face_format import FaceBox, head_pose
from mhri_replay.logs.reader import SessionLog
from mhri_replay.viz import log_rerun

PARTS = ("", "/labels", "/landmarks", "/head_pose")


def _rgba(c: tuple[int, int, int]) -> int:
    return (c[0] << 24) | (c[1] << 16) | (c[2] << 8) | 0xFF


def shown(rrd: Path, camera: str) -> tuple[dict[int, dict[str, list]], dict[str, int]]:
    """Session time (ns) -> what the viewer draws of ``camera``'s faces at that time (the
    latest row of each entity at or before it; a Clear there draws nothing), and the
    number of chunks each entity came in."""
    from rerun.chunk import RrdReader

    reader = RrdReader(rrd)
    rows: dict[str, list[tuple[int, dict]]] = defaultdict(list)
    chunks: dict[str, int] = defaultdict(int)
    root = f"/cameras/{camera}/faces"
    for chunk in reader.stream(store=reader.recordings()[0]):
        if not chunk.entity_path.startswith(root):
            continue
        chunks[chunk.entity_path] += 1
        for r in chunk.to_record_batch().to_pylist():
            rows[chunk.entity_path].append(
                (
                    r["session_time"].value
                    if hasattr(r["session_time"], "value")
                    else int(r["session_time"].total_seconds() * 1e9 + 0.5),
                    r,
                )
            )

    def cleared(r: dict) -> bool:
        return r.get("Clear:is_recursive") is not None

    # each entity's events in time order (a recursive Clear of the root clears them all;
    # of two events at one time the data wins, as only one of them is logged a frame)
    timeline = {}
    for p in PARTS:
        events = rows[root + p] + ([(rt, r) for rt, r in rows[root] if cleared(r)] if p else [])
        events.sort(key=lambda x: (x[0], not cleared(x[1])))
        timeline[p] = ([rt for rt, _ in events], [r for _, r in events])

    def at(p: str, t: int) -> dict | None:
        times, events = timeline[p]
        k = bisect.bisect_right(times, t) - 1
        return None if k < 0 or cleared(events[k]) else events[k]

    def col(r: dict | None, name: str) -> list:
        if r is None or r.get(name) is None:
            return []
        return [tuple(v) if isinstance(v, list) else v for v in r[name]]

    def each(values: list, n: int) -> list:  # a one-value row applies to every instance
        return values * n if len(values) == 1 and n != 1 else values

    out = {}
    for t in sorted({rt for rt, _ in rows[root]}):
        box, lab, mark, pose = (at(p, t) for p in PARTS)
        centers, labels_at = col(box, "Boxes2D:centers"), col(lab, "Points2D:positions")
        points, origins = col(mark, "Points2D:positions"), col(pose, "Arrows2D:origins")
        out[t] = {
            "boxes": list(
                zip(
                    centers,
                    col(box, "Boxes2D:half_sizes"),
                    each(col(box, "Boxes2D:colors"), len(centers)),
                    strict=True,
                )
            ),
            "box_radii": each(col(box, "Boxes2D:radii"), len(centers)),
            "labels": list(
                zip(
                    labels_at,
                    col(lab, "Points2D:labels"),
                    each(col(lab, "Points2D:colors"), len(labels_at)),
                    strict=True,
                )
            ),
            "show_labels": each(col(lab, "Points2D:show_labels"), len(labels_at)),
            "points": list(
                zip(
                    points,
                    each(col(mark, "Points2D:colors"), len(points)),
                    each(col(mark, "Points2D:radii"), len(points)),
                    strict=True,
                )
            ),
            "arrows": list(
                zip(
                    origins,
                    col(pose, "Arrows2D:vectors"),
                    each(col(pose, "Arrows2D:colors"), len(origins)),
                    each(col(pose, "Arrows2D:radii"), len(origins)),
                    strict=True,
                )
            ),
        }
    return out, dict(chunks)


def expected(
    boxes: list[FaceBox], colors: dict[str, tuple[int, int, int]], width: float | None = None
) -> dict[str, list]:
    """What the viewer must show of one frame's faces, from the log's boxes."""
    marked = [b for b in boxes if b.landmarks is not None]
    yellow = _rgba(log_rerun.LANDMARK_COLOR)
    return {
        "boxes": [
            (
                (b.x + b.w / 2, b.y + b.h / 2),
                (b.w / 2, b.h / 2),
                _rgba(colors.get(b.participant or "", log_rerun.NONE_COLOR)),
            )
            for b in boxes
        ],
        "box_radii": [-2.0] * len(boxes),  # ui points: negative radii
        "labels": [
            (
                log_rerun.face_label_anchor(b, log_rerun.face_label(b), width),
                log_rerun.face_label(b),
                _rgba(log_rerun.LABEL_COLOR),
            )
            for b in boxes
        ],
        "show_labels": [True] * len(boxes),
        "points": [
            ((b.landmarks[k], b.landmarks[k + 1]), yellow, -3.0)
            for b in marked
            for k in range(0, 10, 2)
        ],
        "arrows": [
            (
                (b.landmarks[4], b.landmarks[5]),
                (
                    log_rerun.POSE_ARROW * head_pose(b.landmarks)[0] * b.w,
                    log_rerun.POSE_ARROW * head_pose(b.landmarks)[1] * b.w / 2,
                ),
                yellow,
                -2.0,
            )
            for b in marked
        ],
    }


def same(got: dict[str, list], want: dict[str, list]) -> bool:
    def flat(v):
        if isinstance(v, (tuple, list)):
            return [x for item in v for x in flat(item)]
        return [v]

    for key, w in want.items():
        g = got[key]
        if len(g) != len(w):
            return False
        fg, fw = flat(g), flat(w)
        if len(fg) != len(fw):
            return False
        for a, b in zip(fg, fw, strict=True):
            if isinstance(b, (str, bool)):
                if a != b:
                    return False
            elif abs(float(a) - float(b)) > 1e-3:
                return False
    return True


@pytest.fixture(scope="module")
def sample_rrd(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("faces-columns") / "task_01.rrd"
    assert main([str(SAMPLE_LOGS / "task_01.mcap"), "--save", str(out)]) == 0
    return out


@pytest.mark.parametrize("camera", ["scene", "robot_eye"])
def test_every_frame_of_the_sample_shows_the_faces_the_log_holds(sample_rrd, camera):
    log = SessionLog(SAMPLE_LOGS / "task_01.mcap")
    colors = log_rerun.class_colors(log.info.participant_ids)
    truth = {t - log.start_ns: boxes for cam, t, boxes in log.faces([camera]) if cam == camera}
    got, chunks = shown(sample_rrd, camera)
    assert sorted(got) == sorted(truth)  # a row a frame, at the frame's time
    width = next(c.width for c in log.info.cameras if c.name == camera)
    bad = [t for t, boxes in truth.items() if not same(got[t], expected(boxes, colors, width))]
    assert not bad, f"{len(bad)} frames differ, first at {bad[0]} ns: {got[bad[0]]}"
    # the log has frames without faces and frames with an unassigned face: both shown
    assert any(not b for b in truth.values()) or camera == "robot_eye"
    # one send_columns call an entity: a chunk or a few, not thousands
    assert set(chunks) == {f"/cameras/{camera}/faces{p}" for p in PARTS}
    assert max(chunks.values()) <= 4, chunks


def test_frames_without_faces_or_landmarks_show_none_and_unassigned_faces_are_grey(tmp_path):
    import rerun as rr

    marks = (10.0, 10.0, 20.0, 10.0, 15.0, 15.0, 11.0, 20.0, 19.0, 20.0)
    a = FaceBox(1, "A", 5.0, 5.0, 20.0, 24.0, 0.9, marks)
    lone = FaceBox(2, None, 40.0, 6.0, 10.0, 12.0, 0.5)  # unassigned, no landmarks
    frames = [[a, lone], [], [lone], [a], []]
    rec = rr.RecordingStream("mhri-replay", recording_id="faces-columns")
    stream = rec.binary_stream()
    colors = log_rerun.class_colors(["A", "B"])
    log_rerun.log_faces(
        rec,
        log_rerun.Clock(0),
        "scene",
        [(k * 100_000_000, k // 2, boxes) for k, boxes in enumerate(frames)],
        colors,
    )
    out = tmp_path / "f.rrd"
    out.write_bytes(stream.read(flush=True) or b"")
    got, _ = shown(out, "scene")
    assert sorted(got) == [k * 100_000_000 for k in range(len(frames))]
    for k, boxes in enumerate(frames):
        assert same(got[k * 100_000_000], expected(boxes, colors)), (k, got[k * 100_000_000])
    assert got[200_000_000]["boxes"][0][2] == _rgba(log_rerun.NONE_COLOR)
    assert got[100_000_000] == {key: [] for key in got[100_000_000]}
