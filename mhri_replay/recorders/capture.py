"""Record live from two cameras (and a microphone).

\b
Examples:
  mhri-replay record capture --scene 0 --eye 1 --mic default -o session.mcap
  mhri-replay record capture --scene rtsp://127.0.0.1:8554/scene --eye 1 -o s.mcap
  mhri-replay record capture --scene scene.mp4 --eye eye.mp4 --mic mic.wav -o s.mcap
  mhri-replay record capture --scene synthetic:640x480@30 --eye synthetic:640x480@30 \\
      --duration 60 -o test.mcap

\b
A camera is an OpenCV device number, a stream URL, a video file (played at its own
rate, as if live) or synthetic:WxH@FPS (generated frames). The microphone is a
sounddevice input (a device number or "default"; pip install sounddevice) or a WAV
file played as if live. Every frame is stamped on one monotonic clock when it is
read, JPEG-encoded by its camera's thread and handed to one writer thread through
a bounded queue; a frame that finds the queue full, or that a camera skipped
(a gap of more than 1.5 frame periods: a file or generated source lets its
reader fall behind by 4 frames, as a camera driver's buffers do), counts as dropped. The counts are
shown
live and logged on /capture/stats once a second.

\b
Ctrl-C (or SIGTERM) stops the capture and finishes the log. Chunks are closed every
0.8 s and written unbuffered, so a recorder that is killed loses at most its last
chunk: `mhri-replay recover` gets back the rest. The log has a transcript topic
with no utterances yet, and two placeholder participants, A and B: `record faces`
assigns face tracks to them, and `record transcribe` keeps only those seen and adds
the voices it hears (S1..SN), so the log ends with the people it found.
"""

from __future__ import annotations

import heapq
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import click

from mhri_replay.core.constants import (
    CAMERA_TOPICS,
    ROBOT_ID,
    ROLE_HUMAN,
    ROLE_ROBOT,
    SCENARIO_CASUAL,
    SCENARIOS,
)
from mhri_replay.core.errors import InputError, OutputError
from mhri_replay.core.limits import MAX_FPS, MAX_SESSION_S, finite_in
from mhri_replay.core.outputs import check_output, no_space
from mhri_replay.logs.format import Camera, Participant, SessionInfo

CHUNK_SECONDS = 0.8  # with the reorder hold-back, a kill loses about a second at most
REORDER_NS = 100_000_000  # frames of two cameras meet in the writer at most this far apart
GAP_PERIODS = 1.5  # a gap longer than this many frame periods means frames were skipped
STATS_NS = 1_000_000_000
DRIVER_BUFFER_FRAMES = 4  # a paced source holds this many frames for a late reader, as V4L2 does
AUDIO_BLOCK_S = 0.1


class Clock:
    """One monotonic clock for every source, reported as ns since the Unix epoch."""

    def __init__(self) -> None:
        self._epoch = time.time_ns()
        self._mono = time.monotonic_ns()

    def now_ns(self) -> int:
        return self._epoch + time.monotonic_ns() - self._mono


@dataclass(frozen=True)
class CaptureConfig:
    scene: str
    eye: str
    out: Path
    mic: str | None = None
    size: tuple[int, int] | None = None  # re-encode to (width, height); None keeps the source's
    fps: float = 30.0
    """Rate asked of camera devices; files and synthetic sources run at their own."""
    quality: int = 80
    queue_frames: int = 120
    """Writer queue: two seconds of two 30 fps cameras before frames are dropped."""
    duration_s: float | None = None
    session_id: str | None = None
    scenario: str = SCENARIO_CASUAL
    participants: tuple[Participant, ...] = (
        Participant(ROBOT_ID, ROLE_ROBOT, "robot"),
        Participant("A", ROLE_HUMAN, "A"),
        Participant("B", ROLE_HUMAN, "B"),
    )

    def __post_init__(self) -> None:
        if not finite_in(self.fps, 1e-3, MAX_FPS):
            raise InputError(
                f"frame rate {self.fps} is out of range", "--fps", f"give (0, {MAX_FPS:.0f}]"
            )
        if not 10 <= self.quality <= 100:
            raise InputError(
                f"JPEG quality {self.quality} is out of range", "--quality", "give 10-100"
            )
        if self.queue_frames < 2:
            raise InputError("the queue must hold at least 2 frames", "--queue")
        if self.queue_frames > 100_000:
            raise InputError(
                f"a queue of {self.queue_frames} frames is too long",
                "--queue",
                "give at most 100000",
            )
        if self.duration_s is not None and not finite_in(self.duration_s, 1e-3, MAX_SESSION_S):
            raise InputError(
                f"duration {self.duration_s} is out of range",
                "--duration",
                f"give seconds in (0, {MAX_SESSION_S}]",
            )
        if self.scenario not in SCENARIOS:
            raise InputError(f"scenario '{self.scenario}' is not one of {SCENARIOS}", "--scenario")


