"""From a captured session to a replayable one, on the real pyannote sample: capture
(synthetic cameras, the real WAV as the microphone), transcribe (Silero VAD, Whisper
base through faster-whisper and Resemblyzer's voices, their weights from their wheels),
replay, export to ELAN, a correction as a person makes it in ELAN, annotate, then eval
and replay with the shipped model. Then who spoke: by voice on the real sample, by face
and voice on a log whose tracked faces move their mouths as the sample's speakers talk."""

from __future__ import annotations

import json
import wave
from pathlib import Path

import pytest
from readback import read_rrd
from test_annotate import everything

from mhri_replay.cli import main
from mhri_replay.core.constants import TOPIC_AUDIO
from mhri_replay.logs.reader import SessionLog

REAL = Path(__file__).resolve().parents[2] / "tests" / "data" / "real"
CLIP = (6.5, 9.9)  # s of pyannote_sample.wav: four turns of two speakers
WHO = {"Diane": "A", "Sheila": "B"}  # the people named in the corrections


def cut_wav(src: Path, dst: Path, a: float, b: float) -> Path:
    with wave.open(str(src)) as w:
        rate = w.getframerate()
        w.setpos(round(a * rate))
        data = w.readframes(round((b - a) * rate))
        params = w.getparams()
    with wave.open(str(dst), "wb") as out:
        out.setparams(params)
        out.writeframes(data)
    return dst


def stm_turns() -> list[tuple[str, float, float, str]]:
    """(participant, start, end, text) of the STM's segments inside the clip, clip time."""
    out = []
    for line in (REAL / "pyannote_sample.stm").read_text().splitlines():
        _, _, who, a, b, text = line.split(maxsplit=5)
        if float(a) >= CLIP[0] and float(b) <= CLIP[1]:
            out.append((WHO[who], float(a) - CLIP[0], float(b) - CLIP[0], text))
    return out


def correct_in_elan(exported: Path, fixed: Path, audio_at_s: float) -> None:
    """What a person does in ELAN: the machine's tier split into one per speaker, times
    and words corrected while listening, addressees, gaze and responses added."""
    import pympi

    eaf = pympi.Elan.Eaf(str(exported))
    machine = [t for t in eaf.tiers if t.startswith("S")]
    assert machine  # a tier a voice: S1, S2 (new participants of the transcription)
    for tier in machine:
        eaf.remove_tier(tier)
    for pid in ("A", "B"):
        eaf.add_tier(pid, ling="transcription", part=pid)
        for child in ("xds", "gaze", "respond"):
            eaf.add_tier(f"{child}@{pid}", ling="label", parent=pid, part=pid)
    for pid, a, b, text in stm_turns():
        other = "B" if pid == "A" else "A"
        start, end = round((audio_at_s + a) * 1000), round((audio_at_s + b) * 1000)
        eaf.add_annotation(pid, start, end, text)
        mid = (start + end) // 2
        eaf.add_ref_annotation(f"xds@{pid}", pid, mid, other)
        eaf.add_ref_annotation(
            f"gaze@{pid}", pid, mid, "none" if (pid, text) == ("A", "Hello?") else other
        )
        eaf.add_ref_annotation(f"respond@{pid}", pid, mid, "no")
    eaf.to_file(str(fixed))


@pytest.fixture(scope="module")
def clip_capture(tmp_path_factory) -> Path:
    """A capture (synthetic cameras) of CLIP of the real sample as its microphone, made
    once for the tests that transcribe it (a capture runs in real time); read only."""
    from mhri_replay.recorders.capture import CaptureConfig, capture

    folder = tmp_path_factory.mktemp("clip_capture")
    clip = cut_wav(REAL / "pyannote_sample.wav", folder / "clip.wav", *CLIP)
    cap = folder / "capture.mcap"
    capture(
        CaptureConfig(
            "synthetic:64x48@5",
            "synthetic:64x48@5",
            cap,
            mic=str(clip),
            duration_s=CLIP[1] - CLIP[0] + 0.3,
        ),
        lambda line: None,
    )
    return cap


