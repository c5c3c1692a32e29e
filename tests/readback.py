"""What the tests read back from the outside: a recording with Rerun's own reader, and
the sockets listening on a port (the kernel's tables)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import pandas as pd


def read_rrd(path: Path, recording: int = 0) -> dict[str, pd.DataFrame]:
    """Entity path -> its rows (all chunks of one recording), with Rerun's reader."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    store = reader.recordings()[recording]
    parts: dict[str, list[pd.DataFrame]] = defaultdict(list)
    for chunk in reader.stream(store=store):
        parts[chunk.entity_path].append(chunk.to_record_batch().to_pandas())
    return {k: pd.concat(v, ignore_index=True) for k, v in parts.items()}


def temporal(rows: dict[str, pd.DataFrame], entity: str, column: str) -> pd.DataFrame:
    df = rows[entity]
    df = df[df[column].notna()]
    if "utterance" in df:
        df = df[df["utterance"].notna()].sort_values(["utterance", "session_time"])
    return df


def listening(port: int) -> list[str]:
    """Local addresses (hex, as the kernel writes them) listening on ``port``."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not Path(table).exists():
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, hex_port = local.rsplit(":", 1)
            if state == "0A" and int(hex_port, 16) == port:  # 0A: LISTEN
                found.append(addr)
    return found


def read_blueprint(path: Path, k: int = 0) -> dict[str, dict]:
    """Entity path -> component -> value (its last row's), of the file's ``k``-th
    blueprint, with Rerun's reader (Arrow rows: some blueprint columns are unions that
    pandas cannot hold)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    out: dict[str, dict] = defaultdict(dict)
    for chunk in reader.stream(store=reader.blueprints()[k]):
        for row in chunk.to_record_batch().to_pylist():
            out[chunk.entity_path].update(
                {c: v for c, v in row.items() if v is not None and not c.startswith("rerun.")}
            )
    return dict(out)


def views(blueprint: dict[str, dict]) -> dict[str, dict]:
    """Display name -> the view's components, with ``path`` (its entity in the blueprint)."""
    return {
        v["ViewBlueprint:display_name"][0]: {**v, "path": p}
        for p, v in blueprint.items()
        if "ViewBlueprint:class_identifier" in v
    }


def parent(blueprint: dict[str, dict], path: str) -> dict:
    """The container that holds the view or container ``path``."""
    key = path.lstrip("/")
    return next(c for c in blueprint.values() if key in c.get("ContainerBlueprint:contents", ()))
