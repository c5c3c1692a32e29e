"""Replay: the saved .rrd, read back with Rerun's own reader, holds what the model said."""

from __future__ import annotations

import subprocess
from collections import defaultdict
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import REPO, recordings_panel, write_log
from readback import read_rrd, temporal
from tiny_models import tiny_corpus, train_tiny

from mhri_replay.apps.replay import replay
from mhri_replay.cli import main
from mhri_replay.core.constants import ENTITY_FAILURES, TSNE_MAPS
from mhri_replay.core.vocabulary import response_name
from mhri_replay.engine.evaluate import evaluate_logs
from mhri_replay.logs.reader import SessionLog
from mhri_replay.model.checkpoint import default_weights_path, load_checkpoint
from mhri_replay.model.predict import predict_log
from mhri_replay.model.tsne import place
from mhri_replay.viz.log_rerun import entity_part
from mhri_replay.viz.viewer import rerun_cli


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A session replayed with the shipped model (no training: these tests are quick),
    read back."""
    root = tmp_path_factory.mktemp("replay")
    model = default_weights_path()  # the shipped model, as a replay loads it
    made = write_log(root / "session.mcap", seconds=12, seed=7, utterance_s=1.0)
    rrd = replay([made.path], model, root / "session.rrd").path
    return {"root": root, "model": model, "made": made, "rrd": rrd, "rows": read_rrd(rrd)}


def test_rrd_verifies(world):
    proc = subprocess.run(
        [rerun_cli(), "rrd", "verify", str(world["rrd"])], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr


def _bgr(jpeg: bytes) -> np.ndarray:
    import cv2

    return cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR).astype(np.float32)


def test_both_cameras_are_h264_streams_a_sample_a_frame(world, tmp_path):
    """--cameras video: each camera one H.264 stream, a sample at each frame's time
    (seeking to a frame's time shows that frame), key frames every KEYFRAME_S; decoded by
    FFmpeg (PyAV), sample k is frame k of the log."""
    import av
    import rerun as rr

    from mhri_replay.viz.video import KEYFRAME_S

    out = tmp_path / "video.rrd"
    assert (
        main(
            [
                str(world["made"].path),
                "--model",
                str(world["model"]),
                "--save",
                str(out),
                "--cameras",
                "video",
            ]
        )
        == 0
    )
    rows, made = read_rrd(out), world["made"]
    start, fps = SessionLog(made.path).start_ns, made.info.cameras[0].fps
    for camera in ("scene", "robot_eye"):
        codec = rows[f"/cameras/{camera}"]["VideoStream:codec"].dropna()
        assert [int(c[0]) for c in codec] == [rr.VideoCodec.H264.value]
        df = temporal(rows, f"/cameras/{camera}", "VideoStream:sample").sort_values("session_time")
        sent = [(t, j) for c, t, j in made.frames if c == camera]
        assert len(df) == len(sent) > 0
        assert [round(t.value) for t in df["session_time"]] == [t - start for t, _ in sent]
        keys = [bool(k[0]) for k in df["VideoStream:is_keyframe"]]
        assert keys[0] and sum(keys) == -(-len(sent) // round(KEYFRAME_S * fps))
        decoder = av.CodecContext.create("h264", "r")
        decoded = [
            f.to_ndarray(format="bgr24").astype(np.float32)
            for s in df["VideoStream:sample"]
            for f in decoder.decode(av.Packet(bytes(np.asarray(s[0], np.uint8))))
        ]
        decoded += [f.to_ndarray(format="bgr24").astype(np.float32) for f in decoder.decode(None)]
        assert len(decoded) == len(sent)
        logged = [_bgr(j) for _, j in sent]
        for k, img in enumerate(decoded):
            err = {
                i: float(np.abs(img - logged[i]).mean())
                for i in (k - 1, k, k + 1)
                if 0 <= i < len(logged)
            }
            assert min(err, key=err.get) == k and err[k] < 6, (camera, k, err)


def test_jpeg_passes_the_bytes_through(world, tmp_path):
    """--cameras jpeg: the log's JPEG bytes, a frame each; the default (auto) is JPEG below
    320 x 240, video from there up to the largest size a stream is encoded at."""
    from mhri_replay.viz.video import camera_format

    assert [
        camera_format("auto", w, h)
        for w, h in ((64, 48), (160, 120), (320, 240), (640, 480), (0, 0), (10_000, 10_000))
    ] == ["jpeg", "jpeg", "video", "video", "jpeg", "jpeg"]
    assert camera_format("jpeg", 640, 480) == "jpeg" and camera_format("video", 64, 48) == "video"
    out = tmp_path / "jpeg.rrd"
    assert (
        main(
            [
                str(world["made"].path),
                "--model",
                str(world["model"]),
                "--save",
                str(out),
                "--cameras",
                "jpeg",
            ]
        )
        == 0
    )
    rows, made = read_rrd(out), world["made"]
    for camera in ("scene", "robot_eye"):
        df = temporal(rows, f"/cameras/{camera}", "EncodedImage:blob")
        sent = [(t, j) for c, t, j in made.frames if c == camera]
        assert len(df) == len(sent) > 0
        blobs = sorted(bytes(np.asarray(b[0], dtype=np.uint8)) for b in df["EncodedImage:blob"])
        assert blobs == sorted(j for _, j in sent)
        assert set(df["EncodedImage:media_type"].map(lambda m: m[0])) == {"image/jpeg"}


def test_one_transcript_entry_per_utterance(world):
    """Each speaker's name beside its id ("A (Person A)")."""
    df = temporal(world["rows"], "/transcript", "TextLog:text")
    utts = world["made"].utterances
    names = {p.id: p.name for p in world["made"].info.participants}
    assert [t[0] for t in df["TextLog:text"]] == [
        f"[{u.id}] {u.speaker} ({names[u.speaker]}): {u.text}" for u in utts
    ]
    assert list(df["utterance"]) == list(range(len(utts)))


def test_logged_predictions_are_what_the_model_returns(world):
    model = load_checkpoint(world["model"])
    preds = list(predict_log(model, SessionLog(world["made"].path)))
    rows = world["rows"]
    classes = list(preds[0].response_probs)
    logged = np.stack(
        [
            np.concatenate(
                temporal(rows, f"/scores/response/{entity_part(c)}", "Scalars:scalars")[
                    "Scalars:scalars"
                ].to_numpy()
            )
            for c in classes
        ],
        axis=1,
    )  # (T, R)
    expected = np.array([[p.response_probs[c] for c in classes] for p in preds])  # (T, R)
    np.testing.assert_allclose(logged, expected, rtol=1e-6)
    assert [classes[k] for k in logged.argmax(1)] == [response_name(p.respond_to) for p in preds]
    cards = temporal(rows, "/utterance", "TextDocument:text")["TextDocument:text"]
    assert [c[0].split("| speaker |")[1].split("|")[1].strip(" ✓✗") for c in cards] == [
        p.speaker for p in preds
    ]


def test_as_many_failure_entries_as_eval_counts(world):
    rows = world["rows"]
    entries = [df for path, df in rows.items() if path.startswith(f"/{ENTITY_FAILURES}/")]
    levels = [lvl[0] for df in entries for lvl in df["TextLog:level"].dropna()]
    model = load_checkpoint(world["model"])
    df, _ = evaluate_logs(model, [str(world["made"].path)])
    wrong = df[(df.method == model.name) & df.scored & (df.correct == False)]  # noqa: E712
    assert levels == ["WARN"] * len(wrong)
    texts = sorted(t[0] for df in entries for t in df["TextLog:text"].dropna())
    assert texts == sorted(
        f"[{u}] {f}" for u, f in zip(wrong.utterance_id, wrong.failure, strict=True)
    )


def test_tsne_points_for_every_utterance(world):
    rows, made = world["rows"], world["made"]
    model = load_checkpoint(world["model"])
    preds = list(predict_log(model, SessionLog(made.path)))
    for name in TSNE_MAPS:
        pos = rows[f"/tsne/{name}/session"]["Points2D:positions"].dropna().iloc[0]
        assert len(pos) == len(made.utterances)
        ref = model.reference
        feats = np.stack([getattr(p, f"{name}_feature") for p in preds])
        again = place(
            np.asarray(ref[f"{name}_features"]), np.asarray(ref[f"{name}_embedding"]), feats
        )
        np.testing.assert_allclose(np.stack(pos), again, rtol=1e-5)
        ref_pos = rows[f"/tsne/{name}/reference"]["Points2D:positions"].dropna().iloc[0]
        assert len(ref_pos) == len(ref[f"{name}_embedding"])
        current = temporal(rows, f"/tsne/{name}/current", "Points2D:positions")
        assert len(current) == len(made.utterances)


def test_failures_only_logs_failures_and_their_context(world):
    out = world["root"] / "failures.rrd"
    assert (
        main(
            [
                str(world["made"].path),
                "--model",
                str(world["model"]),
                "--save",
                str(out),
                "--failures-only",
            ]
        )
        == 0
    )
    rows, full = read_rrd(out), world["rows"]
    failures = sorted(p for p in full if p.startswith(f"/{ENTITY_FAILURES}/"))
    assert sorted(p for p in rows if p.startswith(f"/{ENTITY_FAILURES}/")) == failures
    failed = {int(temporal(full, p, "TextLog:text")["utterance"].iloc[0]) for p in failures}
    context = sorted({i for f in failed for i in (f - 1, f) if i >= 0})
    shown = (
        list(temporal(rows, "/transcript", "TextLog:text")["utterance"])
        if "/transcript" in rows
        else []
    )
    assert shown == context


def test_summary_and_export(world, capsys, tmp_path):
    for suffix in (".csv", ".parquet"):
        export = tmp_path / f"results{suffix}"
        assert (
            main(
                [
                    str(world["made"].path),
                    "--model",
                    str(world["model"]),
                    "--save",
                    str(tmp_path / "s.rrd"),
                    "--export",
                    str(export),
                ]
            )
            == 0
        )
        out = capsys.readouterr().out
        assert "Consistency" in out and "failures by kind" in out
        df = pd.read_csv(export) if suffix == ".csv" else pd.read_parquet(export)
        assert list(df.utterance_id) == [u.id for u in world["made"].utterances]
        assert (df.failure.fillna("") != "").sum() == len(
            [p for p in world["rows"] if p.startswith(f"/{ENTITY_FAILURES}/")]
        )


def test_without_annotations_shows_predictions_alone(world, capsys, tmp_path):
    made = write_log(tmp_path / "bare.mcap", seconds=6, seed=3, annotate=False)
    out = tmp_path / "bare.rrd"
    assert main([str(made.path), "--model", str(world["model"]), "--save", str(out)]) == 0
    err = capsys.readouterr().err
    assert "no annotations" in err
    rows = read_rrd(out)
    assert not any(p.startswith(("/failures", "/truth")) for p in rows)
    assert len(temporal(rows, "/transcript", "TextLog:text")) == len(made.utterances)


def test_several_logs_make_one_recording_each(world, tmp_path):
    a = write_log(tmp_path / "a.mcap", seconds=5, seed=11)
    b = write_log(tmp_path / "b.mcap", seconds=5, seed=12)
    out = replay([a.path, b.path], world["model"], tmp_path / "ab.rrd").path
    from rerun.chunk import RrdReader

    stem = Path(world["model"]).stem  # the model's name
    assert [r.recording_id for r in RrdReader(out).recordings()] == [
        f"{a.info.session_id}:{stem}",
        f"{b.info.session_id}:{stem}",
    ]
    for k, made in enumerate((a, b)):
        assert len(temporal(read_rrd(out, k), "/transcript", "TextLog:text")) == len(
            made.utterances
        )
    # Every session is reachable: the recordings list stays open, each named by its
    # file first (the list cuts long names short); one session keeps the panels closed.
    names, states = recordings_panel(out)
    assert [n.split(" ")[0] for n in names] == ["a", "b"] and states == ["expanded"] * 2
    one = replay([a.path], world["model"], tmp_path / "a.rrd").path
    assert recordings_panel(one)[1] == ["collapsed"]


def test_no_option_and_no_display_saves_next_to_the_log(world, capsys, monkeypatch, tmp_path):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    made = write_log(tmp_path / "here.mcap", seconds=4, seed=5)
    assert main([str(made.path), "--model", str(world["model"])]) == 0
    assert (tmp_path / "here.rrd").is_file()
    hint = capsys.readouterr().out.splitlines()[-1]
    assert hint.startswith(f"open it with: rerun {tmp_path / 'here.rrd'}") and "--serve" in hint
    # The README's quick start says the same: `rerun FILE`, or `--serve`.
    readme = (REPO / "README.md").read_text()
    assert "(`rerun mhri_replay/sample_logs/task_01.rrd`, or `--serve`" in readme


def test_truncated_log_replays_what_it_holds(world, capsys, tmp_path):
    made = write_log(tmp_path / "full.mcap", seconds=10, seed=9)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(made.path.read_bytes()[: int(made.path.stat().st_size * 0.6)])
    out = tmp_path / "cut.rrd"
    assert main([str(cut), "--model", str(world["model"]), "--save", str(out)]) == 0
    assert "warning:" in capsys.readouterr().err
    n = len(temporal(read_rrd(out), "/transcript", "TextLog:text"))
    assert 0 < n < len(made.utterances)


def _bad_model(tmp_path: Path) -> list[str]:
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    return ["--model", str(bad)]


@pytest.mark.parametrize(
    "case",
    ["not_mcap", "missing", "bad_model", pytest.param("four_humans", marks=pytest.mark.slow)],
)
def test_bad_input_is_one_line_and_exit_2(world, capsys, tmp_path, case):
    log = write_log(
        tmp_path / "ok.mcap", seconds=4, seed=1, humans=4 if case == "four_humans" else 2
    ).path
    model = world["model"]
    if case == "four_humans":  # more humans than a model trained on two-human sessions
        model = train_tiny(tiny_corpus(tmp_path / "corpus"), tmp_path / "m.pt", seed=0)
    args = [str(log), "--model", str(model), "--save", str(tmp_path / "x.rrd")]
    if case == "not_mcap":
        (tmp_path / "notes.mcap").write_text("hello")
        args[0] = str(tmp_path / "notes.mcap")
    elif case == "missing":
        args[0] = str(tmp_path / "nope.mcap")
    elif case == "bad_model":
        args[1:3] = _bad_model(tmp_path)
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
    assert not (tmp_path / "x.rrd").exists()


def test_unannotated_listeners_show_as_unknown_not_as_a_miss(tmp_path, capsys):
    """The real clip with the first turns of the real convo1, responses from the next
    turn: the listeners are not annotated, so the card says so, with no mark, and no
    listeners truth is plotted; the response is annotated and marked."""
    from conftest import REAL

    people = tmp_path / "people.csv"
    people.write_text("id,role,name,aliases\nA,human,,LP;LC\nB,human,,RP;RC\nrobot,robot,ARI,\n")
    convo = tmp_path / "convo1_start.txt"
    convo.write_text("\n".join((REAL / "mpgt" / "convo1.txt").read_text().splitlines()[:3]))
    gif, log, out = (
        REAL / "faces" / "two_people_head_pose.gif",
        tmp_path / "c.mcap",
        tmp_path / "c.rrd",
    )
    assert (
        main(
            [
                "record",
                "import",
                "-p",
                str(people),
                "--scene",
                str(gif),
                "--eye",
                str(gif),
                "-t",
                str(convo),
                "--turn-seconds",
                "1",
                "--gap-seconds",
                "0.2",
                "--respond-from-next-turn",
                "--no-faces",
                "-o",
                str(log),
            ]
        )
        == 0
    )
    assert main([str(log), "--model", "default", "--save", str(out)]) == 0
    rows = read_rrd(out)
    cards = [c[0] for c in temporal(rows, "/utterance", "TextDocument:text")["TextDocument:text"]]
    assert len(cards) == 3
    for c in cards:
        listeners = next(r for r in c.splitlines() if r.startswith("| listeners |"))
        assert listeners.split("|")[2].strip() == "*not annotated*", c
        assert "✗" not in listeners and "✓" not in listeners and "(blank)" not in c
        response = next(r for r in c.splitlines() if r.startswith("| response |"))
        assert response.rstrip(" |").endswith(("✓", "✗")), c

    def plotted(prefix: str) -> int:  # scalars logged (the series' styles are static)
        return sum(
            int(df["Scalars:scalars"].notna().sum())
            for p, df in rows.items()
            if p.startswith(prefix) and "Scalars:scalars" in df
        )

    assert plotted("/truth/listeners/") == 0 and plotted("/truth/response/") > 0


def test_failures_only_filters_the_export_and_the_summary_adds_up(world, capsys, tmp_path):
    export = tmp_path / "failures.csv"
    assert (
        main(
            [
                str(world["made"].path),
                "--model",
                str(world["model"]),
                "--save",
                str(tmp_path / "f.rrd"),
                "--export",
                str(export),
                "--failures-only",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    df = pd.read_csv(export)
    failures = [p for p in world["rows"] if p.startswith(f"/{ENTITY_FAILURES}/")]
    assert len(df) == len(failures) > 0 and df.failure.notna().all()
    # The rows by gaze category, "no gaze annotation" among them, add up to "all".
    table = out.split("\n\n")[0].splitlines()[1:]
    counts = {line[:18].strip(): int(line[18:24]) for line in table}
    assert "no gaze annotation" in counts
    assert sum(n for k, n in counts.items() if k != "all") == counts["all"]


def _blueprint(path: Path) -> dict[str, dict]:
    """Blueprint entity -> its components (first value each), with Rerun's reader."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    out: dict[str, dict] = defaultdict(dict)
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch()
            for name in batch.schema.names:
                if ":" in name:
                    values = [v for v in batch.column(name).to_pylist() if v is not None]
                    if values:
                        out[chunk.entity_path.lstrip("/")][name.split(":", 1)[1]] = values[-1]
    return out


def test_sample_replay_shows_the_response_row_in_the_card_view(tmp_path):
    """The sample's replay, read back: the card's view holds the card's entity, whose
    first row is the response decision (seen without scrolling), in a view a share of
    at least 2/5 of its column; the response plot's legend sits over the empty time the
    axis opens before the session's start."""
    from conftest import SAMPLE_LOGS

    from mhri_replay.core.constants import ENTITY_CURRENT

    out = tmp_path / "sample.rrd"
    assert main([str(SAMPLE_LOGS / "task_01.mcap"), "--cameras", "jpeg", "--save", str(out)]) == 0
    bp = _blueprint(out)
    views = {k: v for k, v in bp.items() if k.startswith("view/") and "/" not in k[5:]}
    card = next(k for k, v in views.items() if v["display_name"] == ["Current utterance"])
    assert views[card]["space_origin"] == [ENTITY_CURRENT]
    assert bp[f"{card}/ViewContents"]["query"] == ["$origin/**"]
    column = next(
        v for k, v in bp.items() if k.startswith("container/") and card in v.get("contents", [])
    )
    shares = column["row_shares"]
    assert shares[column["contents"].index(card)] / sum(shares) >= 0.4
    rows = read_rrd(out)
    cards = [
        c[0] for c in temporal(rows, f"/{ENTITY_CURRENT}", "TextDocument:text")["TextDocument:text"]
    ]
    assert cards and all(c.split("|---|---|---|\n")[1].startswith("| response |") for c in cards)
    response = next(k for k, v in views.items() if v["display_name"] == ["Response decision"])
    assert bp[f"{response}/PlotLegend"]["corner"] == [1]  # LeftTop
    assert bp[f"{response}/TimeAxis"]["view_range"][0]["start"] < 0
    assert bp[f"{response}/ViewContents"]["query"] == ["scores/response/**", "truth/response/**"]


def test_identical_replays_give_identical_recordings(world, tmp_path):
    """The rows gather into chunks by size, never by the clock: two replays of one log
    hold the same chunks, and the blueprint the same ids, so that the files' sizes
    differ by less than a kilobyte."""
    from rerun.chunk import RrdReader

    def chunks(path: Path) -> list[tuple[str, int, int]]:
        reader = RrdReader(path)
        return [
            (c.entity_path, c.to_record_batch().num_rows, c.to_record_batch().nbytes)
            for c in reader.stream(store=reader.recordings()[0])
        ]

    a = replay([world["made"].path], world["model"], tmp_path / "a.rrd").path
    b = replay([world["made"].path], world["model"], tmp_path / "b.rrd").path
    assert sorted(chunks(a)) == sorted(chunks(b))  # written in the order they are done
    # What is left: each row's id holds the time it was logged (the SDK's), and so
    # compresses a little differently from run to run.
    assert abs(a.stat().st_size - b.stat().st_size) < 1000
