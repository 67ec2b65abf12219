"""Every message model of the contract, by name. The JSON Schema export and the contract tests use this."""

from __future__ import annotations

from pydantic import BaseModel

from . import agent, episode, haps, health, memory, network, scenario, world

_MODULES = (world, network, haps, agent, memory, episode, health, scenario)


def message_models() -> dict[str, type[BaseModel]]:
    """Name → model for every message and top-level config in the contract."""
    out: dict[str, type[BaseModel]] = {}
    for mod in _MODULES:
        for name in getattr(mod, "__all__", None) or dir(mod):
            obj = getattr(mod, name)
            if (
                isinstance(obj, type)
                and issubclass(obj, BaseModel)
                and obj.__module__ == mod.__name__
                and (_is_message(obj) or obj.__name__ in _TOP_LEVEL)
            ):
                out[obj.__name__] = obj
    return dict(sorted(out.items()))


_TOP_LEVEL = {"ScenarioConfig", "SemanticDirective", "HapsDecision", "TeleAction", "RewardVector"}


def _is_message(cls: type) -> bool:
    from .base import Message

    return issubclass(cls, Message)
