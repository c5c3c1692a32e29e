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
