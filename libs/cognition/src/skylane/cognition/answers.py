"""The structured-output schemas given to a model, and the parsers that validate its answers.

Grammar-constrained decoders (llama.cpp, Ollama) enforce types, enums, ``const`` and string lengths but
not numeric ``minimum``/``maximum``, and a free string can run into ``max_tokens`` mid-way. The schema a
model sees is therefore a *menu*: every number is an enum of allowed values, every string is bounded,
every property required, and HAPS ids are limited to the UAVs the action may name. A constrained answer
is then valid by construction, and an unconstrained one (a server that ignores ``format``) is still
checked: every answer is parsed and validated against the contract model (``SemanticDirective``,
``HapsDecision``) before it is used.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from pydantic import ValidationError

from skylane.schemas import HapsActionKind, HapsDecision, HapsMetaObservation, Maneuver, SemanticDirective
from skylane.schemas.intents import INTENT_NAMES, INTENTS

T = TypeVar("T")

#: Manoeuvres offered to a model. ``waypoint`` is left out: its coordinates are unbounded numbers that
#: a grammar cannot bound, and the corridor manoeuvres cover the paper's flight intents.
LLM_MANEUVERS = tuple(m.value for m in Maneuver if m is not Maneuver.waypoint)
SPEEDS_MPS = (0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20)
ALTITUDE_CHANGES_M = (-30, -20, -10, -5, 0, 5, 10, 20, 30)
LANE_OFFSETS_M = (0, 5, 10, 15, 20)
NOTE_MAX_CHARS = 200
MAX_HAPS_IDS = 8


class AnswerError(ValueError):
    """The model's text is not an acceptable answer (says why, for the retry prompt and the counters)."""


@dataclass(frozen=True)
class AnswerSpec(Generic[T]):
    """What to ask for and how to check it."""

    schema: dict
    parse: Callable[[str], T]
    name: str


def _json_value(text: str):
    t = text.strip()
    if t.startswith("```"):  # a fenced answer from a server that ignored the format
        t = t.strip("`").removeprefix("json").strip()
    try:
        return json.loads(t)
    except json.JSONDecodeError as exc:
        snippet = t[:80].replace("\n", " ")
        raise AnswerError(f"not JSON ({exc.msg} at char {exc.pos}): {snippet!r}") from None


def _json_object(text: str) -> dict:
    obj = _json_value(text)
    if not isinstance(obj, dict):
        raise AnswerError(f"expected a JSON object, got {type(obj).__name__}")
    return obj


def _validation(err: ValidationError) -> AnswerError:
    e = err.errors()[0]
    loc = ".".join(str(x) for x in e["loc"]) or "<root>"
    return AnswerError(f"schema violation at {loc}: {e['msg']}")


def _text(max_chars: int, min_chars: int = 0) -> dict:
    return {"type": "string", "minLength": min_chars, "maxLength": max_chars}


def _obj(props: dict) -> dict:
    return {"type": "object", "properties": props, "required": list(props), "additionalProperties": False}


# --- UAV --------------------------------------------------------------------------------------
def directive_spec(rationale_max_chars: int = 80) -> AnswerSpec[SemanticDirective]:
    schema = _obj(
        {
            "maneuver": {"type": "string", "enum": list(LLM_MANEUVERS)},
            "speed_mps": {"type": "integer", "enum": list(SPEEDS_MPS)},
            "altitude_change_m": {"type": "integer", "enum": list(ALTITUDE_CHANGES_M)},
            "lane_offset_m": {"type": "integer", "enum": list(LANE_OFFSETS_M)},
            "rationale": _text(rationale_max_chars),
        }
    )

    def parse(text: str) -> SemanticDirective:
        obj = _json_object(text)
        if obj.get("maneuver") == Maneuver.waypoint.value and obj.get("waypoint_m") is None:
            raise AnswerError("maneuver 'waypoint' needs waypoint_m")
        try:
            return SemanticDirective.model_validate(obj)
        except ValidationError as err:
            raise _validation(err) from None

    return AnswerSpec(schema=schema, parse=parse, name="SemanticDirective")


