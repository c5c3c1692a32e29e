"""Speech and speakers on real meetings: the standard scores of `record transcribe` on
every real recording with reference speaker turns in tests/data/real, and its speed.

\b
    python bench/bench_asr.py                                  # both real recordings
    python bench/bench_asr.py --engine whisper-small --engine pocketsphinx
    python bench/bench_asr.py --wav x.wav --rttm x.rttm [--stm x.stm] [--offset S] \\
        [--speakers N]

Runs the code of `record transcribe` (``hear``: Silero VAD and the engine, once a
recording; ``attribute``: Resemblyzer's voices and the utterances) on the 30 s
two-speaker pyannote sample and the 19.5 s clip of the four-person AMI meeting IB4002
(tests/data/real/), each as its own meeting, with the number of voices given as "at
most N" (N the reference's speakers in the recording) and estimated (at most 8), then
a summary of the attribution beside the trivial answer, and the cuts of the real clips
on which a voice must not be split.

- VAD: frame-level (10 ms) F1 of the speech segments against the RTTM's turns.
- WER: jiwer's word error rate of all the words in time order against the STM's,
  lower-cased without punctuation. Baseline: pocketsphinx (--engine whisper-base
  --engine pocketsphinx; not by default, it takes 1-2x real time here).
- Diarization, scored by pyannote.metrics: DER with a collar of 0.25 s on either side
  of every reference boundary (md-eval's 0.25; pyannote.metrics' collar=0.5 is the
  whole width), overlapped speech included and excluded, DER with no collar and
  overlap included (the "full" scoring of pyannote 3.1's published 18.8 % on AMI,
  headset mix), and JER (collar 0.25 s). Of the voices (10 ms frames inside the VAD's
  speech) and of the utterances the log gets (their spans, the gaps between words
  missed).
- cpWER (meeteval): each reference speaker's words against each voice's, under the
  best one-to-one mapping, where the recording has a reference transcript (the AMI
  clip has none).
- Attribution ("right"): the share of transcribed speech time (10 ms frames inside an
  utterance, or a voice's frame, and inside a reference turn) whose speaker is right under the best
  one-to-one mapping
  of the utterances' speakers to the RTTM's (Hungarian on the overlap; a frame where
  two people speak is right for either).
- Baselines in the same run: "one voice", every utterance given the most talkative
  voice, scored the same way.
- Speed: wall-clock seconds of the VAD, the engine and the voices, against the audio's
  duration (real time: 1x); the process is pinned to two cores, the engine and torch
  to two threads. Beside it, ``python -c pass`` and a bare MCAP iteration of the
  sample log, timed in the same run (a shared machine: all are upper bounds).
- The AMI clip's offset in the whole meeting's RTTM is not documented: it is found by
  matching the VAD's speech to the RTTM's at every 10 ms from 1000 to 1060 s.

- Cuts (no ASR, the voices' 10 ms frames): one speaker's turns alone, joined (two
  voices given must give one), and a short turn of another inside a dominant speaker's;
  attribution against the cut's labels beside the trivial answer.

What was learnt on what (SpeakerConfig): the cost of a voice (voice_cost 0.7) was
chosen on the cuts of the pyannote sample (the AMI clip and its cuts held out); the
share of the words a voice must hold (min_share 0.1) and the clustering's smallest
voice (min_windows 5) on the AMI clip (the pyannote sample held out: any share up to
0.48 gives it the same voices). Leave-one-clip-out: each setting was chosen on one
clip, so the other clip's figures are its held-out figures; the range each clip
allows is printed in the summary.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
import wave
from pathlib import Path

import click
import numpy as np

from mhri_replay.inputs.microphone import SPEECH_RATE, Audio, resample
from mhri_replay.inputs.vad import Vad
from mhri_replay.recorders.asr import FasterWhisper, load_engine, packaged_whisper
from mhri_replay.recorders.speakers import SpeakerConfig, VoiceEncoder
from mhri_replay.recorders.transcribe import Transcript, attribute, hear

REPO = Path(__file__).resolve().parents[1]
REAL = REPO / "tests" / "data" / "real"
SAMPLE = REPO / "mhri_replay" / "sample_logs" / "task_01.mcap"
BARE = (
    "import sys; from mcap.reader import make_reader\n"
    "with open(sys.argv[1], 'rb') as f: print(sum(1 for _ in make_reader(f).iter_messages()))"
)
FRAME_S = 0.01
THREADS = 2
COLLAR_S = 0.25  # either side of a reference boundary (md-eval's -c 0.25)
PYANNOTE_AMI_DER = 0.188  # pyannote/speaker-diarization-3.1, AMI headset mix, full scoring

Turn = tuple[float, float, str]


def read_wav(path: Path) -> Audio:
    with wave.open(str(path)) as w:
        if w.getsampwidth() != 2:
            raise click.UsageError(f"{path}: 16-bit PCM WAV only")
        pcm = np.frombuffer(w.readframes(w.getnframes()), "<i2").reshape(-1, w.getnchannels())
        rate = w.getframerate()
    return Audio(
        resample(pcm.mean(axis=1).astype(np.float32) / 32768, rate, SPEECH_RATE), SPEECH_RATE, 0
    )


def rttm_turns(path: Path, offset: float = 0.0, duration: float | None = None) -> list[Turn]:
    """(start, end, speaker) of the turns, shifted by -offset and cut to [0, duration]."""
    out = []
    for line in path.read_text().splitlines():
        f = line.split()
        if f and f[0] == "SPEAKER":
            a = float(f[3]) - offset
            b = a + float(f[4])
            if duration is None or (b > 0 and a < duration):
                out.append((max(a, 0.0), b if duration is None else min(b, duration), f[7]))
    return out


def stm_rows(path: Path) -> list[tuple[float, str, str]]:
    """(start, speaker, text) of the STM's segments in time order."""
    rows = [
        line.split(maxsplit=5)
        for line in path.read_text().splitlines()
        if line.strip() and not line.startswith(";;")
    ]
    return sorted((float(r[3]), r[2], r[5]) for r in rows if len(r) > 5)


