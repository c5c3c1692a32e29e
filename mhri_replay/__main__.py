from mhri_replay.cli import run

run()
