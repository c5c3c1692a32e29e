"""The sample session logs, installed as ``mhri_replay.sample_logs``.

Three simulated sessions (two task-oriented, one casual; README.md here has the
command that makes them). They ship in the wheel, so ``mhri-replay diff`` without
logs works from an installed package as it does from the repository.
"""

from pathlib import Path

FOLDER = Path(__file__).resolve().parent
