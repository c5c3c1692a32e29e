"""From a captured session to a replayable one, on the real pyannote sample: capture
(synthetic cameras, the real WAV as the microphone), transcribe (Silero VAD and
pocketsphinx, their models from their wheels), export to ELAN, a correction as a person
makes it in ELAN, annotate, then eval and replay with the shipped model."""

from __future__ import annotations

import json
import wave
from pathlib import Path

import pytest
from test_annotate import everything

from mhri_replay.cli import main
from mhri_replay.core.constants import TOPIC_AUDIO
from mhri_replay.logs.reader import SessionLog

REAL = Path(__file__).resolve().parents[1] / "tests" / "data" / "real"
CLIP = (6.5, 9.9)  # s of pyannote_sample.wav: four turns of two speakers
WHO = {"Diane": "A", "Sheila": "B"}  # capture's participants are robot, A and B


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
    assert "unknown" in eaf.tiers  # the speaker is not known after transcription
    eaf.remove_tier("unknown")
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
        eaf.add_ref_annotation(f"gaze@{pid}", pid, mid, "none" if (pid, text) == ("A", "Hello?")
                               else other)
        eaf.add_ref_annotation(f"respond@{pid}", pid, mid, "no")
    eaf.to_file(str(fixed))


def test_capture_transcribe_correct_annotate_replay(tmp_path: Path, capsys) -> None:
    from mhri_replay.recorders.capture import CaptureConfig, capture

    clip = cut_wav(REAL / "pyannote_sample.wav", tmp_path / "clip.wav", *CLIP)
    cap = tmp_path / "capture.mcap"
    capture(CaptureConfig("synthetic:64x48@5", "synthetic:64x48@5", cap, mic=str(clip),
                          duration_s=CLIP[1] - CLIP[0] + 0.3), lambda line: None)
    captured = SessionLog(cap)
    assert captured.topics["/transcript"].count == 0

    tr = tmp_path / "transcribed.mcap"
    assert main(["record", "transcribe", str(cap), "-o", str(tr)]) == 0
    log = SessionLog(tr)
    audio_start = next(iter(log.messages([TOPIC_AUDIO]))).log_time_ns
    zero = log.info.extra["t0_ns"]
    asr = [(u, (u.start_ns - audio_start) / 1e9, (u.end_ns - audio_start) / 1e9)
           for u in log.utterances]
    assert asr and all(u.source == "asr" and u.speaker is None for u, _, _ in asr)
    assert all(u.confidence is None or 0 <= u.confidence <= 1 for u, _, _ in asr)
    assert any(u.text for u, _, _ in asr)
    # The VAD found every turn of the reference: each overlaps a transcribed segment.
    for _, a, b, text in stm_turns():
        assert any(min(b, e) > max(a, s) for _, s, e in asr), (a, b, text)
    assert everything(tr) == everything(cap)  # cameras, audio, stats: byte for byte
    assert log.info.extra["transcribed"]["engine"].startswith("pocketsphinx")

    eaf = tmp_path / "transcribed.eaf"
    assert main(["record", "export", str(tr), "--to", "eaf", "-o", str(eaf)]) == 0
    # The microphone goes with it, linked, so that ELAN plays it under the annotations.
    with wave.open(str(tmp_path / "transcribed.mic.wav")) as w:
        assert w.getnframes() / w.getframerate() == pytest.approx(
            (audio_start - zero) / 1e9 + CLIP[1] - CLIP[0], abs=0.01)
    assert 'RELATIVE_MEDIA_URL="./transcribed.mic.wav"' in eaf.read_text()
    fixed = tmp_path / "corrected.eaf"
    correct_in_elan(eaf, fixed, (audio_start - zero) / 1e9)
    final = tmp_path / "annotated.mcap"
    assert main(["record", "annotate", str(tr), "-a", str(fixed), "-o", str(final)]) == 0
    done = SessionLog(final)
    want = stm_turns()
    assert [(u.speaker, u.text, u.source) for u in done.utterances] == \
        [(p, t, "manual") for p, _, _, t in want]
    for u, (_, a, b, _) in zip(done.utterances, want, strict=True):
        assert (u.start_ns - audio_start) / 1e9 == pytest.approx(a, abs=0.002)
        assert (u.end_ns - audio_start) / 1e9 == pytest.approx(b, abs=0.002)
    assert len(done.annotations) == len(want)
    # xds@B = A names participant A (a speaker tier of the file), not ACLEW's code "adult".
    assert [done.annotations[u.id].listeners for u in done.utterances] == \
        [("B",), ("A",), ("B",), ("B",)]
    assert [done.annotations[u.id].gaze_category for u in done.utterances] == \
        ["speak_without_look", "consistency", "consistency", "consistency"]
    assert everything(final) == everything(cap)

    capsys.readouterr()
    assert main(["eval", str(final), "--json", str(tmp_path / "eval.json")]) == 0
    result = json.loads((tmp_path / "eval.json").read_text())
    assert result  # scored by the shipped model
    rrd = tmp_path / "annotated.rrd"
    assert main([str(final), "--save", str(rrd)]) == 0
    assert rrd.stat().st_size > 0


