"""The LLM method: a prompted language model deciding whom the robot responds to.

The paper's baselines prompt large language models with the dialogue and the gaze
information. Here, for each utterance of a log, as the robot meets it, the prompt
(``llm_prompt``) holds the session so far and asks whether the robot responds and to
whom; the reply is parsed strictly into a response class. The decisions come out as
``predict.Prediction`` records, the shape the model's streaming predictions have, so
``eval``, ``replay`` and ``diff`` score and show both alike. What the LLM does not
give is left empty: no speaker or listener decision, no probabilities beyond 1 for
the class it named, no fused features (so no t-SNE maps).

A failure (a time-out, a refused connection, an HTTP error, a malformed body, an
unparseable reply) is that utterance's decision: ``Prediction.error`` says it, the
utterance is scored wrong, one line is printed and the run goes on. The robot's own
utterances are not asked about: it does not respond to itself.

Every reply is cached (``llm_cache``), so a rerun or a run after a crash asks only
what it has not asked before.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from mhri_replay.core.errors import LlmError, printable
from mhri_replay.core.vocabulary import NONE_CLASS, class_name, response_classes
from mhri_replay.inputs.session import slot_ids
from mhri_replay.llm.cache import AnswerCache, CachedAnswer, answer_key
from mhri_replay.llm.client import AnswerFailure, Chat, HttpChat
from mhri_replay.llm.local import OFFLINE_MODEL
from mhri_replay.llm.prompt import PromptTemplate, answer_schema, parse_answer, render
from mhri_replay.logs.format import SessionInfo
from mhri_replay.logs.reader import SessionLog
from mhri_replay.model.predict import Prediction

NO_DECISION = "no decision"  # the response shown for a failed answer (it names nobody)


@dataclass(frozen=True)
class LlmConfig:
    """How the LLM method runs. ``url`` None: the offline ``model`` in this process."""

    url: str | None = None
    model: str = OFFLINE_MODEL  # the endpoint's model name, or smollm2 / a .gguf / a folder
    prompt: str | None = None  # a prompt file; None: the packaged whom_to_respond.v1
    history: int = 10  # utterances before the current one in the prompt: the paper's
    # dialogues are short; more lines cost prefill time on a CPU for little context
    max_tokens: int = 16  # a class name is 1-5 tokens, {"respond_to": "A+B"} about 10
    constrain: bool = True  # send the answer's JSON schema (structured output)
    timeout_s: float = 60.0  # one answer; past it the utterance is a failure
    slow_s: float = 10.0  # an answer slower than this is kept and reported
    threads: int = 1  # torch threads of the offline model
    cache: bool = True
    asked: bool = True  # False: only the settings of the --llm-* options, for the
    # --model llm and llm:URL#MODEL specs; the options did not ask for the method itself

    def __post_init__(self) -> None:
        if not 0 <= self.history <= 1000:
            raise LlmError(f"history of {self.history} utterances", "--llm-history", "use 0..1000")
        if not 1 <= self.max_tokens <= 256:
            raise LlmError(f"max_tokens {self.max_tokens}", "--llm-max-tokens", "use 1..256")
        if not 0 < self.timeout_s <= 3600:
            raise LlmError(
                f"time-out of {self.timeout_s} s",
                "--llm-timeout",
                "use a number of seconds in (0, 3600]",
            )
        if not 0 < self.slow_s <= 3600:
            raise LlmError(
                f"slow threshold of {self.slow_s} s",
                "--llm-slow",
                "use a number of seconds in (0, 3600]",
            )


@dataclass
class LlmStats:
    """What a run asked: answers from the model, from the cache, failures, slow ones."""

    asked: int = 0
    cached: int = 0
    failed: int = 0
    slow: int = 0
    failures: dict[str, int] = field(default_factory=dict)  # first words of the reason -> n

    def line(self) -> str:
        kinds = ", ".join(f"{k}: {n}" for k, n in sorted(self.failures.items()))
        return (
            f"{self.asked} asked, {self.cached} from the cache, {self.failed} failed"
            + (f" ({kinds})" if kinds else "")
            + f", {self.slow} slow"
        )


def _echo(line: str, err: bool = True) -> None:
    """One line on stderr that a progress bar on the terminal does not run into."""
    from tqdm import tqdm

    tqdm.write(line, file=sys.stderr if err else sys.stdout)


def open_chat(cfg: LlmConfig) -> Chat:
    """The configured model: an endpoint, or the offline model loaded here."""
    if cfg.url:
        return HttpChat(cfg.url, cfg.model)
    from mhri_replay.llm.local import LocalChat

    return LocalChat(cfg.model, cfg.threads)


def session_classes(info: SessionInfo) -> tuple[list[str], list[str]]:
    """(slot ids, response class names) of a session: "none", each human, each group."""
    ids = slot_ids(info)
    return ids, [class_name(c, ids) for c in response_classes(len(ids) - 1)]


class LlmMethod:
    """The LLM as a method beside the model: ``name``, ``check_fits`` and
    ``predictions(log)``; ``echo(line, err=True)`` prints the one-line reports."""

    def __init__(
        self, cfg: LlmConfig, chat: Chat | None = None, echo: Callable[..., None] | None = None
    ):
        self.cfg = cfg
        self.template = PromptTemplate.load(cfg.prompt)
        self.chat = chat or open_chat(cfg)
        self.name = f"llm:{self.chat.name}"
        self.cache = AnswerCache() if cfg.cache else None
        self.echo = echo or _echo
        self.stats = LlmStats()
        self.identity = {
            **self.chat.identity,
            "max_tokens": cfg.max_tokens,
            "temperature": 0,
            "constrain": cfg.constrain,
        }

    # The method protocol (``engine.methods.Method``): no files, no t-SNE map.
    files: tuple = ()
    reference = None

    def check_fits(self, info: SessionInfo, where: str) -> None:
        slot_ids(info)  # refuses more humans than the model's slots, as the model does

    def check(self, log: SessionLog) -> None:
        self.check_fits(log.info, log.where)

    def class_names(self, ids: list[str]) -> list[str]:
        return [class_name(c, ids) for c in response_classes(len(ids) - 1)]

    def majority(self, ids: list[str]) -> str:
        """The shipped model's majority class (the LLM has no training set)."""
        from mhri_replay.model.checkpoint import load_checkpoint

        loaded = load_checkpoint(None)
        fits = [k for k, c in enumerate(loaded.classes) if all(s < len(ids) for s in c)]
        return class_name(loaded.classes[loaded.priors.majority_class(fits)], ids)

    def report(self) -> str:
        return f"{self.name} ({self.chat.where}, prompt {self.template.name}): {self.stats.line()}"

    def notes(self) -> list[str]:
        return []  # no fused features: the replay has no t-SNE views, as its help says

    def describe(self) -> dict:
        return {
            "llm": {
                "model": self.name,
                "where": self.chat.where,
                "prompt": self.template.name,
                "prompt_sha256": self.template.sha256,
                "answers": self.stats.line(),
            }
        }

    def portable(self) -> None:
        return None  # one loaded language model (or one endpoint) serves every log here

    def ask(self, messages: list[dict[str, str]], classes: list[str]) -> tuple[str, float]:
        """(the reply, seconds it took): from the cache, or asked and cached."""
        schema = answer_schema(classes) if self.cfg.constrain else None
        key = answer_key({**self.identity, "schema": schema}, messages)
        if self.cache is not None and (hit := self.cache.get(key)) is not None:
            self.stats.cached += 1
            return hit.reply, hit.seconds
        reply = self.chat.chat(messages, self.cfg.max_tokens, self.cfg.timeout_s, schema)
        self.stats.asked += 1
        if self.cache is not None:
            try:
                self.cache.put(
                    key,
                    CachedAnswer(reply.text, reply.seconds),
                    {
                        **self.identity,
                        "prompt": self.template.name,
                        "prompt_sha256": self.template.sha256,
                    },
                )
            except OSError as e:
                self.echo(
                    f"warning: cannot write the answer cache {self.cache.root} "
                    f"({e.strerror or e}); going on without it",
                    err=True,
                )
                self.cache = None
        return reply.text, reply.seconds

    def predictions(self, log: SessionLog, speech=None) -> Iterator[Prediction]:
        """One decision per utterance of ``log``, in order, each from utterances 1..n
        (``speech``, the voice activity, is not in the prompt)."""
        ids, classes = session_classes(log.info)
        robot = ids[0]
        utterances, annotations = log.labels()
        seen: list = []
        for i, u in enumerate(utterances):
            a = annotations.get(u.id)
            if u.speaker == robot:
                answer, seconds, error, build_s = NONE_CLASS, 0.0, "", 0.0
            else:
                t0 = time.perf_counter()
                messages = render(
                    self.template,
                    log.info,
                    robot,
                    classes,
                    seen[len(seen) - self.cfg.history :] if self.cfg.history else [],
                    (u, a),
                    utterances[0].start_ns,
                )
                build_s = time.perf_counter() - t0
                answer, seconds, error = self._decide(messages, classes, log, u.id)
            seen.append((u, a))
            respond_to = () if error or answer == NONE_CLASS else tuple(answer.split("+"))
            yield Prediction(
                utterance_id=u.id,
                index=i,
                speaker_probs={},
                listener_probs={},
                response_probs={c: float(c == answer and not error) for c in classes},
                speaker=None,
                listeners=(),
                respond=bool(respond_to),
                respond_to=respond_to,
                scene_feature=None,
                response_feature=None,
                model_seconds=seconds,
                total_seconds=seconds + build_s,
                error=error,
            )

    def _decide(
        self,
        messages,
        classes: list[str],
        log: SessionLog,
        uid: str,
    ) -> tuple[str, float, str]:
        """(class, seconds, "") or ("", seconds, the failure) for one utterance."""
        where = f"{log.where}: utterance '{printable(uid, 40)}': {self.chat.where}"
        t0 = time.perf_counter()
        try:
            reply, seconds = self.ask(messages, classes)
        except AnswerFailure as e:
            return "", time.perf_counter() - t0, self._failed(where, str(e))
        if seconds > self.cfg.slow_s:
            self.stats.slow += 1
            self.echo(
                f"note: {where}: slow answer, {seconds:.1f} s (more than {self.cfg.slow_s:g} s)",
                err=True,
            )
        try:
            return parse_answer(reply, classes), seconds, ""
        except ValueError as e:
            return "", seconds, self._failed(where, str(e))

    def _failed(self, where: str, reason: str) -> str:
        self.stats.failed += 1
        kind = reason.split(":")[0]
        self.stats.failures[kind] = self.stats.failures.get(kind, 0) + 1
        self.echo(f"warning: {where}: {reason}", err=True)
        return reason