@pytest.mark.slow
def test_capture_transcribe_correct_annotate_replay(
    clip_capture: Path, tmp_path: Path, capsys
) -> None:
    cap = clip_capture
    captured = SessionLog(cap)
    assert captured.topics["/transcript"].count == 0

    tr = tmp_path / "transcribed.mcap"
    assert main(["record", "transcribe", str(cap), "-o", str(tr)]) == 0
    log = SessionLog(tr)
    audio_start = next(iter(log.messages([TOPIC_AUDIO]))).log_time_ns
    zero = log.info.extra["t0_ns"]
    asr = [
        (u, (u.start_ns - audio_start) / 1e9, (u.end_ns - audio_start) / 1e9)
        for u in log.utterances
    ]
    assert asr and all(u.source == "asr" for u, _, _ in asr)
    assert all(u.confidence is None or 0 <= u.confidence <= 1 for u, _, _ in asr)
    assert any(u.text for u, _, _ in asr)
    # Every utterance has a speaker: a voice, a new participant; the capture's
    # placeholders A and B, whom nobody saw or heard, are gone.
    speakers = log.info.extra["transcribed"]["speakers"]
    new = speakers["new_participants"]
    assert speakers["by"] == "voice" and set(new) <= {"S1", "S2"}
    assert [p.id for p in log.info.participants] == ["robot", *new]
    assert {u.speaker for u, _, _ in asr} == set(new)
    assert set(speakers["confidence"]) == {u.id for u, _, _ in asr}
    assert all(0 < c <= 1 for c in speakers["confidence"].values())
    # Whisper's words: "Hello? Hello? Oh, hello. I didn't know you were there."
    words = " ".join(u.text for u, _, _ in asr).lower()
    assert "hello" in words and "know you were there" in words, words
    # The VAD found every turn of the reference: each overlaps a transcribed utterance.
    for _, a, b, text in stm_turns():
        assert any(min(b, e) > max(a, s) for _, s, e in asr), (a, b, text)
    assert everything(tr) == everything(cap)  # cameras, audio, stats: byte for byte
    assert log.info.extra["transcribed"]["engine"].startswith("whisper-base")

    # Replayed as it is: the transcript view names each speaker beside its id.
    rrd = tmp_path / "transcribed.rrd"
    assert main([str(tr), "--save", str(rrd)]) == 0
    shown = read_rrd(rrd)["/transcript"].dropna(subset=["TextLog:text"])
    lines = [str(x[0]) for x in shown.sort_values("session_time")["TextLog:text"]]
    assert len(lines) == len(asr)
    assert all(
        f"] {u.speaker} (Speaker {u.speaker[1:]}): " in line
        for (u, _, _), line in zip(asr, lines, strict=True)
    ), lines

    eaf = tmp_path / "transcribed.eaf"
    assert main(["record", "export", str(tr), "--to", "eaf", "-o", str(eaf)]) == 0
    # The microphone goes with it, linked, so that ELAN plays it under the annotations.
    with wave.open(str(tmp_path / "transcribed.mic.wav")) as w:
        assert w.getnframes() / w.getframerate() == pytest.approx(
            (audio_start - zero) / 1e9 + CLIP[1] - CLIP[0], abs=0.01
        )
    assert 'RELATIVE_MEDIA_URL="./transcribed.mic.wav"' in eaf.read_text()
    fixed = tmp_path / "corrected.eaf"
    correct_in_elan(eaf, fixed, (audio_start - zero) / 1e9)
    final = tmp_path / "annotated.mcap"
    people = tmp_path / "people.csv"  # the corrected tiers name the people
    people.write_text("id,role,name\nrobot,robot,robot\nA,human,Diane\nB,human,Sheila\n")
    assert (
        main(["record", "annotate", str(tr), "-p", str(people), "-a", str(fixed), "-o", str(final)])
        == 0
    )
    done = SessionLog(final)
    want = stm_turns()
    assert [(u.speaker, u.text, u.source) for u in done.utterances] == [
        (p, t, "manual") for p, _, _, t in want
    ]
    for u, (_, a, b, _) in zip(done.utterances, want, strict=True):
        assert (u.start_ns - audio_start) / 1e9 == pytest.approx(a, abs=0.002)
        assert (u.end_ns - audio_start) / 1e9 == pytest.approx(b, abs=0.002)
    assert len(done.annotations) == len(want)
    # xds@B = A names participant A (a speaker tier of the file), not ACLEW's code "adult".
    assert [done.annotations[u.id].listeners for u in done.utterances] == [
        ("B",),
        ("A",),
        ("B",),
        ("B",),
    ]
    assert [done.annotations[u.id].gaze_category for u in done.utterances] == [
        "speak_without_look",
        "consistency",
        "consistency",
        "consistency",
    ]
    assert everything(final) == everything(cap)

    capsys.readouterr()
    assert main(["eval", str(final), "--json", str(tmp_path / "eval.json")]) == 0
    result = json.loads((tmp_path / "eval.json").read_text())
    assert result  # scored by the shipped model
    rrd = tmp_path / "annotated.rrd"
    assert main([str(final), "--save", str(rrd)]) == 0
    assert rrd.stat().st_size > 0