@dataclass
class CaptureStats:
    captured: dict[str, int] = field(default_factory=lambda: dict.fromkeys(CAMERA_TOPICS, 0))
    dropped: dict[str, int] = field(default_factory=lambda: dict.fromkeys(CAMERA_TOPICS, 0))
    written: int = 0
    audio_blocks: int = 0
    seconds: float = 0.0
    stopped_by: str = ""

    def line(self) -> str:
        cams = "  ".join(
            f"{c} {self.captured[c]} ({self.dropped[c]} dropped)" for c in self.captured
        )
        return f"{self.seconds:7.1f} s  {cams}"


class Source:
    """A camera: ``read()`` blocks until the next frame and returns it, or None at its end."""

    def __init__(self, spec: str, fps: float, size: tuple[int, int] | None):
        import cv2

        self.spec = spec
        self._cap = None
        self._make: Callable[[int], Any] | None = None
        self.paced = True  # files and generated frames are released at their rate
        if spec.startswith("synthetic:"):
            w, h, self.fps = _parse_synthetic(spec)
            self.size = (w, h)
            self._make = synthetic_pattern(w, h)
        else:
            target: int | str = int(spec) if spec.isdigit() else spec
            if isinstance(target, str) and "://" not in target and not Path(target).exists():
                raise InputError(
                    "no such camera, stream or file",
                    spec,
                    "give a device number, a URL, a video file or synthetic:WxH@FPS",
                )
            cap = cv2.VideoCapture(target)
            if not cap.isOpened():
                raise InputError(
                    "OpenCV cannot open this camera", spec, "check the device number or URL"
                )
            self.paced = isinstance(target, str) and "://" not in target
            if isinstance(target, int):
                cap.set(cv2.CAP_PROP_FPS, fps)
                if size:
                    cap.set(cv2.CAP_PROP_FRAME_WIDTH, size[0])
                    cap.set(cv2.CAP_PROP_FRAME_HEIGHT, size[1])
            self.fps = cap.get(cv2.CAP_PROP_FPS) or fps
            self.size = (
                int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
                int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
            )
            self._cap = cap
        self._start: float | None = None
        self._k = 0

    def read(self, clock: Clock) -> tuple[Any, int] | None:
        """(image, capture time), or None at the end. A device's frame is stamped when it
        arrives; a paced one with the moment it was due, as a camera's driver would."""
        if not self.paced:
            ok, image = self._cap.read()
            return (image, clock.now_ns()) if ok else None
        now = time.monotonic()
        if self._start is None:
            self._start = now
        due = self._start + self._k / self.fps
        if due > now:
            time.sleep(due - now)
        else:
            # Late by more than a driver's buffer holds: those frames are gone.
            behind = int((now - due) * self.fps) - DRIVER_BUFFER_FRAMES
            for _ in range(max(0, behind)):
                if self._cap is not None and not self._cap.grab():
                    return None
            self._k += max(0, behind)
            due = self._start + self._k / self.fps
        t = clock.now_ns() - round(max(0.0, time.monotonic() - due) * 1e9)
        k, self._k = self._k, self._k + 1
        if self._make is not None:
            return self._make(k), t
        ok, image = self._cap.read()
        return (image, t) if ok else None

    def release(self) -> None:
        if self._cap is not None:
            self._cap.release()


def _parse_synthetic(spec: str) -> tuple[int, int, float]:
    try:
        size, fps = spec.split(":", 1)[1].lower().split("@")
        w, h = size.split("x")
        return int(w), int(h), float(fps)
    except ValueError:
        raise InputError(
            f"'{spec}' is not synthetic:WxH@FPS", spec, "e.g. synthetic:640x480@30"
        ) from None


