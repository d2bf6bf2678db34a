"""Chat-completions requests and responses checked against the official
`openai` package's own types, with pydantic.

Two things make a plain `TypeAdapter(CompletionCreateParamsNonStreaming)`
too lenient: its TypedDicts ignore unknown keys, and `Iterable[...]` fields
(the messages, a message's content parts) are validated lazily, that is not
at all until iterated. So every openai TypedDict is made to forbid extra
keys, and the messages and their parts are validated as lists.
"""

from __future__ import annotations

import importlib
import pkgutil
from functools import cache

from pydantic import ConfigDict, TypeAdapter, ValidationError
from typing_extensions import is_typeddict

__all__ = ["ValidationError", "check_request", "check_response"]


@cache
def _adapters():
    import openai.types.chat as chat
    import openai.types.shared_params as shared
    from openai.types.chat import ChatCompletion, ChatCompletionContentPartParam, ChatCompletionMessageParam
    from openai.types.chat.completion_create_params import CompletionCreateParamsNonStreaming

    for pkg in (chat, shared):
        for info in pkgutil.iter_modules(pkg.__path__):
            mod = importlib.import_module(f"{pkg.__name__}.{info.name}")
            for v in vars(mod).values():
                if isinstance(v, type) and is_typeddict(v) and v.__module__.startswith("openai."):
                    v.__pydantic_config__ = ConfigDict(extra="forbid")
    return (TypeAdapter(CompletionCreateParamsNonStreaming), TypeAdapter(list[ChatCompletionMessageParam]),
            TypeAdapter(list[ChatCompletionContentPartParam]), ChatCompletion)


def check_request(body: dict) -> None:
    """Raise ValidationError unless body is a chat-completions create request
    as the openai package types it (no key it does not know)."""
    params, messages, parts, _ = _adapters()
    params.validate_python(body)
    messages.validate_python(list(body.get("messages", [])))
    for m in body.get("messages", []):
        if isinstance(m.get("content"), list):
            parts.validate_python(m["content"])


def check_response(body: dict) -> None:
    """Raise ValidationError unless body parses as the openai package's ChatCompletion."""
    _adapters()[3].model_validate(body)
