"""Salvage the whole chunks of a cut-off or damaged log.

\b
Examples:
  mhri-replay recover broken.mcap -o fixed.mcap
  mhri-replay recover broken.mcap -o fixed.mcap --json     the report as JSON

\b
The file is read record by record. A chunk whose CRC fails or that does not
decompress is skipped; where a damaged length leaves no record to continue from,
the scan searches forward for the next chunk that checks out. Schemas and channels
come from the chunks and, when the file's end survived, from its summary. What is
recovered is written as a new, indexed log (chunks of about a second, zstd, CRCs).

\b
Exit status: 0 everything was recovered; 3 some was lost (a cut-off end, a skipped
chunk, unreadable bytes); 1 nothing could be recovered (no output is written).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import click

from mhri_replay.logs.recover import recover


@click.command("recover", help=__doc__)
@click.argument("broken", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "--out",
    "-o",
    type=click.Path(path_type=Path),
    required=True,
    help="Where to write the recovered log.",
)
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
def recover_command(broken: Path, out: Path, as_json: bool) -> int:
    report = recover(broken, out)
    if as_json:
        click.echo(json.dumps({**asdict(report), "exit_code": report.exit_code}, indent=2))
    else:
        click.echo(report.describe())
    return report.exit_code