def normalise(text: str) -> str:
    """Lower case, no punctuation but the apostrophes of words ("didn't")."""
    return " ".join(re.sub(r"[^a-z0-9' ]+", " ", text.lower()).replace(" '", " ").split())


def frames(spans, seconds: float) -> np.ndarray:
    mask = np.zeros(int(np.ceil(seconds / FRAME_S)), bool)  # (frames,)
    for a, b, *_ in spans:
        mask[max(0, int(round(a / FRAME_S))) : max(0, int(round(b / FRAME_S)))] = True
    return mask


def f1(hyp: np.ndarray, ref: np.ndarray) -> float:
    tp = float((hyp & ref).sum())
    return 2 * tp / max(float(hyp.sum() + ref.sum()), 1.0)


def needs(module: str):
    try:
        return __import__(module, fromlist=["_"])
    except ImportError:
        raise click.UsageError(f'the scores need {module}: pip install -e ".[dev]"') from None


def wer(reference: str, hypothesis: str) -> float:
    return needs("jiwer").wer(normalise(reference), normalise(hypothesis))


def annotation(turns: list[Turn]):
    core = needs("pyannote.core")
    out = core.Annotation()
    for k, (a, b, who) in enumerate(turns):
        if b > a:
            out[core.Segment(a, b), k] = who
    return out


def diarization_scores(ref: list[Turn], hyp: list[Turn], seconds: float) -> dict[str, float]:
    """DER (collar 0.25 s, overlap in / out; no collar), JER, by pyannote.metrics, over
    the whole recording."""
    metrics = needs("pyannote.metrics.diarization")
    core = needs("pyannote.core")
    r, h = annotation(ref), annotation(hyp)
    uem = core.Timeline([core.Segment(0, seconds)])
    width = 2 * COLLAR_S  # pyannote.metrics' collar is the whole width around a boundary
    return {
        "DER": metrics.DiarizationErrorRate(collar=width)(r, h, uem=uem),
        "DER no overlap": metrics.DiarizationErrorRate(collar=width, skip_overlap=True)(
            r, h, uem=uem
        ),
        "DER full": metrics.DiarizationErrorRate()(r, h, uem=uem),
        "JER": metrics.JaccardErrorRate(collar=width)(r, h, uem=uem),
    }