def series_names(rrd: Path) -> dict[str, set[str]]:
    """The decision plot's series names (``P(class)``) of each decision, as Rerun reads
    them back from the recording."""
    out: dict[str, set[str]] = {}
    for entity, rows in read_rrd(rrd).items():
        parts = entity.strip("/").split("/")
        if parts[0] != "scores" or "SeriesLines:names" not in rows:
            continue
        for value in rows["SeriesLines:names"].dropna():
            out.setdefault(parts[1], set()).update(str(v) for v in value)
    return out


@pytest.mark.slow
def test_a_capture_with_speech_and_no_faces_has_its_voices_as_people(tmp_path: Path) -> None:
    """A capture (placeholders A and B, no face tracks) of real speech: transcribed, its
    people are the voices it heard, named by the participant list where it names them
    (S1 -> Diane), and the replay's decision plot names only them."""
    clip = cut_wav(REAL / "pyannote_sample.wav", tmp_path / "clip.wav", 6.5, 15.0)
    cap = tmp_path / "capture.mcap"
    from mhri_replay.recorders.capture import CaptureConfig, capture

    capture(
        CaptureConfig("synthetic:32x24@2", "synthetic:32x24@2", cap, mic=str(clip), duration_s=8.8),
        lambda line: None,
    )
    assert [p.id for p in SessionLog(cap).info.humans] == ["A", "B"]
    people = tmp_path / "people.csv"
    people.write_text("id,role,name,aliases\nD,human,Diane,S1;speaker90\n")
    tr = tmp_path / "transcribed.mcap"
    # At most two voices given (docs/import.md, "Transcribe").
    assert (
        main(
            ["record", "transcribe", str(cap), "--speakers", "2", "-p", str(people), "-o", str(tr)]
        )
        == 0
    )
    log = SessionLog(tr)
    humans = [p.id for p in log.info.humans]
    assert humans == ["D", "S2"], humans  # the first voice heard is Diane's
    assert [p.name for p in log.info.humans] == ["Diane", "Speaker 2"]
    assert {u.speaker for u in log.utterances} == {"D", "S2"}
    assert log.info.extra["aliases"] == {"D": ["S1", "speaker90"]}
    assert log.info.extra["transcribed"]["speakers"]["voice_names"] == {"S1": "D", "S2": "S2"}
    # Who speaks is right for most of the transcribed speech against the RTTM (speaker90
    # is Diane; where both speak, either is right), 10 ms at a time.
    start = next(iter(log.messages([TOPIC_AUDIO]))).log_time_ns
    turns = rttm_turns(6.5, 15.0)
    right = total = 0
    for u in log.utterances:
        s, e = (u.start_ns - start) / 1e9, (u.end_ns - start) / 1e9
        for t in [s + k / 100 for k in range(int((e - s) * 100))]:
            who = {w == "speaker90" for w, s0, s1 in turns if s0 <= t < s1}
            total += bool(who)
            right += (u.speaker == "D") in who
    assert right / total > 0.7, (right, total)  # 0.79 when this test was written

    rrd = tmp_path / "transcribed.rrd"
    assert main([str(tr), "--save", str(rrd)]) == 0
    names = series_names(rrd)
    assert names["speaker"] == {"P(robot)", "P(D)", "P(S2)"}, names["speaker"]
    named = {c for n in names["response"] for c in n[2:-1].split("+")}
    assert "D" in named and "S2" in named and not named & {"A", "B"}, names["response"]
    assert all(c in {"D", "S2", "robot", "none"} or c.startswith("(slot") for c in named), named

    # annotate without -p again: the aliases stored with the participants still resolve
    rttm = tmp_path / "clip.rttm"
    rttm.write_text("SPEAKER clip 1 0.20 0.60 <NA> <NA> speaker90 <NA> <NA>\n")
    done = tmp_path / "annotated.mcap"
    assert main(["record", "annotate", str(tr), "-t", str(rttm), "-o", str(done)]) == 0
    again = SessionLog(done)
    assert [u.speaker for u in again.utterances] == ["D"]
    assert again.info.extra["aliases"] == {"D": ["S1", "speaker90"]}


