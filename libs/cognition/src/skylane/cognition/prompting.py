"""Rendering of the paper's prompt P = P_stat ⊕ p_dyn ⊕ P_mem from the versioned templates in prompts/.

p_dyn is T(o) (the context's ``features``) in plain words plus a line of key numbers; P_mem lists the
retrieved memories (observation text, action, reward, next observation, correction). An empty memory
list renders no memory section at all — the ablation "w/o memory prompt" and an empty pool look the
same to the model, which is what the ablation means.
"""

from __future__ import annotations

import json
import math
from functools import cache
from importlib import resources
from string import Template

from skylane.schemas import HAPS_NODE_ID, AnswerStyle, MemoryHit
from skylane.schemas.intents import INTENTS

from .policy import HapsContext, ReflectionContext, UavContext

#: Marker of the memory section (the e2e test and the recorder look for it).
MEMORY_HEADER = "Past experiences in similar situations"


class PromptSet:
    """The templates of one prompt version (``prompts/<version>/``)."""

    def __init__(self, version: str = "v1") -> None:
        root = resources.files("skylane.cognition") / "prompts" / version
        if not root.is_dir():
            raise ValueError(f"no prompt templates for version {version!r} (expected {root})")
        self.version = version
        self._t: dict[str, Template] = {}
        for name in (
            "uav_static",
            "uav_dynamic",
            "haps_static",
            "haps_dynamic",
            "memory",
            "memory_example",
            "reflection",
            "retry",
            "answer",
        ):
            self._t[name] = Template((root / f"{name}.txt").read_text(encoding="utf-8"))
        # The UAV answer menus of a version with a $answer_menu placeholder in uav_static (v2 on); a version
        # without them (v1) has the full menu written into uav_static and offers no compact answer.
        self._menus: dict[AnswerStyle, str] = {}
        for style in AnswerStyle:
            f = root / f"uav_answer_{style.value}.txt"
            if f.is_file():
                menu = Template(f.read_text(encoding="utf-8").rstrip("\n"))
                self._menus[style] = menu.substitute(intents=intent_menu())
        words = json.loads((root / "words.json").read_text(encoding="utf-8"))
        self.names: dict[str, str] = words["names"]
        self.values: dict[str, str] = words["values"]

    def _sub(self, name: str, **kw: object) -> str:
        return self._t[name].substitute(**{k: str(v) for k, v in kw.items()})

    # --- pieces ------------------------------------------------------------------------------
    def features(self, features: dict[str, str]) -> str:
        """T(o) as one '- name: value' line per feature, in plain words."""
        lines = []
        for key, val in features.items():
            name = self.names.get(key, key.replace("_", " "))
            lines.append(f"- {name}: {self.values.get(val, val.replace('_', ' '))}")
        return "\n".join(lines)

    def memory(self, hits: list[MemoryHit]) -> str:
        if not hits:
            return ""
        examples = [
            self._sub(
                "memory_example",
                i=i,
                distance=f"{h.distance:.3f}",
                observation=h.record.observation or "unknown",
                action=h.record.action or "unknown",
                reward=_floats(h.record.reward),
                next_observation=h.record.next_observation or "unknown",
                correction=h.record.correction or "none (a good outcome)",
            ).rstrip("\n")
            for i, h in enumerate(hits, 1)
        ]
        return self._sub("memory", k=len(hits), examples="\n".join(examples))

    def retry(self, error: str) -> str:
        return self._sub("retry", error=error[:300])

    def check_style(self, style: AnswerStyle) -> None:
        """ValueError unless this version can ask for answers of ``style``."""
        if style is AnswerStyle.full or style in self._menus:
            return
        have = [s.value for s in self._menus] or ["full (menu inline)"]
        raise ValueError(
            f"prompt version {self.version!r} has no {style.value!r} answer menu (uav_answer_{style.value}.txt; "
            f"it offers {', '.join(have)}): set prompt_version to 'v2' or answer_style to 'full'"
        )

    # --- whole prompts -----------------------------------------------------------------------
    def uav_static(self, schema: dict, style: AnswerStyle = AnswerStyle.full, agent_id: str = "") -> str:
        """P_stat of a UAV prompt. From v2 on it names no UAV, so it is byte-identical for every UAV and
        tick of an episode: the prefix a server with prompt caching computes once."""
        menu = self._menus.get(style, "")
        return self._sub("uav_static", agent_id=agent_id, schema=_compact(schema), answer_menu=menu)

    def uav(self, ctx: UavContext, schema: dict, style: AnswerStyle = AnswerStyle.full) -> str:
        stat = self.uav_static(schema, style, ctx.agent_id)
        dyn = self._sub(
            "uav_dynamic",
            agent_id=ctx.agent_id,
            tick=ctx.tick,
            features=self.features(ctx.features),
            numbers=uav_numbers(ctx),
        )
        return stat + dyn + self.memory(ctx.memories) + self._t["answer"].template

    def haps(self, ctx: HapsContext, schema: dict) -> str:
        stat = self._sub("haps_static", schema=_compact(schema))
        dyn = self._sub(
            "haps_dynamic",
            tick=ctx.tick,
            features=self.features(ctx.features),
            numbers=haps_numbers(ctx),
            schema=_compact(schema),
        )
        return stat + dyn + self.memory(ctx.memories) + self._t["answer"].template

    def reflection(self, ctx: ReflectionContext, schema: dict) -> str:
        body = self._sub(
            "reflection",
            tier="UAV" if ctx.tier == "uav" else "HAPS",
            agent_id=ctx.agent_id,
            features=self.features(ctx.features),
            action=ctx.action,
            reward=_floats(ctx.reward),
            scalar_reward=f"{ctx.scalar_reward:.2f}",
            schema=_compact(schema),
        )
        return body + self._t["answer"].template