def intent_spec() -> AnswerSpec[SemanticDirective]:
    """The compact UAV answer: one intent name of :mod:`skylane.schemas.intents` as a JSON string
    (``"cruise"``).

    A bare string, not an object: measured on llama.cpp with Gemma 3 270M, ``"hold"`` is 5 generated
    tokens (with the end token) and ``{"intent": "hold"}`` 13, because the grammar lets the model
    pretty-print an object. The directive used is the catalogue's, so the motion decoder sees the same
    directives as every other intent-based method. A server must accept a schema whose root is a
    string (llama.cpp, Ollama, vLLM and SGLang do).
    """
    schema = {"type": "string", "enum": list(INTENT_NAMES)}

    def parse(text: str) -> SemanticDirective:
        name = _json_value(text)
        if not isinstance(name, str) or name not in INTENTS:
            raise AnswerError(f"schema violation: {name!r} is not one of {', '.join(INTENT_NAMES)}")
        return INTENTS[name]

    return AnswerSpec(schema=schema, parse=parse, name="Intent")


# --- HAPS -------------------------------------------------------------------------------------
def haps_spec(
    obs: HapsMetaObservation, rationale_max_chars: int = 80, rationale: bool = True
) -> AnswerSpec[HapsDecision]:
    """Idle takes no ids; offload names HAPS users; recall names offloaded UAVs (one branch per action).
    ``rationale=False`` (the compact answer style) leaves the free-text field out."""
    users = sorted({u.uav_id for u in obs.haps_users})
    offloaded = sorted(set(obs.offloaded))
    why = {"rationale": _text(rationale_max_chars)} if rationale else {}
    branches = [_obj({"action": {"const": "idle"}, "uav_ids": {"type": "array", "maxItems": 0}, **why})]
    for action, ids in (("offload", users), ("recall", offloaded)):
        if ids:
            arr = {
                "type": "array",
                "items": {"type": "integer", "enum": ids},
                "minItems": 1,
                "maxItems": min(len(ids), MAX_HAPS_IDS),
            }
            branches.append(_obj({"action": {"const": action}, "uav_ids": arr, **why}))
    schema = branches[0] if len(branches) == 1 else {"anyOf": branches}

    def parse(text: str) -> HapsDecision:
        obj = _json_object(text)
        try:
            dec = HapsDecision.model_validate(obj)
        except ValidationError as err:
            raise _validation(err) from None
        ids = set(dec.uav_ids)
        if len(ids) != len(dec.uav_ids):
            # A grammar cannot forbid repeats in an array of enums; "offload [3, 3]" means "offload [3]".
            dec = dec.model_copy(update={"uav_ids": list(dict.fromkeys(dec.uav_ids))})
        if dec.action is HapsActionKind.idle and ids:
            raise AnswerError("action 'idle' takes no uav_ids")
        if dec.action is HapsActionKind.offload and (not ids or not ids <= set(users)):
            raise AnswerError(f"offload must name UAVs on the HAPS {users}, got {sorted(ids)}")
        if dec.action is HapsActionKind.recall and (not ids or not ids <= set(offloaded)):
            raise AnswerError(f"recall must name offloaded UAVs {offloaded}, got {sorted(ids)}")
        return dec

    return AnswerSpec(schema=schema, parse=parse, name="HapsDecision")


# --- reflection -------------------------------------------------------------------------------
def note_spec() -> AnswerSpec[str]:
    schema = _obj({"note": _text(NOTE_MAX_CHARS, 1)})

    def parse(text: str) -> str:
        obj = _json_object(text)
        note = obj.get("note")
        if not isinstance(note, str) or not note.strip():
            raise AnswerError("schema violation at note: a non-empty string is required")
        if len(note) > NOTE_MAX_CHARS:
            raise AnswerError(f"note longer than {NOTE_MAX_CHARS} characters")
        return note.strip()

    return AnswerSpec(schema=schema, parse=parse, name="ReflectionNote")
