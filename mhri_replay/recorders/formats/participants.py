"""The participant list: who was in the session, and the names the other files use.

CSV (a header row; ``aliases`` and ``x, y, z`` are optional)::

    id,role,name,aliases
    A,human,Diane,speaker90
    B,human,Sheila,speaker91
    robot,robot,Pepper,

or JSON: ``[{"id": "A", "role": "human", "name": "Diane", "aliases": ["speaker90"]}, ...]``.

A speaker label in a transcript or annotation file is resolved to a participant by
its id, its name or one of its aliases (``;``-separated in CSV), exactly first and
then ignoring case. Positions are metres, robot-centred (see log_format.Participant).
"""

from __future__ import annotations

import csv
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from mhri_replay.core.constants import ROLE_HUMAN, ROLE_ROBOT
from mhri_replay.core.limits import MAX_LABEL_CHARS, MAX_PARTICIPANTS, MAX_POSITION_M, finite_in
from mhri_replay.core.vocabulary import GAZE_NONE
from mhri_replay.logs.format import Participant, loads_json
from mhri_replay.recorders.formats.problems import Problems, csv_rows, read_input_text

ID_PATTERN = re.compile(r"^[A-Za-z0-9_.-]{1,32}$")  # the log format's participant id


@dataclass
class Roster:
    participants: list[Participant]
    aliases: dict[str, list[str]] = field(default_factory=dict)  # id -> other labels

    def __post_init__(self) -> None:
        self._exact: dict[str, str] = {}
        self._folded: dict[str, str] = {}
        for p in self.participants:
            for label in (p.id, p.name, *self.aliases.get(p.id, [])):
                if label:
                    self._exact.setdefault(label, p.id)
                    self._folded.setdefault(label.casefold(), p.id)

    @property
    def ids(self) -> list[str]:
        return [p.id for p in self.participants]

    @property
    def humans(self) -> set[str]:
        return {p.id for p in self.participants if p.role == ROLE_HUMAN}

    def resolve(self, label: str) -> str | None:
        """The participant id a file's label names, or None."""
        label = label.strip()
        return self._exact.get(label) or self._folded.get(label.casefold())

    def labels(self) -> list[str]:
        return sorted(self._exact)


def _json_rows(path: Path, text: str, problems: Problems) -> list[tuple[str, dict]] | None:
    """(where, object) for each entry of a JSON list; None when the file is not one."""
    try:
        data = loads_json(text)
    except json.JSONDecodeError as e:
        problems.add(f"{path}:{e.lineno}", f"not valid JSON ({e.msg})")
        return None
    except (ValueError, RecursionError) as e:
        problems.add(str(path), f"not usable JSON ({e or 'nested too deeply'})")
        return None
    if not isinstance(data, list) or not all(isinstance(d, dict) for d in data):
        problems.add(str(path), "expected a JSON list of objects with id, role, name")
        return None
    return [(f"{path}: [{i}]", d) for i, d in enumerate(data)]


def _csv_rows(path: Path, text: str, problems: Problems) -> list[tuple[str, dict]] | None:
    """(where, row) for each CSV row, aliases split and x, y, z gathered as ``position``;
    None when the header is unusable."""
    reader = csv.DictReader(text.splitlines())
    try:
        header = [h.strip().lower() for h in reader.fieldnames or []]
    except csv.Error as e:
        problems.add(f"{path}:1", f"cannot read the CSV header ({e})")
        return None
    missing = [c for c in ("id", "role") if c not in header]
    if missing:
        problems.add(
            f"{path}:1",
            f"missing column{'s' * (len(missing) > 1)} "
            f"{', '.join(missing)} (columns: id, role, name, aliases)",
        )
        return None
    reader.fieldnames = header
    rows = []
    for row in csv_rows(reader, str(path), problems):
        d: dict = {k: (v or "").strip() for k, v in row.items() if k}
        d["aliases"] = [a.strip() for a in d.get("aliases", "").split(";") if a.strip()]
        if any(d.get(k) for k in ("x", "y", "z")):
            d["position"] = [d.get(k) or 0 for k in ("x", "y", "z")]
        rows.append((f"{path}:{reader.line_num}", d))
    return rows


def _participant(where: str, d: dict, problems: Problems) -> tuple[Participant, list[str]] | None:
    """One row as a participant and its aliases, each field checked; None if one is wrong."""
    pid, role = str(d.get("id", "")).strip(), str(d.get("role", "")).strip().lower()
    if not ID_PATTERN.match(pid):
        problems.add(where, f"participant id '{pid}' must be 1-32 letters, digits, '_', '.' or '-'")
        return None
    if pid == GAZE_NONE:
        problems.add(where, f"participant id '{GAZE_NONE}' is reserved for 'no gaze target'")
        return None
    if role not in (ROLE_HUMAN, ROLE_ROBOT):
        problems.add(
            where,
            f"participant '{pid}' has role '{role}', expected '{ROLE_HUMAN}' or '{ROLE_ROBOT}'",
        )
        return None
    try:
        position = tuple(float(v) for v in d.get("position", (0, 0, 0)))
        if len(position) != 3 or not all(
            finite_in(v, -MAX_POSITION_M, MAX_POSITION_M) for v in position
        ):
            raise ValueError
    except (TypeError, ValueError):
        problems.add(
            where,
            f"participant '{pid}' position must be three numbers (x, y, z), "
            f"metres within {MAX_POSITION_M:.0f} of the robot",
        )
        return None
    name, extra = d.get("name") or pid, d.get("aliases", [])
    if (
        not isinstance(name, str)
        or not isinstance(extra, list)
        or not all(isinstance(a, str) for a in extra)
    ):
        problems.add(where, f"participant '{pid}': name must be text and aliases a list of text")
        return None
    if any(len(lb) > MAX_LABEL_CHARS for lb in (name, *extra)):
        problems.add(
            where, f"participant '{pid}': a name or alias is over {MAX_LABEL_CHARS} characters"
        )
        return None
    return Participant(pid, role, name, position), extra  # type: ignore[arg-type]


def load_participants(path: Path, problems: Problems) -> Roster:
    """Read a participant list; problems (with line numbers) go to ``problems``."""
    text = read_input_text(path, problems, "participant list")
    if text is None:
        return Roster([])
    read = _json_rows if path.suffix.lower() == ".json" else _csv_rows
    rows = read(path, text, problems)
    if rows is None:
        return Roster([])
    participants: list[Participant] = []
    aliases: dict[str, list[str]] = {}
    seen: dict[str, str] = {}  # label -> where it was first given
    for where, d in rows:
        one = _participant(where, d, problems)
        if one is None:
            continue
        if len(participants) == MAX_PARTICIPANTS:
            problems.add(where, f"more than {MAX_PARTICIPANTS} participants")
            break
        person, extra = one
        clash = [lb for lb in (person.id, *extra) if lb in seen]
        if clash:
            problems.add(where, f"'{clash[0]}' already names a participant at {seen[clash[0]]}")
            continue
        for lb in (person.id, *extra):
            seen[lb] = where
        participants.append(person)
        aliases[person.id] = extra
    if rows and not participants:
        problems.add(str(path), "no usable participant in the list")
    elif not rows:
        problems.add(str(path), "the participant list is empty")
    return Roster(participants, aliases)