def cpwer(reference: list[tuple[float, str, str]], utts: list[tuple[float, str, str]]) -> float:
    """Concatenated minimum-permutation WER (meeteval): per speaker, the words in time
    order; hypothesis speakers mapped one-to-one to the reference's at the lowest WER."""
    wer_ = needs("meeteval.wer")

    def by_speaker(rows):
        out: dict[str, list[str]] = {}
        for _, who, text in sorted(rows):
            out.setdefault(who, []).append(normalise(text))
        return {k: " ".join(w for w in v if w) for k, v in out.items()}

    return float(
        wer_.cp_word_error_rate(
            by_speaker(reference), by_speaker(utts), reference_sort=False, hypothesis_sort=False
        ).error_rate
    )


def attribution(utts: list[Turn], turns: list[Turn], seconds: float) -> tuple[float, float]:
    """(share of transcribed speech time with the right speaker, share of the reference
    speech inside an utterance)."""
    from scipy.optimize import linear_sum_assignment

    n = int(np.ceil(seconds / FRAME_S))
    ref_ids = sorted({s for *_, s in turns})
    hyp_ids = sorted({s for *_, s in utts})
    ref = np.stack([frames([t for t in turns if t[2] == s], seconds)[:n] for s in ref_ids], 1)
    hyp = np.stack([frames([u for u in utts if u[2] == s], seconds)[:n] for s in hyp_ids], 1)
    spoken = ref.any(1) & hyp.any(1)  # (frames,) transcribed speech
    overlap = hyp[spoken].T.astype(float) @ ref[spoken].astype(float)  # (H, R)
    rows, cols = linear_sum_assignment(-overlap)
    right = np.zeros(n, bool)
    for h, r in zip(rows, cols, strict=True):
        right |= hyp[:, h] & ref[:, r]
    return float(right[spoken].sum() / max(spoken.sum(), 1)), float(
        spoken.sum() / max(ref.any(1).sum(), 1)
    )


def find_offset(audio: Audio, rttm: Path, lo: float, hi: float) -> tuple[float, float]:
    """The offset in the RTTM where the VAD's speech matches the turns best, and its F1."""
    speech = frames(Vad().segments(audio.samples), audio.duration_s)
    turns = rttm_turns(rttm)
    whole = frames(turns, max(b for _, b, _ in turns) + audio.duration_s)
    best = max(
        (f1(speech, whole[k : k + len(speech)]), k)
        for k in range(int(lo / FRAME_S), int(hi / FRAME_S))
    )
    return best[1] * FRAME_S, best[0]


def engine_of(spec: str):
    if spec.startswith("whisper-"):
        return FasterWhisper(packaged_whisper(spec), "en", spec, threads=THREADS)
    return load_engine(spec)


def voice_turns(tr: Transcript) -> list[Turn]:
    """The diarization's turns (10 ms frames of speech), named as the utterances are."""
    order = tr.voice_order or list(range(tr.voices))
    return [(a, b, f"S{order.index(k) + 1}") for a, b, k in tr.voice.turns()]


def row(name: str, s: dict[str, float], right: float | None, cp: float | None) -> str:
    cells = [
        f"{s['DER']:6.1%}",
        f"{s['DER no overlap']:6.1%}",
        f"{s['DER full']:6.1%}",
        f"{s['JER']:6.1%}",
        f"{cp:6.1%}" if cp is not None else "     -",
        f"{right:6.1%}" if right is not None else "     -",
    ]
    return f"      {name:<30}" + "  ".join(cells)


RESULTS: list[tuple[str, str, int, float, float, float, float]] = []
"""(clip, count, voices, right, trivial, DER full, real-time factor) of every run."""


