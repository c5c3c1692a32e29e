"""The 29 real mpgt conversations (tests/data/real/mpgt, MIT) as logs, for the benchmarks
that train or score on them (bench_real_dialogues, train_shipped, ceiling_real_dialogues).

Each conversation is imported with the dialogue format (docs/import.md: one
`Speaker: text` line a turn, placeholder video, the response from who speaks next), as
the shell does it:

    printf 'id,role,name,aliases\\nA,human,,LP;LC\\nB,human,,RP;RC\\nrobot,robot,ARI,\\n' \\
        > people.csv
    for f in tests/data/real/mpgt/convo*.txt; do
      mhri-replay record import -p people.csv --blank-video 64x48@1 -t "$f" \\
        --respond-from-next-turn -o "mpgt/$(basename "$f" .txt).mcap"
    done
"""

from __future__ import annotations

from pathlib import Path

from mhri_replay.cli import main as cli

MPGT = Path(__file__).resolve().parents[1] / "tests" / "data" / "real" / "mpgt"
PEOPLE = "id,role,name,aliases\nA,human,,LP;LC\nB,human,,RP;RC\nrobot,robot,ARI,\n"


def run(args: list[str]) -> None:
    rc = cli(args)
    if rc:
        raise SystemExit(f"failed ({rc}): mhri-replay {' '.join(args)}")


def import_all(out: Path) -> Path:
    people = out / "mpgt_people.csv"
    people.write_text(PEOPLE)
    logs = out / "logs"
    for f in sorted(MPGT.glob("convo*.txt")):
        run(
            [
                "record",
                "import",
                "-p",
                str(people),
                "--blank-video",
                "64x48@1",
                "-t",
                str(f),
                "--respond-from-next-turn",
                "--force",
                "-o",
                str(logs / f"{f.stem}.mcap"),
            ]
        )
    return logs