def synthetic_pattern(w: int, h: int, cycle: int = 30) -> Callable[[int], Any]:
    """Frame k of a moving test pattern: a bar sweeping over a gradient, and the number.
    Fixed sensor-like noise makes the JPEGs about as large as a camera's. The ``cycle``
    frames are drawn up front: a stand-in camera costs the recorder no time per frame,
    as a real one does not."""
    import cv2
    import numpy as np

    rng = np.random.default_rng(0)
    base = np.linspace(0, 200, w)[None, :, None] + rng.normal(0, 8, (h, w, 3))  # (H, W, 3)
    base = np.clip(base, 0, 255).astype(np.uint8)
    frames = []
    for k in range(cycle):
        img = np.roll(base, k % 4, axis=0)
        x = (k * w // cycle) % w
        img[:, x : x + 12] = (0, 255, 255)
        cv2.putText(img, str(k), (10, h // 2), cv2.FONT_HERSHEY_SIMPLEX, h / 200, (255,) * 3, 2)
        frames.append(img)
    return lambda k: frames[k % cycle]


class Mic:
    """Audio blocks of AUDIO_BLOCK_S: from sounddevice, or a WAV file played as if live."""

    def __init__(self, spec: str):
        self.spec = spec
        if spec.lower().endswith(".wav"):
            from mhri_replay.recorders.formats.audio import probe_wav

            self.wav = probe_wav(Path(spec))
            self.sample_rate, self.channels = self.wav.sample_rate, self.wav.channels
        else:
            try:
                import sounddevice  # noqa: F401 - optional, only for live microphones
            except ImportError:
                raise InputError(
                    "live audio needs the sounddevice package",
                    "--mic",
                    "pip install sounddevice (and the PortAudio library), or give a WAV file",
                ) from None
            self.wav = None
            self.sample_rate, self.channels = 16000, 1

    def run(
        self, clock: Clock, put: Callable[[int, str, Any], None], stop: threading.Event
    ) -> None:
        if self.wav is not None:
            from mhri_replay.recorders.formats.audio import read_blocks

            start = time.monotonic()
            for k, (_t, pcm) in enumerate(read_blocks(self.wav, 0, AUDIO_BLOCK_S)):
                if stop.is_set():
                    return
                # A block is complete (and stamped with its first sample) one block later.
                delay = start + (k + 1) * AUDIO_BLOCK_S - time.monotonic()
                if delay > 0 and stop.wait(delay):
                    return
                put(clock.now_ns() - int(AUDIO_BLOCK_S * 1e9), "audio", pcm)
            return
        import sounddevice as sd

        device = (
            None if self.spec == "default" else int(self.spec) if self.spec.isdigit() else self.spec
        )

        def callback(indata, frames, _time, _status) -> None:
            put(clock.now_ns() - round(frames * 1e9 / self.sample_rate), "audio", bytes(indata))

        with sd.RawInputStream(
            samplerate=self.sample_rate,
            channels=self.channels,
            dtype="int16",
            device=device,
            blocksize=int(self.sample_rate * AUDIO_BLOCK_S),
            callback=callback,
        ):
            stop.wait()


def _camera_loop(
    cam: str,
    src: Source,
    cfg: CaptureConfig,
    clock: Clock,
    q: queue.Queue,
    stats: CaptureStats,
    stop: threading.Event,
    ended: threading.Event,
) -> None:
    import cv2

    from mhri_replay.recorders.formats.video import encode_jpeg

    period_ns = 1e9 / src.fps
    last: int | None = None
    try:
        while not stop.is_set():
            got = src.read(clock)
            if got is None:
                break
            image, t = got
            if last is not None and t - last > GAP_PERIODS * period_ns:
                stats.dropped[cam] += round((t - last) / period_ns) - 1
            last = t
            stats.captured[cam] += 1
            if cfg.size and (image.shape[1], image.shape[0]) != cfg.size:
                image = cv2.resize(image, cfg.size, interpolation=cv2.INTER_AREA)
            try:
                q.put_nowait((t, cam, encode_jpeg(image, cfg.quality)))
            except queue.Full:
                stats.dropped[cam] += 1
    finally:
        src.release()
        ended.set()


class _Unbuffered:
    """The log file without a user-space buffer: each closed chunk reaches the kernel at
    once, so a killed recorder leaves it on disk. (The mcap Writer puts a raw file
    object behind a buffer of its own, so this is not an ``io.RawIOBase``.)"""

    def __init__(self, path: Path):
        self._f = open(path, "wb", buffering=0)  # noqa: SIM115 - closed in close()

    def write(self, data: bytes) -> int:
        view, done = memoryview(data), 0
        while done < len(view):
            done += self._f.write(view[done:])
        return done

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        """Nothing is held back."""

    def close(self) -> None:
        self._f.close()


def _writer_loop(
    cfg: CaptureConfig,
    info: SessionInfo,
    q: queue.Queue,
    stats: CaptureStats,
    clock: Clock,
    mic: Mic | None,
    done: threading.Event,
    show: Callable[[str], None],
    errors: list[BaseException],
) -> None:
    from mhri_replay.logs.writer import SessionWriter

    held: list[tuple[int, int, str, Any]] = []  # heap: frames waiting for the other camera's
    seq = 0
    next_stats = clock.now_ns() + STATS_NS
    f = _Unbuffered(cfg.out)
    try:
        with SessionWriter(f, info, chunk_seconds=CHUNK_SECONDS) as w:
            w.declare_transcript()

            def release(until: int) -> None:
                while held and held[0][0] <= until:
                    t, _, kind, payload = heapq.heappop(held)
                    if kind == "audio":
                        w.write_audio(t, payload, mic.sample_rate, mic.channels)
                        stats.audio_blocks += 1
                    elif kind == "stats":
                        w.write_capture_stats(t, *payload)
                    else:
                        w.write_image(kind, t, payload)
                        stats.written += 1

            while True:
                try:
                    item = q.get(timeout=0.05)
                except queue.Empty:
                    item = None
                now = clock.now_ns()
                if item is not None:
                    heapq.heappush(held, (item[0], seq, item[1], item[2]))
                    seq += 1
                if now >= next_stats:
                    next_stats += STATS_NS
                    stats.seconds = (now - info.extra["t0_ns"]) / 1e9
                    heapq.heappush(
                        held,
                        (now, seq, "stats", (dict(stats.captured), dict(stats.dropped), q.qsize())),
                    )
                    seq += 1
                    show(stats.line())
                if item is None and done.is_set() and q.empty():
                    release(now + REORDER_NS)
                    break
                release(now - REORDER_NS)
            w.write_capture_stats(clock.now_ns(), dict(stats.captured), dict(stats.dropped), 0)
    except BaseException as e:  # handed to the main thread
        errors.append(e)
    finally:
        f.close()


def _capture_info(cfg: CaptureConfig, sources: dict[str, Source], t0: int) -> SessionInfo:
    cameras = tuple(
        Camera(name, CAMERA_TOPICS[name], *(cfg.size or s.size), s.fps, f"captured from {s.spec}")
        for name, s in sources.items()
    )
    return SessionInfo(
        cfg.session_id or cfg.out.stem,
        cfg.scenario,
        cfg.participants,
        cameras,
        source="capture",
        created=datetime.now(timezone.utc).isoformat(timespec="seconds"),
        extra={"t0_ns": t0, "clock": "monotonic", "mic": cfg.mic},
    )


def _wait_for_end(
    cfg: CaptureConfig,
    stats: CaptureStats,
    stop: threading.Event,
    ended: dict[str, threading.Event],
    errors: list[BaseException],
) -> None:
    """Until the duration is up, a source ends, an error, SIGTERM (``stop``) or Ctrl-C;
    what stopped it goes to ``stats.stopped_by``."""
    deadline = None if cfg.duration_s is None else time.monotonic() + cfg.duration_s
    try:
        while not stop.is_set() and not errors:
            if any(e.is_set() for e in ended.values()):
                stats.stopped_by = "a camera ended"
                break
            if deadline is not None and time.monotonic() >= deadline:
                stats.stopped_by = "duration"
                break
            stop.wait(0.05)
        else:
            stats.stopped_by = stats.stopped_by or ("an error" if errors else "SIGTERM")
    except KeyboardInterrupt:
        stats.stopped_by = "Ctrl-C"


def _raise_first(errors: list[BaseException], out: Path) -> None:
    """The first error of a thread, a full disk said as what to do."""
    e = errors[0]
    if isinstance(e, OSError) and no_space(e):
        # What was recorded stays: the log holds every whole chunk written so far.
        raise OutputError(
            f"no space left writing the log ({e.strerror}); it holds what "
            "was recorded up to its last whole chunk",
            str(out),
            f"free some space, then `mhri-replay recover {out} -o finished.mcap`",
        ) from None
    raise e


def capture(cfg: CaptureConfig, show: Callable[[str], None] = lambda _line: None) -> CaptureStats:
    """Record until the duration is up, a source ends, or Ctrl-C / SIGTERM.

    The log is written under its own name as it is recorded (not through a temporary
    file): a recorder that is killed, or a disk that fills, leaves every whole chunk
    where the user looks for it. The target is checked like every output first."""
    check_output(
        cfg.out,
        [Path(x) for x in (cfg.scene, cfg.eye, cfg.mic or "") if x and Path(x).is_file()],
        "--out",
    )
    clock = Clock()
    sources = {
        name: Source(spec, cfg.fps, cfg.size)
        for name, spec in (("scene", cfg.scene), ("robot_eye", cfg.eye))
    }
    mic = Mic(cfg.mic) if cfg.mic else None
    t0 = clock.now_ns()
    info = _capture_info(cfg, sources, t0)
    q: queue.Queue = queue.Queue(maxsize=cfg.queue_frames)
    stats = CaptureStats()
    stop, done = threading.Event(), threading.Event()
    ended = {name: threading.Event() for name in sources}
    errors: list[BaseException] = []

    def put_audio(t: int, kind: str, pcm: bytes) -> None:
        try:
            q.put_nowait((t, kind, pcm))
        except queue.Full:
            stats.dropped.setdefault("audio", 0)
            stats.dropped["audio"] += 1

    readers = [
        threading.Thread(
            target=_camera_loop,
            name=f"capture-{name}",
            daemon=True,
            args=(name, src, cfg, clock, q, stats, stop, ended[name]),
        )
        for name, src in sources.items()
    ]
    if mic is not None:
        readers.append(
            threading.Thread(
                target=mic.run, args=(clock, put_audio, stop), name="capture-mic", daemon=True
            )
        )
    writer = threading.Thread(
        target=_writer_loop,
        name="capture-writer",
        daemon=True,
        args=(cfg, info, q, stats, clock, mic, done, show, errors),
    )
    previous = (
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        if threading.current_thread() is threading.main_thread()
        else None
    )
    writer.start()
    for r in readers:
        r.start()
    try:
        _wait_for_end(cfg, stats, stop, ended, errors)
    finally:
        stop.set()
        for r in readers:
            r.join(timeout=5)
        done.set()
        writer.join()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    if errors:
        _raise_first(errors, cfg.out)
    stats.seconds = (clock.now_ns() - t0) / 1e9
    return stats


@click.command("capture", help=__doc__)
@click.option(
    "--scene", required=True, help="Scene camera: device number, URL, file, synthetic:WxH@FPS."
)
@click.option("--eye", required=True, help="Robot-eye camera, the same kinds.")
@click.option("--mic", help="Microphone: sounddevice device number or 'default', or a WAV file.")
@click.option("--size", metavar="WxH", help="Re-encode frames to this size [default: as captured].")
@click.option(
    "--fps", type=float, default=30.0, show_default=True, help="Rate asked of camera devices."
)
@click.option("--quality", type=int, default=80, show_default=True, help="JPEG quality.")
@click.option(
    "--queue",
    "queue_frames",
    type=int,
    default=120,
    show_default=True,
    help="Frames the writer queue holds before frames are dropped.",
)
@click.option("--duration", type=float, help="Stop after this many seconds [default: Ctrl-C].")
@click.option(
    "--scenario", type=click.Choice(SCENARIOS), default=SCENARIO_CASUAL, show_default=True
)
@click.option("--session-id", help="[default: the output file's name]")
@click.option("--out", "-o", type=click.Path(path_type=Path), required=True)
def capture_command(
    scene: str,
    eye: str,
    mic: str | None,
    size: str | None,
    fps: float,
    quality: int,
    queue_frames: int,
    duration: float | None,
    scenario: str,
    session_id: str | None,
    out: Path,
) -> int:
    from mhri_replay.recorders.formats.video import parse_size

    cfg = CaptureConfig(
        scene,
        eye,
        out,
        mic,
        parse_size(size),
        fps,
        quality,
        queue_frames,
        duration,
        session_id,
        scenario,
    )
    live = sys.stderr.isatty()

    def show(line: str) -> None:
        click.echo(("\r" + line) if live else line, err=True, nl=not live)

    stats = capture(cfg, show)
    if live:
        click.echo("", err=True)
    dropped = sum(stats.dropped.values())
    click.echo(
        f"wrote {out}: {stats.seconds:.1f} s, {stats.written} frames, "
        f"{stats.audio_blocks} audio blocks, {dropped} dropped "
        f"({', '.join(f'{k} {v}' for k, v in stats.dropped.items())}); "
        f"stopped by {stats.stopped_by}"
    )
    return 0