def measure(
    engine,
    name: str,
    audio: Audio,
    turns: list[Turn],
    reference: list[tuple[float, str, str]] | None,
    given: int,
    encoder: VoiceEncoder,
) -> None:
    heard = hear(audio, Vad(), engine)
    print(
        f"  {engine.name} on {name}: VAD {heard.vad_s:.2f} s, recognition "
        f"{heard.asr_s:.2f} s for {audio.duration_s:.1f} s of audio"
    )
    if reference is not None:
        hyp = " ".join(w.text for w in heard.words)
        print(f"    WER {wer(' '.join(t for *_, t in reference), hyp):.3f}")
        print(f"    hypothesis: {normalise(hyp)}")
    print(
        f"      {'':<30}{'DER':>6}  {'no ovl':>6}  {'full':>6}  {'JER':>6}  {'cpWER':>6}  "
        f"{'right':>6}   (DER: collar {COLLAR_S} s; full: no collar, overlap in)"
    )
    for count in (given, None):
        tr = attribute(audio, heard, count, encoder=encoder)
        utts = [
            ((u.start_ns - audio.start_ns) / 1e9, (u.end_ns - audio.start_ns) / 1e9, u.speaker)
            for u in tr.utterances
        ]
        texts = [((u.start_ns - audio.start_ns) / 1e9, u.speaker, u.text) for u in tr.utterances]
        right, covered = attribution(utts, turns, audio.duration_s)
        talk = max({s for *_, s in utts}, key=lambda s: sum(b - a for a, b, x in utts if x == s))
        one = [(a, b, talk) for a, b, _ in utts]
        one_right, _ = attribution(one, turns, audio.duration_s)
        cp = cp_one = None
        if reference is not None:
            cp = cpwer(reference, texts)
            cp_one = cpwer(reference, [(t, talk, x) for t, _, x in texts])
        low = sum(c < 0.6 for c in tr.speaker_confidence.values())
        label = f"given: at most {given}" if count else "estimated: at most 8"
        print(
            f"    voices {label}: {tr.voices} found (reference: {given}); speakers "
            f"{tr.speakers_s:.2f} s; the utterances cover {covered:.1%} of the reference "
            f"speech; {low} of {len(utts)} attributions below 0.6"
        )
        frames_right, _ = attribution(voice_turns(tr), turns, audio.duration_s)
        print(
            row(
                "voices (10 ms frames)",
                diarization_scores(turns, voice_turns(tr), audio.duration_s),
                frames_right,
                None,
            )
        )
        print(row("utterances", diarization_scores(turns, utts, audio.duration_s), right, cp))
        print(
            row(
                "one voice (most talkative)",
                diarization_scores(turns, one, audio.duration_s),
                one_right,
                cp_one,
            )
        )
        print(
            f"      attribution {right:.1%} against one voice's {one_right:.1%} "
            f"({(right - one_right) * 100:+.1f} points)"
        )
        total = heard.vad_s + heard.asr_s + tr.speakers_s
        print(
            f"      transcription with speakers: {total:.2f} s for {audio.duration_s:.1f} s: "
            f"{audio.duration_s / total:.2f}x real time"
        )
        RESULTS.append(
            (
                name.split(" (")[0],
                f"at most {given}" if count else "estimated",
                tr.voices,
                right,
                one_right,
                diarization_scores(turns, voice_turns(tr), audio.duration_s)["DER full"],
                audio.duration_s / total,
            )
        )
    print(
        "    the settings chosen elsewhere, moved across the range their clip allowed "
        "(right, count given / estimated):"
    )
    for cost, share, why in (
        (0.54, 0.1, "voice_cost: lowest the pyannote cuts allow"),
        (0.85, 0.1, "voice_cost: highest the pyannote cuts allow"),
        (0.7, 0.08, "min_share: lowest the AMI clip allows"),
        (0.7, 0.3, "min_share: highest the AMI clip allows"),
    ):
        got = []
        for count in (given, None):
            tr = attribute(
                audio,
                heard,
                count,
                cfg=SpeakerConfig(voice_cost=cost, min_share=share),
                encoder=encoder,
            )
            utts = [
                ((u.start_ns - audio.start_ns) / 1e9, (u.end_ns - audio.start_ns) / 1e9, u.speaker)
                for u in tr.utterances
            ]
            got.append(f"{attribution(utts, turns, audio.duration_s)[0]:.1%} ({tr.voices})")
        print(f"      voice_cost {cost}, min_share {share} ({why}): {' / '.join(got)}")
    if "AMI" in name:
        print(
            f"    pyannote.audio 3.1 publishes {PYANNOTE_AMI_DER:.1%} DER on AMI (headset "
            "mix, full scoring: compare with the 'full' column; its test set, whole "
            "meetings)"
        )


