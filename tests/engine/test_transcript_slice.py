"""The ``transcript`` slice says whether a machine made the words: an imported Whisper
transcript is ``asr`` as one made by ``record transcribe``, a person's is ``manual``."""

from __future__ import annotations

import json
from pathlib import Path

from conftest import SAMPLE_LOGS

from mhri_replay.cli import main
from mhri_replay.engine.results import session_columns, transcript_slice
from mhri_replay.logs.reader import SessionLog

REAL = Path(__file__).resolve().parents[1] / "data" / "real"
PEOPLE = (
    "id,role,name,aliases\nA,human,Diane,speaker90\nB,human,Sheila,speaker91\nrobot,robot,Pepper,\n"
)


def test_an_imported_whisper_transcript_is_asr_and_a_persons_is_manual(tmp_path):
    people = tmp_path / "people.csv"
    people.write_text(PEOPLE)
    whisper = tmp_path / "w.json"  # Whisper's JSON output, with a diarised speaker
    whisper.write_text(
        json.dumps(
            {
                "text": " Hello. Hi Pepper.",
                "segments": [
                    {
                        "start": 0.5,
                        "end": 1.0,
                        "text": " Hello.",
                        "avg_logprob": -0.2,
                        "speaker": "Diane",
                    },
                    {
                        "start": 1.4,
                        "end": 2.1,
                        "text": " Hi Pepper.",
                        "avg_logprob": -0.3,
                        "speaker": "Sheila",
                    },
                ],
            }
        )
    )
    out = tmp_path / "w.mcap"
    assert (
        main(
            [
                "record",
                "import",
                "-p",
                str(people),
                "--blank-video",
                "16x16@2",
                "-t",
                str(whisper),
                "-o",
                str(out),
            ]
        )
        == 0
    )
    log = SessionLog(out)
    assert "transcribed" not in log.info.extra  # imported, not made by record transcribe
    assert {u.source for u in log.utterances} == {"asr"}
    assert transcript_slice(log) == session_columns(log)["transcript"] == "asr"
    # The real STM transcript of tests/data/real (a person's words): manual.
    stm = tmp_path / "stm.mcap"
    assert (
        main(
            [
                "record",
                "import",
                "-p",
                str(people),
                "--blank-video",
                "32x24@5",
                "-t",
                str(REAL / "pyannote_sample.rttm"),
                "-t",
                str(REAL / "pyannote_sample.stm"),
                "-o",
                str(stm),
            ]
        )
        == 0
    )
    assert session_columns(SessionLog(stm))["transcript"] == "manual"
    # The simulator's sample logs: their words are not a recogniser's.
    for path in sorted(SAMPLE_LOGS.glob("*.mcap")):
        assert session_columns(SessionLog(path))["transcript"] == "manual"
