"""The rough edges of a real clip (the real face clip, 4.5 s, as both cameras, with the
real 30-s two-speaker recording as its microphone): ``info`` warns that the cameras end
long before the session, the replay shows no frame past the last, and the layout keeps
every label and line inside its panel. Read back with Rerun's reader."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import REPO
from readback import parent, read_blueprint, read_rrd, views

from mhri_replay.cli import main
from mhri_replay.logs.reader import SessionLog
from mhri_replay.viz.log_rerun import LABEL_CHAR_PX, RECENT_LINES

REAL = REPO / "tests" / "data" / "real"
EXAMPLES = REPO / "docs" / "examples"

pytestmark = pytest.mark.slow  # the import finds the faces of 56 frames


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    root = tmp_path_factory.mktemp("clip")
    log, rrd = root / "clip.mcap", root / "clip.rrd"
    gif = REAL / "faces" / "two_people_head_pose.gif"
    assert (
        main(
            [
                "record",
                "import",
                "-p",
                str(EXAMPLES / "clip_people.csv"),
                "--scene",
                str(gif),
                "--eye",
                str(gif),
                "-t",
                str(EXAMPLES / "clip.vtt"),
                "-a",
                str(EXAMPLES / "clip_table.csv"),
                "--audio",
                str(REAL / "pyannote_sample.wav"),
                "-o",
                str(log),
            ]
        )
        == 0
    )
    assert main([str(log), "--save", str(rrd)]) == 0
    return SessionLog(log), read_rrd(rrd), read_blueprint(rrd)


def test_info_warns_when_the_cameras_end_long_before_the_session(clip, capsys):
    log, _, _ = clip
    capsys.readouterr()
    assert main(["info", str(log.path)]) == 0
    out = capsys.readouterr().out
    last = max(f.t_ns for f in log.frames(["scene"]))
    assert log.duration_s - log.rel_s(last) > 20  # 4.5 s of frames in a 30-s session
    ends = [x for x in out.splitlines() if " ends at " in x]
    assert len(ends) == 2 and all(f"ends at {log.rel_s(last):.2f} s" in x for x in ends), out
    assert main(["info", str(REPO / "mhri_replay" / "sample_logs" / "task_01.mcap")]) == 0
    assert " ends at " not in capsys.readouterr().out  # its cameras run to its end


def test_no_frame_past_the_last(clip):
    """Each camera, and its faces, cleared one frame period after its last frame."""
    log, rows, _ = clip
    for camera in ("scene", "robot_eye"):
        last = max(f.t_ns for f in log.frames([camera])) - log.start_ns
        fps = next(c.fps for c in log.info.cameras if c.name == camera)
        for path, recursive in ((f"/cameras/{camera}", False), (f"/cameras/{camera}/faces", True)):
            df = rows[path].dropna(subset=["Clear:is_recursive"])
            df = df[df["session_time"].notna()]
            assert len(df) == 1, path
            assert df["session_time"].iloc[0].value == pytest.approx(last + 1e9 / fps, abs=2)
            assert bool(df["Clear:is_recursive"].iloc[0][0]) is recursive


def test_the_layout_gives_the_map_room_and_the_voice_activity_no_legend(clip):
    """With a microphone: the t-SNE map shares its column with the transcript's tabs alone
    (the microphone a tab of them); the voice activity sits under the cameras over the
    whole session, without a legend over its trace."""
    log, _, blueprint = clip
    v = views(blueprint)
    tabs = parent(blueprint, v["t-SNE: scene"]["path"])
    column = parent(blueprint, next(p for p, c in blueprint.items() if c is tabs).lstrip("/"))
    assert len(column["ContainerBlueprint:contents"]) == 2
    transcript = parent(blueprint, v["Transcript"]["path"])
    assert v["Microphone"]["path"][1:] in transcript["ContainerBlueprint:contents"]
    speech = v["Voice activity"]
    assert blueprint[f"{speech['path']}/PlotLegend"]["PlotLegend:visible"] == [False]
    rng = blueprint[f"{speech['path']}/TimeAxis"]["TimeAxis:view_range"][0]
    assert rng["start"] == 0 and abs(rng["end"] - log.duration_s * 1e9) < 1e3
    cameras = parent(blueprint, speech["path"])
    assert v["Scene camera"]["path"][1:] in cameras["ContainerBlueprint:contents"]


def test_the_maps_label_is_above_its_points(clip):
    _, rows, _ = clip
    for name in ("scene", "response"):
        ys = np.concatenate(
            [
                np.array(
                    [
                        p[1]
                        for p in rows[f"/tsne/{name}/{part}"]["Points2D:positions"].dropna().iloc[0]
                    ]
                )
                for part in ("reference", "session")
            ]
        )
        labels = rows[f"/tsne/{name}/current/label"].dropna(subset=["Points2D:positions"])
        assert len(labels) and all(p[0][1] < ys.min() for p in labels["Points2D:positions"])


def test_face_labels_stay_inside_the_image(clip):
    """Each face label: short lines, centred on a point that keeps it inside the image
    (a label is drawn centred on its point, ``LABEL_CHAR_PX`` image pixels a character)."""
    log, rows, _ = clip
    width = next(c.width for c in log.info.cameras if c.name == "scene")
    df = rows["/cameras/scene/faces/labels"].dropna(subset=["Points2D:labels"])
    checked = 0
    for positions, labels in zip(df["Points2D:positions"], df["Points2D:labels"], strict=True):
        for (x, _), label in zip(positions, labels, strict=True):
            lines = str(label).split("\n")
            assert max(map(len, lines)) <= 12, label
            half = LABEL_CHAR_PX * max(map(len, lines)) / 2
            assert half <= x <= width - half, (x, label)
            checked += 1
    assert checked >= 56


def test_transcript_lines_wrap_in_a_document(clip):
    """The transcript's tab shows its last lines as a text document (wrapped to the panel),
    the current one in bold; the full text log is the next tab."""
    log, rows, blueprint = clip
    v = views(blueprint)
    assert v["Transcript"]["ViewBlueprint:class_identifier"] == ["TextDocument"]
    assert v["Full transcript"]["ViewBlueprint:class_identifier"] == ["TextLog"]
    docs = rows["/transcript_recent"].dropna(subset=["TextDocument:text"]).sort_values("utterance")
    utts, _ = log.labels()
    assert len(docs) == len(utts)
    for k, (doc, u) in enumerate(zip(docs["TextDocument:text"], utts, strict=True)):
        parts = str(doc[0]).split("\n\n")
        assert len(parts) == min(k + 1, RECENT_LINES)
        assert parts[-1].startswith(f"**\\[{u.id}\\]") and parts[-1].endswith("**")