def summary() -> None:
    """The attribution of every run beside the trivial answer, the means, and the DER."""
    if not RESULTS:
        return
    print(
        "\nsummary: speaker right for the transcribed speech, beside the trivial answer "
        "(every utterance to the most talkative voice)"
    )
    print(
        f"  {'clip':<22}{'count':<12}{'voices':>6}{'right':>8}{'trivial':>8}{'+points':>8}"
        f"{'DER full':>9}{'speed':>7}"
    )
    for clip, how, k, right, one, der, speed in RESULTS:
        print(
            f"  {clip:<22}{how:<12}{k:>6}{right:>8.1%}{one:>8.1%}{(right - one) * 100:>+8.1f}"
            f"{der:>9.1%}{speed:>6.2f}x"
        )
    for how in ("at most", "estimated"):
        rows = [r for r in RESULTS if r[1].startswith(how)]
        right, one = np.mean([r[3] for r in rows]), np.mean([r[4] for r in rows])
        below = [r[0] for r in rows if r[3] < r[4]]
        print(
            f"  mean, count {'given' if how == 'at most' else how}: {right:.1%} against "
            f"{one:.1%} (+{(right - one) * 100:.1f} points; target +10); below the trivial "
            f"answer: {', '.join(below) or 'none'}"
        )
    print(
        f"  DER full (no collar, overlap in) is the column to read beside pyannote.audio "
        f"3.1's published {PYANNOTE_AMI_DER:.1%} on AMI (headset mix, whole test meetings)"
    )


# The cuts: (seconds of speaker90 alone, of speaker91 alone) of the pyannote sample and
# (MIO091, FIE038) of the AMI clip, from their RTTMs.
PY_ALONE = {
    "A": [(6.69, 7.12), (8.35, 9.92), (11.03, 14.49), (18.59, 21.49), (28.5, 30.0)],
    "B": [(7.55, 8.32), (14.70, 17.92), (21.78, 27.85)],
}
AMI_ALONE = {
    "M": [(0.0, 2.33), (6.75, 10.59), (12.33, 14.38)],
    "F": [(15.33, 16.86), (17.16, 18.58)],
}


