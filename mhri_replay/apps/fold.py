"""A model's weights-only file: its streaming step folded once and written as safetensors.

The file holds the folded step with its configuration, priors and t-SNE map; replay,
eval and diff read it without torch, in a fraction of the time a .pt takes to load.

\b
Examples:
  mhri-replay fold model.pt --out model.safetensors
  mhri-replay session.mcap --model model.safetensors
  mhri-replay fold mhri_replay/models/default.pt --out mhri_replay/models/default.safetensors
                             the shipped model, after it is retrained
"""

from __future__ import annotations

from pathlib import Path

import click

from mhri_replay.core.errors import InputError
from mhri_replay.model.checkpoint import WEIGHTS_SUFFIX, load_checkpoint


@click.command("fold", help=__doc__)
@click.argument("model_path", type=click.Path(path_type=Path))
@click.option(
    "--out",
    "-o",
    type=click.Path(path_type=Path),
    required=True,
    help=f"The weights-only file to write (ending in {WEIGHTS_SUFFIX}).",
)
def fold_command(model_path: Path, out: Path) -> int:
    from mhri_replay.model.weights import export_weights, read_weights

    if out.suffix != WEIGHTS_SUFFIX:
        raise InputError(
            f"'{out.name}' does not end in {WEIGHTS_SUFFIX}",
            "--out",
            f"give a path ending in {WEIGHTS_SUFFIX}",
        )
    if model_path.suffix == WEIGHTS_SUFFIX:
        raise InputError(
            f"'{model_path.name}' is already a weights-only file",
            str(model_path),
            "give the .pt written by mhri-replay train",
        )
    export_weights(load_checkpoint(model_path), out, [model_path])
    loaded = read_weights(out)  # read back as a replay will read it
    click.echo(
        f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB): model '{loaded.name}', "
        f"d_model {loaded.config.d_model}, {loaded.config.n_layer} layers"
    )
    return 0
