"""Bounds on logs: a crafted log that `info` would once accept (an image header claiming
65000x65000, a camera fx of 1e12 or Infinity, a log time of 2^64-1, a 12,000-character
utterance, format version 99, respond_to naming one id twice, only robot turns annotated)
ends in one line or replays, through the real `info`, `replay` and `eval` commands; and
hypothesis draws valid-but-extreme logs that must never end in a traceback."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import T0_NS, write_log
from hostile import hostile_log, jpeg, write_raw
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mhri_replay.cli import main
from mhri_replay.core.errors import MhriError
from mhri_replay.logs.format import Annotation, Camera, Participant, SessionInfo, Utterance
from mhri_replay.logs.writer import SessionWriter

PEOPLE = (
    Participant("A", "human", "A", (1.5, -0.3, 0.0)),
    Participant("B", "human", "B", (1.5, 0.3, 0.0)),
    Participant("robot", "robot", "R"),
)


def cameras(fx: float = 32.0, width: int = 32) -> tuple[Camera, ...]:
    return tuple(
        Camera(n, t, width, 24, 10.0, "", fx, fx, 16, 12)
        for n, t in (
            ("scene", "/camera/scene/compressed"),
            ("robot_eye", "/camera/robot_eye/compressed"),
        )
    )


def crafted(
    path,
    *,
    info: SessionInfo | None = None,
    image: bytes | None = None,
    text: str = "hello",
    extra_time: int | None = None,
    utterances: int = 4,
    respond_to: tuple[str, ...] = ("A",),
    annotate_humans: bool = True,
):
    """A 3 s log of 32x24 frames with ``utterances`` utterances rotating A, B, robot."""
    info = info or SessionInfo("crafted", "task", PEOPLE, cameras())
    image = image or jpeg(32, 24)
    speakers = ["A", "B", "robot"]
    with SessionWriter(path, info) as w:
        step = 2_600_000_000 // max(utterances, 1)
        k = 0
        for i in range(30):
            t = T0_NS + i * 100_000_000
            w.write_image("scene", t, image)
            w.write_image("robot_eye", t, image)
            while k < utterances and T0_NS + 100_000_000 + (k + 1) * step <= t:
                start = T0_NS + 100_000_000 + k * step
                spk = speakers[k % 3]
                u = Utterance(f"u{k:04d}", start, start + step - 1, spk, text)
                write_raw(w, u.end_ns, u)
                if spk == "robot" or annotate_humans:
                    human = spk != "robot"
                    write_raw(
                        w,
                        u.end_ns,
                        Annotation(
                            u.id,
                            spk,
                            ("robot",) if human else ("A", "B"),
                            "robot" if human else "A",
                            "consistency" if human else None,
                            human and bool(respond_to),
                            respond_to if human else (),
                        ),
                    )
                k += 1
        if extra_time is not None:
            w.write_image("scene", extra_time, image)
    return path


def run(capsys, *args: str) -> tuple[int, str, str]:
    rc = main(list(args))
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return rc, out, err


def one_line(err: str) -> bool:
    """One error line, on a line of its own: a progress bar before it is cleared (its
    text ends in a carriage return, then the error starts at the line's beginning)."""
    last = err.rsplit("\r", 1)[-1]
    return last.startswith("error: ") and err.count("\n") == 1


CASES = {
    "jpeg_header_65000": dict(image=jpeg(32, 24, claimed=(65000, 65000))),
    "fx_1e12": dict(info=SessionInfo("c", "task", PEOPLE, cameras(fx=1e12))),
    "fx_infinity": dict(info=SessionInfo("c", "task", PEOPLE, cameras(fx=float("inf")))),
    "log_time_2_64": dict(extra_time=2**64 - 1),
    "utterance_12000_chars": dict(text="a" * 12_000),
    "format_version_99": dict(
        info=SessionInfo("c", "task", PEOPLE, cameras(), format_version="99")
    ),
    "respond_to_twice": dict(respond_to=("A", "A")),
    "camera_100000_wide": dict(info=SessionInfo("c", "task", PEOPLE, cameras(width=100_000))),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_a_crafted_log_is_one_line_in_every_command(tmp_path, capsys, name):
    log = crafted(tmp_path / "c.mcap", **CASES[name])
    for command in (
        ["info", str(log)],
        [str(log), "--save", str(tmp_path / "r.rrd")],
        ["eval", str(log)],
    ):
        rc, _, err = run(capsys, *command)
        assert rc == 2 and one_line(err), (command, err)
    assert not (tmp_path / "r.rrd").exists()


def test_a_newer_minor_format_version_is_read_with_a_warning(tmp_path, capsys):
    info = SessionInfo("c", "task", PEOPLE, cameras(), format_version="1.4")
    rc, out, _ = run(capsys, "info", str(crafted(tmp_path / "c.mcap", info=info)))
    assert rc == 0 and "log format version 1.4" in out


def test_only_robot_turns_annotated_replays_and_eval_says_so(tmp_path, capsys):
    log = crafted(tmp_path / "c.mcap", annotate_humans=False, utterances=6)
    rc, out, err = run(capsys, str(log), "--save", str(tmp_path / "r.rrd"))
    assert rc == 0 and "no annotated utterances" in out and (tmp_path / "r.rrd").is_file()
    rc, _, err = run(capsys, "eval", str(log))
    assert rc == 2 and one_line(err) and "nothing to score" in err


def test_more_utterances_than_the_model_holds_is_one_line(tmp_path, capsys):
    log = crafted(tmp_path / "c.mcap", utterances=520)
    rc, _, err = run(capsys, str(log), "--save", str(tmp_path / "r.rrd"))
    assert rc == 2 and one_line(err) and "n_positions" in err


def test_a_session_with_fewer_humans_than_the_model_replays_and_evaluates(tmp_path, capsys):
    made = write_log(tmp_path / "one.mcap", seconds=3, humans=1)
    assert [p.id for p in made.info.humans] == ["A"]
    rc, _, err = run(capsys, "eval", str(made.path))
    assert rc == 0, err
    rc, _, err = run(capsys, str(made.path), "--save", str(tmp_path / "r.rrd"))
    assert rc == 0, err


@settings(
    max_examples=8,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@pytest.mark.slow
@given(seed=st.integers(0, 2**32 - 1))
def test_any_hostile_log_reads_replays_and_evaluates_or_is_one_error(tmp_path_factory, seed):
    """hostile.py draws names with escape sequences, long texts, extreme cameras and
    times, odd participant counts; each either goes through info, replay and eval or
    stops with an MhriError."""
    from mhri_replay.apps.info import inspect_log
    from mhri_replay.engine.evaluate import evaluate_logs
    from mhri_replay.engine.replay import replay_session
    from mhri_replay.logs.reader import SessionLog
    from mhri_replay.model.checkpoint import load_checkpoint

    path = tmp_path_factory.mktemp("hostile") / "h.mcap"
    drawn = hostile_log(path, np.random.default_rng(seed))
    try:
        inspect_log(path)
        log = SessionLog(path)
        replay_session(load_checkpoint(), log, tsne=False)
        if log.has_annotations:
            evaluate_logs(load_checkpoint(), [str(path)])
    except MhriError as e:
        assert "\n" not in str(e) and "\x1b" not in str(e), (drawn, str(e))


def test_the_limits_are_documented(repo):
    """Each limit is defined once (mhri_replay.core.limits) and named in the docs."""
    from mhri_replay.core.limits import LIMITS

    docs = "".join(
        (repo / "docs" / f).read_text()
        for f in ("log-format.md", "import.md", "model.md", "results.md")
    )
    missing = [name for name in LIMITS if name not in docs]
    assert not missing, f"limits not in the docs: {missing}"


def test_lz4_chunks_are_read_not_called_damaged(tmp_path, capsys):
    """MCAP's other compression: a log rewritten with lz4 chunks by another tool."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    src = write_log(tmp_path / "z.mcap", seconds=3).path
    dst = tmp_path / "lz4.mcap"
    with open(src, "rb") as f, open(dst, "wb") as g:
        reader = make_reader(f)
        w = Writer(g, compression=CompressionType.LZ4, enable_crcs=True)
        w.start(profile="mhri", library="another tool")
        for md in reader.iter_metadata():
            w.add_metadata(md.name, dict(md.metadata))
        schemas, channels = {}, {}
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id]
                )
            w.add_message(channels[channel.id], msg.log_time, msg.data, msg.publish_time)
        w.finish()
    rc, out, err = run(capsys, "info", str(dst))
    assert rc == 0 and "damaged" not in out + err
    rc, out, _ = run(capsys, "recover", str(dst), "-o", str(tmp_path / "back.mcap"))
    assert rc == 0 and "everything was recovered" in out