def cuts(encoder: VoiceEncoder) -> None:
    """Conversations cut from the real clips, labelled by construction: one speaker alone
    must stay one voice with two or three given; a short turn of another inside a
    dominant speaker's is found or left (never below the trivial answer)."""
    from scipy.optimize import linear_sum_assignment

    from mhri_replay.recorders.speakers import voices

    py, ami = (
        read_wav(REAL / "pyannote_sample.wav"),
        read_wav(REAL / "ami_meeting" / "IB4002_clip.wav"),
    )

    def parts(audio, spans, who):
        return [(audio, a, b, who) for a, b in spans]

    a, b = parts(py, PY_ALONE["A"], "A"), parts(py, PY_ALONE["B"], "B")
    m, f = parts(ami, AMI_ALONE["M"], "M"), parts(ami, AMI_ALONE["F"], "F")
    cases = [
        ("pyannote: speaker90 alone", a, 2, "chose voice_cost"),
        ("pyannote: speaker91 alone", b, 2, "chose voice_cost"),
        (
            "pyannote: 90, 2 s of 91 inside",
            a[:3] + [(py, 15.0, 17.0, "B")] + a[3:],
            2,
            "chose voice_cost",
        ),
        (
            "pyannote: 91, 1.5 s of 90 inside",
            b[:2] + [(py, 11.5, 13.0, "A")] + b[2:],
            2,
            "chose voice_cost",
        ),
        ("AMI: MIO091 alone", m, 3, "held out"),
        ("AMI: MIO091, then FIE038 2.9 s", m + f, 3, "held out"),
    ]
    print("\ncuts of the real clips (the voices' 10 ms frames; no ASR):")
    for name, pieces, given, role in cases:
        xs, lab = [], []
        for audio, s, e, who in pieces:
            x = audio.samples[int(s * SPEECH_RATE) : int(e * SPEECH_RATE)]
            xs += [x, np.zeros(SPEECH_RATE // 10, np.float32)]
            lab += [who] * (len(x) // 160) + [""] * 10
        x = np.concatenate(xs)
        speech = Vad().segments(x)
        ids = sorted(set(lab) - {""})
        ref = np.array([ids.index(w) if w else -1 for w in lab])
        inside = frames(speech, len(lab) * FRAME_S)[: len(lab)] & (ref >= 0)
        for count in (given, None):
            v = voices(x, speech, count, encoder=encoder)
            hyp = np.array([v.label_at((i + 0.5) * FRAME_S) for i in range(len(lab))])
            both = np.zeros((v.count, len(ids)))
            np.add.at(both, (hyp[inside], ref[inside]), 1)
            rows, cols = linear_sum_assignment(-both)
            right = both[rows, cols].sum() / inside.sum()
            one = np.bincount(ref[inside]).max() / inside.sum()
            print(
                f"  {name:<34}{'at most ' + str(given) if count else 'estimated':<12}"
                f"{len(ids)} in the cut, {v.count} found: right {right:6.1%}, trivial "
                f"{one:6.1%} ({role})"
            )


def process_times() -> str:
    out = []
    for label, cmd in (
        ("python -c pass", [sys.executable, "-c", "pass"]),
        ("bare mcap iteration of task_01", [sys.executable, "-c", BARE, str(SAMPLE)]),
    ):
        t = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        out.append(f"{label} {time.perf_counter() - t:.2f} s")
    return "; ".join(out)


@click.command()
@click.option("--wav", type=click.Path(exists=True, path_type=Path))
@click.option("--rttm", type=click.Path(exists=True, path_type=Path))
@click.option("--stm", type=click.Path(exists=True, path_type=Path))
@click.option("--offset", type=float, default=0.0, help="Seconds of the WAV's start in the RTTM.")
@click.option("--speakers", type=int, help="The count given [default: the RTTM's in the WAV].")
@click.option(
    "--engine",
    "engines",
    multiple=True,
    help="Engines to measure [default: whisper-base; pocketsphinx is the WER\x27s baseline].",
)
def main(
    wav: Path | None,
    rttm: Path | None,
    stm: Path | None,
    offset: float,
    speakers: int | None,
    engines: tuple[str, ...],
) -> None:
    import torch

    if hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) > THREADS:
        os.sched_setaffinity(0, sorted(os.sched_getaffinity(0))[:THREADS])
    torch.set_num_threads(THREADS)
    print(
        f"load average {os.getloadavg()[0]:.1f} on {len(os.sched_getaffinity(0))} cores "
        f"(a shared machine: timings are upper bounds); {process_times()}"
    )
    engines = engines or ("whisper-base",)
    if wav:
        if rttm is None:
            raise click.UsageError("--wav needs --rttm")
        cases = [(wav.name, wav, rttm, stm, offset)]
    else:
        ami = REAL / "ami_meeting"
        clip = read_wav(ami / "IB4002_clip.wav")
        at, score = find_offset(clip, ami / "IB4002_full_meeting.rttm", 1000, 1060)
        print(
            f"IB4002 clip: the VAD's speech matches the meeting's RTTM best at {at:.2f} s "
            f"(F1 {score:.3f})"
        )
        cases = [
            (
                "pyannote_sample (voice_cost chosen on its cuts)",
                REAL / "pyannote_sample.wav",
                REAL / "pyannote_sample.rttm",
                REAL / "pyannote_sample.stm",
                0.0,
            ),
            (
                "AMI IB4002 clip (4 people; min_windows, min_share chosen on it)",
                ami / "IB4002_clip.wav",
                ami / "IB4002_full_meeting.rttm",
                None,
                at,
            ),
        ]
    t = time.perf_counter()
    encoder = VoiceEncoder()
    print(f"speaker encoder loaded in {time.perf_counter() - t:.2f} s")
    for name, w, r, s, off in cases:
        audio = read_wav(w)
        turns = rttm_turns(r, off, audio.duration_s)
        given = speakers or len({t[2] for t in turns})
        speech = frames(Vad().segments(audio.samples), audio.duration_s)
        print(
            f"\n{name}: {audio.duration_s:.1f} s, {given} speakers in the reference; "
            f"VAD F1 {f1(speech, frames(turns, audio.duration_s)):.3f}"
            + ("; no reference transcript (no WER, no cpWER)" if s is None else "")
        )
        for spec in engines:
            t = time.perf_counter()
            engine = engine_of(spec)
            print(f"  {spec} loaded in {time.perf_counter() - t:.1f} s")
            measure(engine, name, audio, turns, stm_rows(s) if s else None, given, encoder)
    summary()
    if not wav:
        cuts(encoder)


if __name__ == "__main__":
    main()