def byte_symbols() -> list[str]:
    """The 256 symbols of GPT-2's byte-level BPE (Whisper's tokenizer), in byte order."""
    printable = [*range(ord("!"), ord("~") + 1), *range(ord("¡"), ord("¬") + 1),
                 *range(ord("®"), ord("ÿ") + 1)]
    extra = iter(range(256, 512))
    return [chr(b) if b in printable else chr(next(extra)) for b in range(256)]


def tiny_whisper(folder: Path) -> Path:
    """A randomly initialised Whisper with a byte-level vocabulary, saved as a user's
    folder would be: model, generation config, feature extractor and tokenizer."""
    transformers = pytest.importorskip("transformers")
    import torch

    folder.mkdir()
    special = ["<|endoftext|>", "<|startoftranscript|>", "<|en|>", "<|transcribe|>",
               "<|translate|>", "<|notimestamps|>"]
    (folder / "vocab.json").write_text(json.dumps({c: i for i, c in enumerate(byte_symbols())}))
    (folder / "merges.txt").write_text("#version: 0.2\n")
    tok = transformers.WhisperTokenizer(str(folder / "vocab.json"), str(folder / "merges.txt"),
                                        unk_token=special[0], bos_token=special[0],
                                        eos_token=special[0], pad_token=special[0])
    tok.add_special_tokens({"additional_special_tokens": special[1:]})
    ids = {s: tok.convert_tokens_to_ids(s) for s in special}
    torch.manual_seed(0)
    cfg = transformers.WhisperConfig(
        vocab_size=len(tok), num_mel_bins=80, encoder_layers=1, decoder_layers=1,
        encoder_attention_heads=2, decoder_attention_heads=2, d_model=16, encoder_ffn_dim=32,
        decoder_ffn_dim=32, max_target_positions=32, decoder_start_token_id=ids[special[1]],
        eos_token_id=ids[special[0]], pad_token_id=ids[special[0]], bos_token_id=ids[special[0]])
    model = transformers.WhisperForConditionalGeneration(cfg)
    g = model.generation_config
    g._from_model_config = False  # saved as a released Whisper's: read back as it is
    g.lang_to_id = {"<|en|>": ids["<|en|>"]}
    g.task_to_id = {"transcribe": ids["<|transcribe|>"], "translate": ids["<|translate|>"]}
    g.no_timestamps_token_id = ids["<|notimestamps|>"]
    g.is_multilingual, g.max_length = True, 12
    model.save_pretrained(folder)
    transformers.WhisperProcessor(transformers.WhisperFeatureExtractor(feature_size=80), tok
                                  ).save_pretrained(folder)
    return folder


def test_whisper_from_a_local_folder(tmp_path: Path) -> None:
    folder = tiny_whisper(tmp_path / "whisper")
    clip = cut_wav(REAL / "pyannote_sample.wav", tmp_path / "clip.wav", 6.5, 8.3)
    people = tmp_path / "people.csv"
    people.write_text("id,role,name\nA,human,Diane\nB,human,Sheila\nrobot,robot,robot\n")
    (tmp_path / "t.csv").write_text("start,end,speaker,text\n0.18,0.66,Diane,Hello?\n")
    log = tmp_path / "speech.mcap"
    assert main(["record", "import", "-p", str(people), "--blank-video", "16x16@2", "--audio",
                 str(clip), "-t", str(tmp_path / "t.csv"), "-o", str(log)]) == 0
    out = tmp_path / "whispered.mcap"
    assert main(["record", "transcribe", str(log), "--engine", f"whisper:{folder}",
                 "-o", str(out)]) == 0
    done = SessionLog(out)
    assert done.info.extra["transcribed"]["engine"] == "whisper whisper"
    assert len(done.utterances) >= 1  # the two "Hello?"s, found by the VAD
    # Whatever a random model says is kept, with a confidence from its token scores.
    assert all(u.source == "asr" and u.speaker is None and 0 < u.confidence <= 1
               for u in done.utterances)
    assert everything(out) == everything(log)
    assert main(["record", "transcribe", str(log), "--engine", f"whisper:{tmp_path}",
                 "-o", str(out)]) == 2  # a folder without a model: one line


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

    from mhri_replay.inputs.audio import read_audio
    from mhri_replay.logs.writer import SessionWriter

    info = make_log(tmp_path, "video.mcap", seconds=4.0).info
    rng = np.random.default_rng(0)
    blocks = [rng.integers(-3000, 3000, 1600, dtype=np.int16) for _ in range(20)]  # 0.1 s
    t0 = 1_700_000_000_000_000_000
    jitter_ms = [0, 30, -20, 45, 0, 10, -40, 0, 0, 25]  # then a 1 s pause, then 10 blocks
    stamps = [t0 + (k * 100 + j) * 1_000_000 for k, j in enumerate(jitter_ms)] + \
             [t0 + (2000 + k * 100) * 1_000_000 for k in range(10)]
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
