"""The LLM method's prompt and the strict parsing of its answer.

The prompt is a versioned text file (``prompts/whom_to_respond.v1.txt`` in the
package, documented in its own comments; a user's copy via ``--llm-prompt``). For
each utterance, as the robot meets it, ``render`` fills it with the session so far:
who said what and, where the log is annotated, whom the speaker looked at and the
gaze category. ``parse_answer`` maps the reply onto a response class or says why it
cannot; an unparseable reply is a failure, never a guess.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from string import Template

from mhri_replay.core.errors import InputError
from mhri_replay.core.files import read_input
from mhri_replay.core.vocabulary import GAZE_CATEGORY_NAMES, GAZE_NONE, NONE_CLASS
from mhri_replay.logs.format import Annotation, SessionInfo, Utterance

DEFAULT_PROMPT = "whom_to_respond.v1.txt"
NONE_ANSWER = NONE_CLASS
PLACEHOLDERS = ("robot", "participants", "history", "speaker", "utterance", "gaze", "classes")
MAX_PROMPT_BYTES = 64 * 1024  # a template is a page of text; refuse anything that is not
MAX_ANSWER_CHARS = 200  # a reply is one class name; longer ones are shown cut to this

Message = dict[str, str]  # {"role": "system" | "user", "content": ...}


@dataclass(frozen=True)
class PromptTemplate:
    """A parsed prompt file: its name (e.g. "whom_to_respond.v1"), the two message
    templates and the sha256 of the file's bytes (part of every cache key)."""

    name: str
    system: Template
    user: Template
    sha256: str

    @classmethod
    def load(cls, path: str | Path | None = None) -> PromptTemplate:
        """The packaged default prompt, or a user's file (see the default's comments)."""
        if path is None:
            raw = resources.files("mhri_replay").joinpath("prompts", DEFAULT_PROMPT).read_bytes()
            name, where = Path(DEFAULT_PROMPT).stem, DEFAULT_PROMPT
        else:
            p = Path(path)
            if not p.exists():
                raise InputError(
                    f"no prompt file '{p}'",
                    "--llm-prompt",
                    "give a text file like mhri_replay/prompts/" + DEFAULT_PROMPT,
                )
            raw, name, where = read_input(p, "prompt file", MAX_PROMPT_BYTES), p.stem, str(p)
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise InputError("the prompt file is not UTF-8 text", where) from None
        sections: dict[str, list[str]] = {}
        current: list[str] | None = None
        for line in text.splitlines():
            if line.startswith("#"):
                continue
            if line.strip() in ("[system]", "[user]"):
                current = sections.setdefault(line.strip()[1:-1], [])
            elif current is not None:
                current.append(line)
            elif line.strip():
                raise InputError(
                    "text before the first [system] or [user] line",
                    where,
                    "start the messages with a [system] and a [user] line",
                )
        if "user" not in sections:
            raise InputError(
                "the prompt has no [user] section",
                where,
                "see mhri_replay/prompts/" + DEFAULT_PROMPT,
            )
        system, user = ("\n".join(sections.get(k, [])).strip() for k in ("system", "user"))
        for part in (system, user):
            for m in Template.pattern.finditer(part):
                key = m.group("named") or m.group("braced")
                if m.group("invalid") is not None or (key and key not in PLACEHOLDERS):
                    raise InputError(
                        f"unknown placeholder '{m.group(0)}'",
                        where,
                        f"use only ${', $'.join(PLACEHOLDERS)} (and $$ for $)",
                    )
        return cls(name, Template(system), Template(user), hashlib.sha256(raw).hexdigest())


def gaze_text(ann: Annotation | None) -> str:
    """The annotated gaze of an utterance, as the prompt shows it ("" when unannotated)."""
    if ann is None or not ann.gaze_target or "gaze" in ann.extra.get("unannotated", ()):
        return ""
    target = "nobody in particular" if ann.gaze_target == GAZE_NONE else ann.gaze_target
    cat = GAZE_CATEGORY_NAMES.get(ann.gaze_category or "", "")
    return f"({ann.speaker} looks at {target}" + (f"; gaze: {cat})" if cat else ")")


def speaker_of(u: Utterance, ann: Annotation | None) -> str:
    """The transcript's speaker; the annotated one when the transcript does not say."""
    return u.speaker or (ann.speaker if ann else None) or "?"