def rttm_turns(a: float, b: float) -> list[tuple[str, float, float]]:
    """(speaker, start, end) of the sample's reference turns inside [a, b], clip time."""
    out = []
    for line in (REAL / "pyannote_sample.rttm").read_text().splitlines():
        f = line.split()
        s, e = float(f[3]), float(f[3]) + float(f[4])
        if e > a and s < b:
            out.append((f[7], max(s, a) - a, min(e, b) - a))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("clustered", [3000, 20])
def test_voices_on_the_real_sample_follow_its_two_speakers(clustered, monkeypatch) -> None:
    """Three long turns (A B A) of the real sample: the second voice is another's, the
    first and the third the same one's; the clustering finds two voices without being
    told. With 20 windows clustered at most (a long recording's stride), the same."""
    import numpy as np

    from mhri_replay.inputs.vad import Vad
    from mhri_replay.recorders import speakers
    from mhri_replay.recorders.speakers import voices

    monkeypatch.setattr(speakers, "MAX_CLUSTERED", clustered)
    a, b = 10.6, 21.4
    with wave.open(str(REAL / "pyannote_sample.wav")) as w:
        w.setpos(round(a * 16000))
        x = np.frombuffer(w.readframes(round((b - a) * 16000)), "<i2").astype(np.float32) / 32768
    got = voices(x, Vad().segments(x))
    assert got.count == 2
    right = total = 0
    labels = {}
    for who, s, e in rttm_turns(a, b):
        if e - s < 2:
            continue  # the short overlaps
        inside = (got.centres_s > s + 0.5) & (got.centres_s < e - 0.5)
        votes = got.posterior[inside].argmax(1)
        labels.setdefault(who, set()).add(int(np.bincount(votes).argmax()))
        right += (votes == np.bincount(votes).argmax()).sum()
        total += len(votes)
    assert all(len(v) == 1 for v in labels.values()) and len(set.union(*labels.values())) == 2
    assert right / total > (0.9 if clustered > 100 else 0.85)  # strided: 0.86


