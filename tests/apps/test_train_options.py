"""``train``'s chance of hiding the transcript's speaker is --hide-speaker-rate (eval's
--hide-speaker is a flag); the old spelling still reaches the same setting, unlisted."""

from __future__ import annotations

import pytest
from conftest import SAMPLE_LOGS

from mhri_replay.cli import main


def test_help_lists_the_rate_and_not_the_old_spelling(capsys):
    assert main(["train", "--help"]) == 0
    text = capsys.readouterr().out
    assert "--hide-speaker-rate" in text and "--hide-speaker " not in text


@pytest.mark.parametrize("option", ["--hide-speaker-rate", "--hide-speaker"])
def test_both_spellings_set_the_chance(option, capsys):
    """A chance out of range, in either spelling, is the one check's line: the value
    reached TrainConfig."""
    assert main(["train", str(SAMPLE_LOGS), "--folds", "2", option, "1.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "hide_speaker=1.5" in err[0] and "chances" in err[0], err
