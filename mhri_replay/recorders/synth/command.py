"""Simulate sessions with the paper's structure.

\b
Examples:
    mhri-replay record synth --sessions 60 --seed 0 --out corpus/
    mhri-replay record synth --sessions 2 --humans 3 --out three/
    mhri-replay record synth --sessions 120 --humans 1-4 --out mixed/
    mhri-replay record synth --sessions 60 --config hold_rate=0.3 --config word_error_rate=0.2 \\
        --out held/
    mhri-replay record synth --samples --seed 7 --out mhri_replay/sample_logs/
    mhri-replay record synth --sessions 60 --seed 0 --mic tests/data/real/pyannote_sample.wav \\
        --out corpus_mic/
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import click

from mhri_replay.core.constants import SCENARIO_CASUAL, SCENARIO_TASK
from mhri_replay.core.errors import InputError
from mhri_replay.core.outputs import atomic_path, check_folder
from mhri_replay.recorders.synth.config import SimConfig, parse_overrides
from mhri_replay.recorders.synth.microphone import SpeechPool, speech_pool
from mhri_replay.recorders.synth.stats import (
    SessionSummary,
    conversation_stats,
    corpus_stats,
    format_conversation,
    format_stats,
)

# The sample logs: (file name, scenario, minimum turns). The first is the 3-minute
# session the replay benchmark uses.
SAMPLES = (
    ("task_01", SCENARIO_TASK, 30),
    ("task_02", SCENARIO_TASK, 0),
    ("casual_01", SCENARIO_CASUAL, 0),
)


@dataclass(frozen=True)
class Job:
    name: str
    index: int
    scenario: str
    min_turns: int = 0


def plan_jobs(cfg: SimConfig, n_sessions: int, samples: bool) -> list[Job]:
    from mhri_replay.recorders.synth.simulate import corpus_scenarios

    if samples:
        return [Job(name, i, scenario, turns) for i, (name, scenario, turns) in enumerate(SAMPLES)]
    return [Job(f"session_{i:03d}", i, s) for i, s in enumerate(corpus_scenarios(cfg, n_sessions))]


def run_job(
    cfg: SimConfig,
    job: Job,
    out: Path,
    mic: SpeechPool | None = None,
) -> tuple[SessionSummary, int]:
    """Simulate and write one session (through ``mhri_replay.core.outputs``: a temporary file
    renamed when complete, removed on any failure)."""
    from mhri_replay.recorders.synth.simulate import simulate_session, write_session

    sim = simulate_session(cfg, job.index, job.scenario, job.min_turns)
    with atomic_path(out / f"{job.name}.mcap", where="--out") as part:
        counts = write_session(sim, cfg, part, mic)
    return (
        SessionSummary(sim.duration_s, job.scenario, sim.utterances, sim.annotations),
        sum(counts.values()),
    )


def synthesize(
    cfg: SimConfig,
    out: Path,
    n_sessions: int,
    samples: bool = False,
    jobs: int = 1,
    progress: bool = True,
    mic: SpeechPool | None = None,
) -> tuple[list[SessionSummary], int]:
    """Write the corpus; returns the session summaries and the frames written."""
    from tqdm import tqdm

    check_folder(out, "--out")
    plan = plan_jobs(cfg, n_sessions, samples)
    bar = tqdm(total=len(plan), unit="session", disable=not progress)
    results: list[tuple[SessionSummary, int]] = []
    if jobs <= 1:
        for job in plan:
            results.append(run_job(cfg, job, out, mic))
            bar.update()
    else:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(jobs) as pool:
            for r in pool.map(
                run_job, [cfg] * len(plan), plan, [out] * len(plan), [mic] * len(plan)
            ):
                results.append(r)
                bar.update()
    bar.close()
    return [r[0] for r in results], sum(r[1] for r in results)


@click.command("synth", help=__doc__)
@click.option(
    "--sessions",
    "n_sessions",
    type=click.IntRange(1, 100_000),
    default=60,
    show_default=True,
    help="Sessions to write (the paper has 60).",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Same seed, same bytes.")
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    required=True,
    help="Folder for the .mcap files (session_000.mcap, ...).",
)
@click.option(
    "--humans",
    default=None,
    metavar="N|LO-HI",
    help="Humans a session (default 2), or a range such as 1-4: each session "
    "then has LO to HI humans, drawn from the seed and its index.",
)
@click.option(
    "--casual-share",
    type=click.FloatRange(0, 1),
    default=None,
    help="Share of casual sessions (default 0.167).",
)
@click.option(
    "--config",
    "overrides",
    multiple=True,
    metavar="KEY=VALUE",
    help="Set any simulator knob (see mhri_replay/recorders/synth/config.py); repeatable.",
)
@click.option(
    "--samples",
    is_flag=True,
    help="Write the three sample sessions instead (task_01 of about 3 minutes, "
    "task_02, casual_01); --sessions is ignored.",
)
@click.option(
    "--jobs",
    type=click.IntRange(1, 64),
    default=1,
    show_default=True,
    help="Sessions written in parallel.",
)
@click.option(
    "--mic",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Give the sessions a microphone: the speech of this real 16 kHz mono WAV "
    "laid where each person speaks (mhri_replay/recorders/synth/microphone.py); "
    "without it the files are as before.",
)
def synth_command(
    n_sessions: int,
    seed: int,
    out: Path,
    humans: str | None,
    casual_share: float | None,
    overrides: tuple[str, ...],
    samples: bool,
    jobs: int,
    mic: Path | None,
) -> None:
    pairs = [f"seed={seed}", *overrides]
    if humans is not None:
        lo, sep, hi = humans.strip().partition("-")
        if not (lo.isdigit() and (not sep or hi.isdigit())):
            raise InputError(
                f"--humans {humans}", "--humans", "give a count such as 2 or a range such as 1-4"
            )
        pairs.append(f"humans={lo}")
        if sep:
            pairs.append(f"humans_max={hi}")
    if casual_share is not None:
        pairs.append(f"casual_share={casual_share}")
    cfg = parse_overrides(SimConfig(), pairs)
    pool = speech_pool(mic) if mic is not None else None
    started = time.perf_counter()
    summaries, frames = synthesize(cfg, out, n_sessions, samples, jobs, mic=pool)
    took = time.perf_counter() - started
    size = sum(p.stat().st_size for p in out.glob("*.mcap"))
    click.echo(
        f"wrote {len(summaries)} sessions to {out}/ ({frames:,} frames, "
        f"{size / 1e6:.1f} MB, {took:.0f} s)"
    )
    click.echo(format_stats(corpus_stats(summaries)))
    click.echo(format_conversation(conversation_stats(summaries)))
