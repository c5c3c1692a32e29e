"""Who spoke: each stretch of transcribed speech gets a speaker and a confidence.

By voice (a diarization): Resemblyzer's speaker encoder (a 3-layer LSTM, its weights
``pretrained.pt`` inside the wheel, loaded with ``weights_only``) embeds 1.5 s windows
every 0.25 s inside the VAD's speech. Agglomerative clustering of the windows (average
linkage on their cosine distance) proposes 1, 2, ... voices, up to the count given
(``--speakers N`` is "at most N") or ``most``; each proposal is refined to a fixed point,
and a voice the transcript barely hears (fewer than ``min_share`` of the words) is no
voice: its windows join the nearest voice (an overlap of two or three people, which
Whisper writes as one stretched word of the loudest, forms a voice of its own). A
proposal with more voices is taken only while each new voice earns its cost: it raises
the windows' summed cosine similarity to their voice by ``voice_cost`` (a penalised
count, as BIC is: one voice unless the audio says otherwise). A cluster of a few
windows is no voice, nor one whose centroid is the mix of two others' (overlapped
speech of two people lies between their voices). Then every 10 ms frame of speech is
re-segmented from the mean similarity of the windows that cover it, and its posterior
over the voices is a softmax of that.

By face: where the log has face tracks (assigned to participants), each participant's
mouth motion (``inputs.session.mouth_motion`` on the tracked head crops, the mouth
region's change beyond the upper face's) while the span is speech, above their mouth
at rest (a low percentile of their motion over the log): the one whose mouth moves
most speaks.

Both: the voices are mapped one-to-one to the participants whose mouths move while
they speak (the assignment with the most face evidence), and each span's posterior is
the product of its voice and face posteriors. Without face tracks, the voices are new
participants S1..SN. The confidence is the chosen speaker's posterior.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mhri_replay.core.errors import InputError
from mhri_replay.inputs.microphone import SPEECH_RATE

Span = tuple[float, float]  # (start, end) seconds into the recording
HINT = "pip install resemblyzer librosa (they come with mhri-replay)"
N_FFT, HOP = 400, 160  # Resemblyzer's 25 ms frames every 10 ms at 16 kHz
BATCH = 256  # windows embedded at once
# Windows clustered at most (their affinity matrix: 72 MB); a longer recording's windows
# are clustered at an even stride and the rest join the nearest voice.
MAX_CLUSTERED = 3000
MAX_LEVELS = 20  # the clustering looks for N voices among at most 20 N clusters


@dataclass(frozen=True)
class SpeakerConfig:
    window_s: float = 1.5
    """Seconds of speech an embedding reads (Resemblyzer's partials are 1.6 s)."""
    hop_s: float = 0.25
    """Seconds between windows: the resolution of a change of speaker."""
    most: int = 8
    """The most voices found where no count is given."""
    voice_cost: float = 0.7
    """What a voice must earn: the summed cosine similarity of the windows (at the
    default hop; scaled by 0.25 / hop) to their voice must rise by this much for each
    voice added. Chosen on cuts of the pyannote sample (tests/data/real), the AMI clip
    held out: one speaker's 10 s alone stayed one voice (their splits raised it by
    0.46-0.53) and a 2 s turn of the other in 9.9 s of the first was found (0.86);
    0.7 is the middle."""
    min_share: float = 0.1
    """A voice holding fewer than this share of the words (of the windows where no
    words are given) is no voice: its windows join the nearest one. Chosen on the AMI
    clip (its three-person overlap forms a voice of 3 words in 47, a person's holds 15),
    the pyannote sample held out (36 and 39 words of 75: any share up to 0.48 is the
    same there)."""
    min_windows: int = 5
    """A cluster of fewer windows (1.25 s of speech at the default hop) is no voice of
    its own: its windows join the nearest voice (a cough, a laugh, a short overlap).
    Chosen on the AMI clip of tests/data/real (5 against 2 or 3), the pyannote sample
    held out."""
    sharpness: float = 10.0
    """Softmax scale of the cosine similarity to the voices' centroids."""
    low_confidence: float = 0.6
    """An attribution below this is flagged in the replay."""

    def __post_init__(self) -> None:
        if not 0.5 <= self.window_s <= 10 or not 0.05 <= self.hop_s <= self.window_s:
            raise InputError(
                f"speaker windows of {self.window_s} s every {self.hop_s} s",
                "SpeakerConfig",
                "windows of 0.5-10 s, a hop up to a window",
            )
        if (
            not 0 <= self.min_share < 1
            or self.voice_cost < 0
            or self.min_windows < 1
            or self.most < 1
        ):
            raise InputError(
                f"speaker clustering min_share={self.min_share}, voice_cost="
                f"{self.voice_cost}, min_windows={self.min_windows}, most="
                f"{self.most}",
                "SpeakerConfig",
                "a share in [0, 1), a cost >= 0, at least one window and voice",
            )


@dataclass(frozen=True)
class Voices:
    """Who speaks when: 10 ms frames of the speech (their centres) and each one's voice
    posterior, re-segmented from the windows that cover it."""

    centres_s: np.ndarray  # (F,) float
    posterior: np.ndarray  # (F, K) float, rows sum to 1

    @property
    def count(self) -> int:
        return self.posterior.shape[1]

    def of(self, a: float, b: float) -> np.ndarray:
        """(K,) the voice posterior of [a, b]: the mean of its frames' (the nearest one's
        for a span with no speech frame)."""
        if not len(self.centres_s):
            return np.ones(max(self.count, 1)) / max(self.count, 1)
        inside = (self.centres_s >= a) & (self.centres_s <= b)
        if not inside.any():
            inside = (
                np.abs(self.centres_s - (a + b) / 2) == np.abs(self.centres_s - (a + b) / 2).min()
            )
        p = self.posterior[inside].mean(0)
        return p / p.sum()

    def label_at(self, t: float) -> int:
        return int(self.posterior[np.abs(self.centres_s - t).argmin()].argmax())

    def turns(self) -> list[tuple[float, float, int]]:
        """(start, end, voice) of the runs of frames with the same most likely voice."""
        if not len(self.centres_s):
            return []
        lab = self.posterior.argmax(1)
        out: list[tuple[float, float, int]] = []
        for t, k in zip(self.centres_s, lab, strict=True):
            a, b = t - FRAME_S / 2, t + FRAME_S / 2
            if out and out[-1][2] == k and a - out[-1][1] < FRAME_S / 2:
                out[-1] = (out[-1][0], b, int(k))
            else:
                out.append((a, b, int(k)))
        return out


FRAME_S = 0.01  # the re-segmentation's frames


class VoiceEncoder:
    """Resemblyzer's encoder on the CPU, loaded once: its layers as its VoiceEncoder has
    them, the wheel's ``pretrained.pt`` read as tensors only, and its input (40 mel bands
    of 25 ms frames every 10 ms, librosa's filters on a centred STFT) computed here: the
    same numbers as ``resemblyzer.wav_to_mel_spectrogram`` within 1e-6, without the
    seconds librosa's own STFT takes to compile on its first call."""

    def __init__(self) -> None:
        from importlib.util import find_spec

        spec = find_spec("resemblyzer")
        weights = (
            Path(next(iter(spec.submodule_search_locations or ()), "")) / "pretrained.pt"
            if spec
            else None
        )
        try:
            import librosa
        except ImportError:
            weights = None
        if weights is None or not weights.is_file():
            raise InputError(
                "speaker attribution needs resemblyzer (its encoder's weights) and librosa",
                "--speakers",
                HINT,
            )
        import torch

        self._torch = torch
        self._bands = librosa.filters.mel(sr=SPEECH_RATE, n_fft=N_FFT, n_mels=40).T  # (201, 40)
        self._lstm = torch.nn.LSTM(40, 256, 3, batch_first=True)
        self._linear = torch.nn.Linear(256, 256)
        state = torch.load(str(weights), map_location="cpu", weights_only=True)["model_state"]
        for name, module in (("lstm", self._lstm), ("linear", self._linear)):
            module.load_state_dict(
                {k.split(".", 1)[1]: v for k, v in state.items() if k.startswith(name + ".")}
            )
            module.eval()

    def mel(self, x: np.ndarray) -> np.ndarray:
        """(N,) float32 at 16 kHz -> (frames, 40) mel power, as Resemblyzer computes it."""
        x = np.pad(x, N_FFT // 2)  # centred frames, zero padded (librosa's default)
        frames = np.lib.stride_tricks.sliding_window_view(x, N_FFT)[::HOP]  # (F, 400)
        window = np.hanning(N_FFT + 1)[:-1]  # periodic Hann
        power = np.abs(np.fft.rfft(frames * window, axis=1)) ** 2  # (F, 201)
        return (power @ self._bands).astype(np.float32)

    def embed(self, chunks: list[np.ndarray]) -> np.ndarray:
        """Equal-length (N,) float32 chunks at 16 kHz -> (W, 256) unit embeddings, BATCH
        windows at a time (a batch's mels: 6 MB)."""
        torch = self._torch
        out = [np.zeros((0, 256), np.float32)]
        for k in range(0, len(chunks), BATCH):
            mels = torch.from_numpy(np.stack([self.mel(c) for c in chunks[k : k + BATCH]]))
            with torch.inference_mode():  # mels: (B, frames, 40)
                _, (hidden, _) = self._lstm(mels)  # hidden: (layers, B, 256)
                e = torch.relu(self._linear(hidden[-1]))  # (B, 256)
                out.append(torch.nn.functional.normalize(e, dim=1).numpy())
        return np.concatenate(out)


def windows(speech: list[Span], cfg: SpeakerConfig) -> list[Span]:
    """Windows over the speech: every hop inside each segment, the last at its end; a
    segment shorter than a window gets one, centred on it."""
    out = []
    for a, b in speech:
        if b - a <= cfg.window_s:
            c = (a + b) / 2
            out.append((c - cfg.window_s / 2, c + cfg.window_s / 2))
            continue
        starts = np.arange(a, b - cfg.window_s + 1e-9, cfg.hop_s)
        out += [(s, s + cfg.window_s) for s in starts]
        if b - (starts[-1] + cfg.window_s) > cfg.hop_s / 2:
            out.append((b - cfg.window_s, b))
    return out


def nearest(sorted_t: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(len(t),) the index of the value of ``sorted_t`` (ascending) nearest each of t."""
    i = np.clip(np.searchsorted(sorted_t, t), 1, max(len(sorted_t) - 1, 1))
    left = np.abs(t - sorted_t[i - 1]) <= np.abs(sorted_t[np.minimum(i, len(sorted_t) - 1)] - t)
    return np.where(left, i - 1, np.minimum(i, len(sorted_t) - 1))


def unit(x: np.ndarray) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-12)


def mixes(cent: np.ndarray) -> tuple[int, float]:
    """The centroid best explained as the mix of two others, and by how much: its cosine
    to their normalised sum beyond its cosine to the nearer of the two (-1: none). All
    triples at once: (K, K, K) cosines, K the centroids."""
    k = len(cent)
    if k < 3:
        return -1, 0.0
    a, b = np.triu_indices(k, 1)  # the pairs
    mix = cent @ unit(cent[a] + cent[b]).T  # (K, pairs) cosine to each pair's mix
    sim = cent @ cent.T
    margin = mix - np.maximum(sim[:, a], sim[:, b])
    margin[(np.arange(k)[:, None] == a) | (np.arange(k)[:, None] == b)] = -np.inf
    c, p = np.unravel_index(int(np.argmax(margin)), margin.shape)
    m = float(margin[c, p])
    return (int(c), m) if m > 0 else (-1, 0.0)


def voice_centroids(emb: np.ndarray, labels: np.ndarray, min_windows: int) -> list[np.ndarray]:
    """The centroids of the clusters that are voices: those of ``min_windows`` windows or
    more (at least the largest one), less any that is the mix of two others (overlapped
    speech of two voices lies between theirs), largest first."""
    ids, sizes = np.unique(labels, return_counts=True)
    big = [i for i, n in zip(ids, sizes, strict=True) if n >= min_windows] or [ids[sizes.argmax()]]
    big.sort(key=lambda i: -int((labels == i).sum()))
    cent = [unit(emb[labels == i].mean(0)) for i in big]
    while len(cent) > 2:
        c, _ = mixes(np.stack(cent))
        if c < 0:
            break
        cent.pop(c)
    return cent


def refine(emb: np.ndarray, cent: np.ndarray) -> np.ndarray:
    """Labels and centroids to a fixed point (at most 5 rounds), every voice kept."""
    k = len(cent)
    for _ in range(5):
        labels = (emb @ cent.T).argmax(1)
        if len(set(labels.tolist())) < k:
            break
        new = unit(np.stack([emb[labels == j].mean(0) for j in range(k)]))
        if np.allclose(new, cent):
            break
        cent = new
    return cent


def heard(emb: np.ndarray, cent: np.ndarray, said: np.ndarray | None) -> np.ndarray:
    """(K,) how much of the transcript each voice holds: the words whose nearest window
    is nearest that voice (``said``: each word's window), or the windows (None)."""
    labels = (emb @ cent.T).argmax(1)
    return np.bincount(labels if said is None else labels[said], minlength=len(cent))


def audible(
    emb: np.ndarray, cent: np.ndarray, said: np.ndarray | None, min_share: float
) -> np.ndarray:
    """The voices less any the transcript barely hears (below ``min_share`` of it), the
    quietest first, the rest refined after each."""
    while len(cent) > 1:
        share = heard(emb, cent, said)
        j = int(share.argmin())
        if share[j] >= min_share * max(share.sum(), 1):
            break
        cent = refine(emb, np.delete(cent, j, 0))
    return cent


def proposal(
    emb: np.ndarray,
    tree: np.ndarray,
    count: int,
    cfg: SpeakerConfig,
    levels: dict[int, list[np.ndarray]],
) -> list[np.ndarray]:
    """The centroids of the first level of the tree with ``count`` voices (small
    clusters and mixes of two voices being none, ``voice_centroids``), or of the most
    found among its first MAX_LEVELS * count levels. ``levels``: the voices of the
    levels seen so far (the cuts for count + 1 go through the same levels)."""
    from scipy.cluster.hierarchy import fcluster

    best: list[np.ndarray] = []
    for m in range(count, min(len(emb), MAX_LEVELS * count) + 1):  # deeper: too small
        if m not in levels:
            labels = fcluster(tree, m, "maxclust")
            big = int((np.bincount(labels) >= cfg.min_windows).sum())
            if big <= len(best):  # the mix test only removes: this level cannot do better
                continue
            levels[m] = voice_centroids(emb, labels, cfg.min_windows)
        if len(levels[m]) > len(best):
            best = levels[m]
        if len(best) >= count:
            break
    return best[:count]


def cluster(
    emb: np.ndarray, count: int | None, cfg: SpeakerConfig, said: np.ndarray | None = None
) -> np.ndarray:
    """(W, D) unit embeddings -> (K, D) unit centroids of at most ``count`` voices (None:
    ``cfg.most``): agglomerative clustering (average linkage on the cosine distance) cut
    at 1, 2, ... voices, each cut refined and rid of the voices the transcript barely
    hears (``audible``; ``said``: each word's window), the cut with more voices taken
    while each added voice raises the windows' summed similarity to their voice by
    ``cfg.voice_cost`` (at a hop of 0.25 s). The tree is built on at most
    MAX_CLUSTERED windows at an even stride."""
    best = unit(emb.mean(0, keepdims=True))
    score = float((emb @ best[0]).sum())
    top = min(count or cfg.most, len(emb))
    if top < 2:
        return best
    from scipy.cluster.hierarchy import linkage

    stride = -(-len(emb) // MAX_CLUSTERED)
    tree = linkage(emb[::stride], "average", metric="cosine")
    cost = cfg.voice_cost * 0.25 / cfg.hop_s
    stale, levels = 0, {}
    for k in range(2, top + 1):
        cent = proposal(emb[::stride], tree, k, cfg, levels)
        if len(cent) < k:
            break  # no deeper cut has k voices
        cent = audible(emb, refine(emb, np.stack(cent)), said, cfg.min_share)
        if len(cent) <= len(best):
            stale += 1  # the new voice was barely heard: one more cut, then stop
            if stale == 2:
                break
            continue
        gain = float((emb @ cent.T).max(1).sum()) - score
        if gain < cost * (len(cent) - len(best)):
            break
        best, score, stale = cent, score + gain, 0
    return best


def resegment(
    spans: list[Span], sim: np.ndarray, speech: list[Span]
) -> tuple[np.ndarray, np.ndarray]:
    """Frames of FRAME_S inside the speech, each with the mean similarity to the voices of
    the windows that cover it (the nearest window's where none does): (F,) centres and
    (F, K) similarities. A boundary moves to where the covering windows change their mind,
    not to the nearest window's centre."""
    centres = np.concatenate(
        [np.arange(a + FRAME_S / 2, b, FRAME_S) for a, b in speech] or [np.zeros(0)]
    )
    starts = np.array([a for a, _ in spans])
    ends = np.array([b for _, b in spans])
    acc = np.zeros((len(centres), sim.shape[1]))
    cnt = np.zeros(len(centres))
    # windows are in time order: each covers a contiguous run of frames
    lo = np.searchsorted(centres, starts)
    hi = np.searchsorted(centres, ends)
    for i, j, s in zip(lo, hi, sim, strict=True):
        acc[i:j] += s
        cnt[i:j] += 1
    none = cnt == 0
    if none.any():
        mid = (starts + ends) / 2
        near = np.abs(centres[none, None] - mid[None]).argmin(1)
        acc[none], cnt[none] = sim[near], 1
    return centres, acc / cnt[:, None]


def voices(
    samples: np.ndarray,
    speech: list[Span],
    count: int | None = None,
    cfg: SpeakerConfig | None = None,
    encoder: VoiceEncoder | None = None,
    words: list[Span] | None = None,
) -> Voices:
    """The voices in (N,) float32 16 kHz audio: at most ``count`` of them (None: at
    most ``cfg.most``), as many as earn their cost. ``words``: the transcript's words,
    whose share a voice must hold (None: the windows')."""
    cfg = cfg or SpeakerConfig()
    spans = windows(speech, cfg)
    if not spans:
        return Voices(np.zeros(0), np.zeros((0, 1)))
    n = round(cfg.window_s * SPEECH_RATE)
    chunks = []
    for a, _ in spans:
        s = max(0, round(a * SPEECH_RATE))
        c = samples[s : s + n]
        chunks.append(np.pad(c, (0, n - len(c))).astype(np.float32))
    emb = (encoder or VoiceEncoder()).embed(chunks)  # (W, 256)
    said = None
    if words:  # each word's window: the one whose centre is nearest the word's
        said = nearest(
            np.array([(a + b) / 2 for a, b in spans]), np.array([(a + b) / 2 for a, b in words])
        )
    cent = refine(emb, cluster(emb, count, cfg, said))  # (K, 256)
    centres, sim = resegment(spans, emb @ cent.T, speech)  # (F,), (F, K)
    logits = cfg.sharpness * sim
    post = np.exp(logits - logits.max(1, keepdims=True))
    return Voices(centres, post / post.sum(1, keepdims=True))


def fuse(
    voice: list[np.ndarray], face: list[np.ndarray | None], durations: list[float]
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Voices mapped to the participants of the face evidence, and each span's posterior
    over those participants. ``voice``: (K,) a span; ``face``: (P,) a span (None: not
    seen). Returns (K,) the participant of each voice (-1: none) and (P,) posteriors."""
    from scipy.optimize import linear_sum_assignment

    k = len(voice[0])
    p = next(len(f) for f in face if f is not None)
    evidence = np.zeros((k, p))  # how much each voice's speech moves each one's mouth
    for v, f, d in zip(voice, face, durations, strict=True):
        if f is not None:
            evidence += d * np.outer(v, f)
    rows, cols = linear_sum_assignment(-evidence)
    mapping = -np.ones(k, int)
    mapping[rows] = cols
    out = []
    for v, f in zip(voice, face, strict=True):
        pv = np.full(p, 1e-3)  # a participant without a voice of their own
        for j, q in enumerate(mapping):
            if q >= 0:
                pv[q] = v[j]
        post = pv * (f if f is not None else 1.0)
        out.append(post / post.sum())
    return mapping, out


# -- by face: whose mouth moves -----------------------------------------------------------

CROP = 32  # px side of the head crops the mouth motion is read from
FACE_SHARPNESS = 20.0  # softmax scale of the mouth motion above each one's rest
# A participant's mouth at rest: this percentile of their motion over the log (not the
# median, which is speech for one who talks more than half the time).
REST_PERCENTILE = 10


@dataclass(frozen=True)
class Mouths:
    """Each tracked participant's mouth motion over the log: (T,) times (ns) and (T,)
    motion in [0, 1] (``inputs.session.mouth_motion`` between a track's frames)."""

    series: dict[str, tuple[np.ndarray, np.ndarray]]

    def posterior(self, a_ns: int, b_ns: int, people: list[str]) -> np.ndarray | None:
        """(P,) over ``people``: whose mouth moves most in [a, b] beyond its rest;
        None where no one's face is seen then."""
        score = np.full(len(people), -np.inf)
        for i, p in enumerate(people):
            if p not in self.series:
                continue
            t, m = self.series[p]
            inside = (t >= a_ns) & (t <= b_ns)
            if inside.any():
                score[i] = m[inside].mean() - np.percentile(m, REST_PERCENTILE)
        if not np.isfinite(score).any():
            return None
        e = np.exp(FACE_SHARPNESS * (score - score[np.isfinite(score)].max()))  # 0 unseen
        e = np.where(np.isfinite(score), e, 0.0) + 1e-3
        return e / e.sum()


def mouths(log) -> Mouths:
    """The mouth motion of every participant a face track is assigned to, over all the
    cameras with tracks (``log``: a SessionLog)."""
    import cv2

    from mhri_replay.inputs.session import FACE_TO_HEAD, head_patch, mouth_motion

    series: dict[str, list[tuple[int, float]]] = {}
    for camera in log.face_cameras:
        boxes = {t: b for _, t, b in log.faces([camera])}
        last: dict[tuple[str, int], np.ndarray] = {}  # (participant, track) -> crop
        for frame in log.frames([camera]):
            faces = [b for b in boxes.get(frame.t_ns, ()) if b.participant]
            if not faces:
                continue
            img = cv2.imdecode(np.frombuffer(frame.data, np.uint8), cv2.IMREAD_GRAYSCALE)
            if img is None:
                continue
            seen = {}
            for b in faces:
                patch = head_patch(img, (*b.center, max(1.0, FACE_TO_HEAD * max(b.w, b.h) / 2)))
                if patch is None:
                    continue
                crop = cv2.resize(patch, (CROP, CROP), interpolation=cv2.INTER_AREA)
                key = (b.participant, b.track)
                if key in last:
                    pair = np.stack([last[key], crop])[None, None]  # (1, 1, 2, c, c)
                    series.setdefault(b.participant, []).append(
                        (frame.t_ns, float(mouth_motion(pair)[0]))
                    )
                seen[key] = crop
            last = seen
    return Mouths(
        {
            p: (np.array([t for t, _ in v], np.int64), np.array([m for _, m in v]))
            for p, v in series.items()
        }
    )