@pytest.mark.slow
def test_pocketsphinx_stays_as_the_small_fallback(clip_capture: Path, tmp_path: Path) -> None:
    cap = clip_capture
    out = tmp_path / "ps.mcap"
    assert (
        main(
            [
                "record",
                "transcribe",
                str(cap),
                "--engine",
                "pocketsphinx",
                "--speakers",
                "2",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    log = SessionLog(out)
    assert log.info.extra["transcribed"]["engine"].startswith("pocketsphinx")
    assert log.utterances and all(u.speaker in ("S1", "S2") for u in log.utterances)
    # A CTranslate2 folder without a model is one line, and nothing is written.
    assert (
        main(
            [
                "record",
                "transcribe",
                str(cap),
                "--engine",
                f"faster-whisper:{tmp_path}",
                "-o",
                str(tmp_path / "x.mcap"),
            ]
        )
        == 2
    )
    assert not (tmp_path / "x.mcap").exists()


def talking_faces_log(path: Path, a: float, b: float) -> Path:
    """The real sample's [a, b] as the microphone, and a scene camera that sees two faces
    (A left, B right) whose mouths move while the RTTM says that person speaks, with
    their face tracks; the other camera sees the same."""
    import cv2
    import numpy as np

    from mhri_replay.core.constants import FACE_TOPICS, SCHEMA_IMAGE_ANNOTATIONS
    from mhri_replay.logs.face_format import FaceBox, encode_faces, faces_schema
    from mhri_replay.logs.format import Camera, Participant, SessionInfo
    from mhri_replay.logs.rewrite import NewMessage, rewrite_log
    from mhri_replay.logs.writer import SessionWriter

    t0, fps, size = 1_700_000_000_000_000_000, 10, (160, 80)
    with wave.open(str(REAL / "pyannote_sample.wav")) as w:
        w.setpos(round(a * 16000))
        pcm = w.readframes(round((b - a) * 16000))
    turns = rttm_turns(a, b)
    who = {"speaker90": "A", "speaker91": "B"}  # by the order they first speak
    people = (
        Participant("robot", "robot", "Robot"),
        Participant("A", "human", "Diane"),
        Participant("B", "human", "Sheila"),
    )
    cams = tuple(
        Camera(n, t, *size, fps)
        for n, t in (
            ("scene", "/camera/scene/compressed"),
            ("robot_eye", "/camera/robot_eye/compressed"),
        )
    )
    info = SessionInfo("talking", "casual", people, cams, source="simulated")
    rng = np.random.default_rng(0)
    boxes = [FaceBox(1, "A", 20, 15, 40, 40, 0.9), FaceBox(2, "B", 100, 15, 40, 40, 0.9)]
    raw = path.with_suffix(".raw.mcap")
    times = [t0 + k * 100_000_000 for k in range(int((b - a) * fps))]
    with SessionWriter(raw, info) as wr:
        for k, t in enumerate(times):
            s = k / fps
            img = np.full((size[1], size[0]), 60, np.uint8)
            for box in boxes:
                x, y = int(box.x), int(box.y)
                img[y : y + 40, x : x + 40] = 170  # the face
                speaking = any(
                    p == box.participant and s0 <= s <= s1
                    for p, s0, s1 in ((who[x_], s0, s1) for x_, s0, s1 in turns)
                )
                # The mouth: in the lower half of the (widened) head box, dark, opening
                # and closing while its person speaks.
                img[
                    y + 30 : y + 30 + (int(rng.integers(1, 9)) if speaking else 2), x + 12 : x + 28
                ] = 40
            ok, jpg = cv2.imencode(".jpg", img)
            for cam in ("scene", "robot_eye"):
                wr.write_image(cam, t, jpg.tobytes())
            if k % 1 == 0:
                wr.write_audio(t, pcm[k * 3200 : (k + 1) * 3200], 16000)
    log = SessionLog(raw)
    schema = faces_schema()
    added = [
        NewMessage(
            t,
            FACE_TOPICS[cam],
            SCHEMA_IMAGE_ANNOTATIONS,
            schema,
            encode_faces(t, boxes),
            "protobuf",
            "protobuf",
        )
        for t in times
        for cam in ("scene", "robot_eye")
    ]
    rewrite_log(log, path, (), added, info)
    return path


@pytest.mark.slow
def test_face_and_voice_name_the_tracked_participants(tmp_path: Path) -> None:
    """With face tracks, the voices become the participants whose mouths move while they
    speak, no new participants are added, and the attributions follow the RTTM."""
    a, b = 6.5, 15.0
    log_path = talking_faces_log(tmp_path / "faces.mcap", a, b)
    out = tmp_path / "out.mcap"
    assert main(["record", "transcribe", str(log_path), "-o", str(out)]) == 0
    log = SessionLog(out)
    spk = log.info.extra["transcribed"]["speakers"]
    assert spk["by"] == "voice+face" and spk["new_participants"] == []
    assert [p.id for p in log.info.participants] == ["robot", "A", "B"]
    ref = {"speaker90": "A", "speaker91": "B"}
    start = log.start_ns
    right = total = 0.0
    for u in log.utterances:
        s, e = (u.start_ns - start) / 1e9, (u.end_ns - start) / 1e9
        assert u.speaker in ("A", "B")
        for who, s0, s1 in rttm_turns(a, b):
            overlap = max(0.0, min(e, s1) - max(s, s0))
            total += overlap
            right += overlap * (ref[who] == u.speaker)
    assert right / total > 0.8, (right, total)
    # Per utterance, who the voice and who the mouths say, and which the transcript used.
    sources = spk["sources"]
    assert set(sources) == {u.id for u in log.utterances}
    for u in log.utterances:
        s = sources[u.id]
        assert s["used"] in ("both", "voice", "face", "fused")
        assert {s["voice"], s["face"]} <= {"A", "B", None}
        assert s["used"] != "both" or s["voice"] == s["face"] == u.speaker
        assert s["used"] not in ("voice", "face") or s[s["used"]] == u.speaker
    assert sum(s["used"] == "both" for s in sources.values()) >= len(sources) / 2


def byte_symbols() -> list[str]:
    """The 256 symbols of GPT-2's byte-level BPE (Whisper's tokenizer), in byte order."""
    printable = [
        *range(ord("!"), ord("~") + 1),
        *range(ord("¡"), ord("¬") + 1),
        *range(ord("®"), ord("ÿ") + 1),
    ]
    extra = iter(range(256, 512))
    return [chr(b) if b in printable else chr(next(extra)) for b in range(256)]


def tiny_whisper(folder: Path) -> Path:
    """A randomly initialised Whisper with a byte-level vocabulary, saved as a user's
    folder would be: model, generation config, feature extractor and tokenizer."""
    transformers = pytest.importorskip("transformers")
    import torch

    folder.mkdir()
    special = [
        "<|endoftext|>",
        "<|startoftranscript|>",
        "<|en|>",
        "<|transcribe|>",
        "<|translate|>",
        "<|notimestamps|>",
    ]
    (folder / "vocab.json").write_text(json.dumps({c: i for i, c in enumerate(byte_symbols())}))
    (folder / "merges.txt").write_text("#version: 0.2\n")
    tok = transformers.WhisperTokenizer(
        str(folder / "vocab.json"),
        str(folder / "merges.txt"),
        unk_token=special[0],
        bos_token=special[0],
        eos_token=special[0],
        pad_token=special[0],
    )
    tok.add_special_tokens({"additional_special_tokens": special[1:]})
    ids = {s: tok.convert_tokens_to_ids(s) for s in special}
    torch.manual_seed(0)
    cfg = transformers.WhisperConfig(
        vocab_size=len(tok),
        num_mel_bins=80,
        encoder_layers=1,
        decoder_layers=1,
        encoder_attention_heads=2,
        decoder_attention_heads=2,
        d_model=16,
        encoder_ffn_dim=32,
        decoder_ffn_dim=32,
        max_target_positions=32,
        decoder_start_token_id=ids[special[1]],
        eos_token_id=ids[special[0]],
        pad_token_id=ids[special[0]],
        bos_token_id=ids[special[0]],
    )
    model = transformers.WhisperForConditionalGeneration(cfg)
    g = model.generation_config
    g._from_model_config = False  # saved as a released Whisper's: read back as it is
    g.lang_to_id = {"<|en|>": ids["<|en|>"]}
    g.task_to_id = {"transcribe": ids["<|transcribe|>"], "translate": ids["<|translate|>"]}
    g.no_timestamps_token_id = ids["<|notimestamps|>"]
    g.is_multilingual, g.max_length = True, 12
    model.save_pretrained(folder)
    transformers.WhisperProcessor(
        transformers.WhisperFeatureExtractor(feature_size=80), tok
    ).save_pretrained(folder)
    return folder


@pytest.mark.slow
def test_whisper_from_a_local_folder(tmp_path: Path) -> None:
    folder = tiny_whisper(tmp_path / "whisper")
    clip = cut_wav(REAL / "pyannote_sample.wav", tmp_path / "clip.wav", 6.5, 8.3)
    people = tmp_path / "people.csv"
    people.write_text("id,role,name\nA,human,Diane\nB,human,Sheila\nrobot,robot,robot\n")
    (tmp_path / "t.csv").write_text("start,end,speaker,text\n0.18,0.66,Diane,Hello?\n")
    log = tmp_path / "speech.mcap"
    assert (
        main(
            [
                "record",
                "import",
                "-p",
                str(people),
                "--blank-video",
                "16x16@2",
                "--audio",
                str(clip),
                "-t",
                str(tmp_path / "t.csv"),
                "-o",
                str(log),
            ]
        )
        == 0
    )
    out = tmp_path / "whispered.mcap"
    assert (
        main(["record", "transcribe", str(log), "--engine", f"whisper:{folder}", "-o", str(out)])
        == 0
    )
    done = SessionLog(out)
    assert done.info.extra["transcribed"]["engine"] == "whisper whisper"
    assert len(done.utterances) >= 1  # the two "Hello?"s, found by the VAD
    # Whatever a random model says is kept, with a confidence from its token scores.
    assert all(
        u.source == "asr" and u.speaker in ("S1", "S2") and 0 < u.confidence <= 1
        for u in done.utterances
    )
    assert everything(out) == everything(log)
    assert (
        main(["record", "transcribe", str(log), "--engine", f"whisper:{tmp_path}", "-o", str(out)])
        == 2
    )  # a folder without a model: one line


def test_a_log_without_audio_is_one_line(tmp_path: Path, make_log, capsys) -> None:
    made = make_log(tmp_path, seconds=2.0)
    assert main(["record", "transcribe", str(made.path), "-o", str(tmp_path / "t.mcap")]) == 2
    err = capsys.readouterr().err
    assert "no audio on /audio/mic" in err and "Traceback" not in err
    assert not (tmp_path / "t.mcap").exists()


def test_audio_blocks_follow_each_other_and_a_pause_is_silence(tmp_path: Path, make_log) -> None:
    """A busy recorder stamps blocks late and early: the samples still follow each other;
    a block stamped well after the previous one ends starts after silence."""
    import numpy as np

    from mhri_replay.inputs.microphone import read_audio
    from mhri_replay.logs.writer import SessionWriter

    info = make_log(tmp_path, "video.mcap", seconds=4.0).info
    rng = np.random.default_rng(0)
    blocks = [rng.integers(-3000, 3000, 1600, dtype=np.int16) for _ in range(20)]  # 0.1 s
    t0 = 1_700_000_000_000_000_000
    jitter_ms = [0, 30, -20, 45, 0, 10, -40, 0, 0, 25]  # then a 1 s pause, then 10 blocks
    stamps = [t0 + (k * 100 + j) * 1_000_000 for k, j in enumerate(jitter_ms)] + [
        t0 + (2000 + k * 100) * 1_000_000 for k in range(10)
    ]
    path = tmp_path / "audio.mcap"
    with SessionWriter(path, info) as w:
        for t in range(t0, t0 + 3_000_000_000, 500_000_000):
            w.write_image("scene", t, b"\xff\xd8\xff\xd9")
            w.write_image("robot_eye", t, b"\xff\xd8\xff\xd9")
        for t, pcm in zip(stamps, blocks, strict=True):
            w.write_audio(t, pcm.astype("<i2").tobytes(), 16000)
    audio = read_audio(SessionLog(path))
    want = np.concatenate([*blocks[:10], np.zeros(16000, np.int16), *blocks[10:]]) / 32768
    assert audio.start_ns == t0 and audio.sample_rate == 16000
    assert np.array_equal(audio.samples, want.astype(np.float32))


def test_the_replay_flags_attributions_of_low_confidence(tmp_path: Path) -> None:
    """Below the stored mark an utterance's transcript line says the speaker is uncertain,
    as a warning; numbers out of [0, 1] in the metadata are ignored."""
    import rerun as rr

    from mhri_replay.logs.format import Participant, SessionInfo
    from mhri_replay.viz import log_rerun
    from mhri_replay.viz.recording import speaker_doubts

    info = SessionInfo(
        "s",
        "casual",
        (Participant("S1", "human", "Speaker 1"),),
        (),
        extra={
            "transcribed": {
                "speakers": {
                    "low_confidence": 0.6,
                    "confidence": {"u1": 0.9, "u2": 0.41, "u3": -2, "u4": "x"},
                }
            }
        },
    )
    assert speaker_doubts(info) == {"u2": 0.41}
    assert speaker_doubts(SessionInfo("s", "casual", (), ())) == {}
    rec = rr.RecordingStream("test", recording_id="doubt")
    path = tmp_path / "t.rrd"
    rec.save(str(path))
    clock = log_rerun.Clock(0)
    doubts, ids = speaker_doubts(info), ("u1", "u2")
    log_rerun.log_transcripts(
        rec,
        clock,
        [0, 1_000_000_000],
        [0, 1],
        [
            log_rerun.transcript_line(uid, "S1", "hello", "Speaker 1", doubts.get(uid))
            for uid in ids
        ],
        [uid in doubts for uid in ids],
    )
    rec.flush()
    del rec
    rows = read_rrd(path)["/transcript"].dropna(subset=["TextLog:text"]).sort_values("session_time")
    assert [str(x[0]) for x in rows["TextLog:text"]] == [
        "[u1] S1 (Speaker 1): hello",
        "[u2] S1 (Speaker 1): hello  (speaker uncertain: 0.41)",
    ]
    assert [str(x[0]) for x in rows["TextLog:level"]] == ["INFO", "WARN"]


@pytest.mark.slow
def test_the_packaged_whisper_is_joined_once_into_the_cache(tmp_path: Path, monkeypatch) -> None:
    from mhri_replay.recorders.asr import packaged_whisper

    monkeypatch.setenv("MHRI_CACHE", str(tmp_path / "cache"))
    folder = packaged_whisper("whisper-base")
    assert folder.parent == tmp_path / "cache" / "whisper"
    model = folder / "model.bin"
    assert int(folder.name.rsplit("-", 1)[1]) == model.stat().st_size > 100_000_000
    assert {"config.json", "tokenizer.json", "vocabulary.json"} <= {
        f.name for f in folder.iterdir()
    }
    stamp = model.stat().st_mtime_ns
    assert packaged_whisper("whisper-base") == folder and model.stat().st_mtime_ns == stamp
    # A model.bin cut short (a full disk, a kill) is joined again.
    with open(model, "r+b") as f:
        f.truncate(1000)
    assert packaged_whisper("whisper-base") == folder
    assert model.stat().st_size == int(folder.name.rsplit("-", 1)[1])


def test_a_bad_participant_list_is_one_line_before_any_work(
    tmp_path: Path, make_log, capsys
) -> None:
    made = make_log(tmp_path, seconds=2.0)
    bad = tmp_path / "people.csv"
    bad.write_text("id,role\nS1,alien\n")
    assert (
        main(
            ["record", "transcribe", str(made.path), "-p", str(bad), "-o", str(tmp_path / "t.mcap")]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert str(bad) in err and "Traceback" not in err
    assert not (tmp_path / "t.mcap").exists()