def render(
    template: PromptTemplate,
    info: SessionInfo,
    robot: str,
    classes: list[str],
    history: list[tuple[Utterance, Annotation | None]],
    current: tuple[Utterance, Annotation | None],
    origin_ns: int | None = None,
) -> list[Message]:
    """The chat messages for ``current`` given the utterances before it (oldest first;
    the caller bounds how many); times are shown from ``origin_ns`` (default: the first
    utterance shown)."""
    origin = (
        origin_ns
        if origin_ns is not None
        else (history[0][0].start_ns if history else current[0].start_ns)
    )
    lines = [
        f"[{(u.start_ns - origin) / 1e9:.1f} s] {speaker_of(u, a)}: {u.text}"
        + (f" {gaze_text(a)}" if gaze_text(a) else "")
        for u, a in history
    ]
    people = [
        f"- {p.id}: {'the robot' if p.id == robot else 'a person'}"
        + (f", {p.name}" if p.name and p.name != p.id else "")
        for p in info.participants
    ]
    u, a = current
    values = {
        "robot": robot,
        "participants": "\n".join(people),
        "history": "\n".join(lines) or "(nothing yet)",
        "speaker": speaker_of(u, a),
        "utterance": u.text,
        "gaze": gaze_text(a),
        "classes": ", ".join(classes),
    }
    messages = [{"role": "user", "content": template.user.substitute(values)}]
    system = template.system.substitute(values)
    return ([{"role": "system", "content": system}] if system else []) + messages


ANSWER_FIELD = "respond_to"


def answer_schema(classes: list[str]) -> dict:
    """The JSON schema of an answer: {"respond_to": one of ``classes``}. Sent as an
    OpenAI ``response_format`` (structured output), so a server that supports it (this
    project's, llama.cpp's, vLLM's) can only answer with a class."""
    return {
        "type": "object",
        "properties": {ANSWER_FIELD: {"type": "string", "enum": classes}},
        "required": [ANSWER_FIELD],
        "additionalProperties": False,
    }


def schema_choices(schema: object) -> list[str] | None:
    """Every text an answer to ``schema`` can be, when it is ``answer_schema``'s shape
    (an object of one string enum) or a bare string enum; None for any other schema."""
    if not isinstance(schema, dict):
        return None
    props = schema.get("properties")
    if schema.get("type") == "object" and isinstance(props, dict) and len(props) == 1:
        ((key, inner),) = props.items()
        # One level: the property is a string enum itself (a schema of 150 nested objects
        # would cost minutes of work for nothing the LLM method asks).
        if not isinstance(inner, dict) or inner.get("type") != "string":
            return None
        values = schema_choices(inner)
        return None if values is None else [json.dumps({key: json.loads(v)}) for v in values]
    enum = schema.get("enum")
    if (
        schema.get("type") == "string"
        and isinstance(enum, list)
        and enum
        and all(isinstance(v, str) for v in enum)
    ):
        return [json.dumps(v) for v in enum]
    return None


_DECORATION = re.compile(r"^[\s\"'`]*(.*?)[\s\"'`]*\.?[\s\"'`]*$", re.DOTALL)


def parse_answer(reply: str, classes: list[str]) -> str:
    """The response class ``reply`` names exactly; raises ``ValueError`` with the reason
    otherwise. ``reply`` is the name itself or a structured answer {"respond_to": name}.
    Allowed around the name: case, white space, quotes or backticks and one trailing
    full stop; a group's ids in any order ("B+A" is "A+B"). Nothing else."""
    shown = reply if len(reply) <= MAX_ANSWER_CHARS else reply[:MAX_ANSWER_CHARS] + "..."
    if reply.strip().startswith("{"):  # a structured answer: exactly {"respond_to": class}
        try:
            d = json.loads(reply)
        except (ValueError, RecursionError):
            raise ValueError(f"unparseable answer: {shown!r} is not JSON") from None
        if not (
            isinstance(d, dict) and list(d) == [ANSWER_FIELD] and isinstance(d[ANSWER_FIELD], str)
        ):
            raise ValueError(f'unparseable answer: {shown!r} is not {{"{ANSWER_FIELD}": ...}}')
        reply = d[ANSWER_FIELD]
    m = _DECORATION.match(reply)
    core = m.group(1) if m else reply
    if not core:
        raise ValueError("unparseable answer: the reply is empty")
    by_key = {
        frozenset(c.lower().split("+")) if c != NONE_ANSWER else frozenset(): c for c in classes
    }
    words = core.lower()
    if words == NONE_ANSWER:
        return NONE_ANSWER
    parts = [p.strip() for p in words.split("+")]
    if all(parts) and len(set(parts)) == len(parts) and frozenset(parts) in by_key:
        return by_key[frozenset(parts)]
    raise ValueError(f"unparseable answer: {shown!r} is not one of {', '.join(classes)}")