@cache
def prompt_set(version: str = "v1") -> PromptSet:
    return PromptSet(version)


def intent_menu() -> str:
    """One '- name: what it does' line per intent of the catalogue (skylane.schemas.intents), in order."""
    return "\n".join(f"- {name}: {d.rationale.removeprefix('intent: ')}" for name, d in INTENTS.items())


def _compact(schema: dict) -> str:
    return json.dumps(schema, separators=(",", ":"))


def _floats(xs: list[float]) -> str:
    return "[" + ", ".join(f"{x:.2f}" for x in xs) + "]"


def _mbps(bps: float | None) -> str:
    return "n/a" if bps is None else f"{bps / 1e6:.1f} Mb/s"


def uav_numbers(ctx: UavContext) -> str:
    """The key numbers of a UAV observation, one sentence."""
    o = ctx.observation
    x, y, z = o.position_m
    speed = math.hypot(*o.velocity_mps)
    dist = math.dist(o.position_m, o.target_m)
    parts = [f"position ({x:.0f}, {y:.0f}, {z:.0f}) m", f"speed {speed:.1f} m/s", f"distance to target {dist:.0f} m"]
    if o.neighbours:
        near = min(math.hypot(*n.rel_position_m) for n in o.neighbours)
        parts.append(f"nearest neighbour {near:.1f} m away ({len(o.neighbours)} within perception radius)")
    else:
        parts.append("no neighbour within perception radius")
    if o.serving_node is None:
        parts.append("no serving node (outage)")
    else:
        node = "the HAPS" if o.serving_node == HAPS_NODE_ID else f"base station {o.serving_node}"
        sinr = "n/a" if o.sinr_db is None else f"{o.sinr_db:.1f} dB"
        parts.append(f"served by {node}, SINR {sinr}, rate {_mbps(o.rate_bps)}")
    if o.last_reward is not None:
        parts.append(f"last reward [R_tran, R_tele, -C_safe, -C_HO] = {_floats(o.last_reward)}")
    return "; ".join(parts) + "."


def haps_numbers(ctx: HapsContext) -> str:
    """The key numbers of the HAPS meta-observation: load, capacity, association profile, weighted rates."""
    o = ctx.observation
    parts = [
        f"load {_mbps(o.load_bps)} of capacity {_mbps(o.capacity_bps)} ({100 * o.load_bps / o.capacity_bps:.0f}%)",
        f"{o.n_uavs} UAVs in total, quota {o.quota_per_node} UAVs per node",
    ]
    if o.haps_users:
        users = ", ".join(
            f"UAV {u.uav_id} (distance {u.distance_m / 1e3:.1f} km, rate {_mbps(u.rate_bps)}, "
            f"weighted rate {_mbps(u.weighted_rate_bps)})"
            for u in o.haps_users
        )
        parts.append(f"on the HAPS: {users}")
    else:
        parts.append("no UAV on the HAPS")
    if o.offloaded:
        cand = o.candidate_rates_bps
        parts.append(
            "offloaded: "
            + ", ".join(
                f"UAV {i}" + (f" (HAPS rate if recalled {_mbps(cand[i])})" if i < len(cand) else "")
                for i in o.offloaded
            )
        )
    if o.bs_loads:
        parts.append("UAVs per base station: " + ", ".join(f"bs{b}={n}" for b, n in enumerate(o.bs_loads)))
    return "; ".join(parts) + "."
