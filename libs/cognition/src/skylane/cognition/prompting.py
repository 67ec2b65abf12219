"""Rendering of the paper's prompt P = P_stat ⊕ p_dyn ⊕ P_mem from the versioned templates in prompts/.

p_dyn is T(o) (the context's ``features``) in plain words plus a line of key numbers; P_mem lists the
retrieved memories (observation text, action, reward, next observation, correction). An empty memory
list renders no memory section at all — the ablation "w/o memory prompt" and an empty pool look the
same to the model, which is what the ablation means.

A version whose ``words.json`` says ``"encoding": "compact"`` (v3) renders the UAV's p_dyn as one line
of five groups (:func:`uav_situation`: neighbour, target, altitude, link, HAPS directive, the
categorical T(o) with the few numbers that refine it) and each memory as one line (:func:`memory_line`:
situation without numbers, action, reward, what changed, correction); its P_stat explains the encoding
once, where a prefix cache makes it free. The uncached part of a prompt is what a CPU pays for.
"""

from __future__ import annotations

import json
import math
from functools import cache
from importlib import resources
from string import Template

from skylane.schemas import AnswerStyle, MemoryHit, UavObservation
from skylane.schemas.intents import INTENTS
from skylane.schemas.nodes import HAPS

from .discretize import UAV_FEATURE_NAMES, features_of_text
from .policy import HapsContext, ReflectionContext, UavContext

#: Marker of the memory section of prompts v1 and v2 (the e2e test looks for it); v3: MEMORY_LINE.
MEMORY_HEADER = "Past experiences in similar situations"
#: Start of each memory line in the p_dyn of prompts v3.
MEMORY_LINE = "\nex: "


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
        #: 'words' (v1, v2: T(o) as '- name: value' lines + a sentence of numbers) or 'compact' (v3)
        self.encoding: str = words.get("encoding", "words")
        if self.encoding not in ("words", "compact"):
            raise ValueError(f"{root / 'words.json'}: encoding {self.encoding!r} is not 'words' or 'compact'")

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
        if self.encoding == "compact":
            examples = [self._memory_compact(h) for h in hits]
            return self._sub("memory", k=len(hits), examples="\n".join(examples))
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

    @property
    def memory_marker(self) -> str:
        """Text a prompt of this version holds after P_stat exactly when it carries retrieved memories."""
        return MEMORY_LINE if self.encoding == "compact" else MEMORY_HEADER

    def _memory_compact(self, h: MemoryHit) -> str:
        r = h.record
        obs = features_of_text(r.observation)
        nxt = features_of_text(r.next_observation)
        changed = [f"{k} {v}" for k, v in nxt.items() if obs.get(k) != v]
        return self._sub(
            "memory_example",
            i="",
            distance=f"{h.distance:.3f}",
            observation=situation_of_text(r.observation) if r.observation else "unknown",
            action=r.action or "unknown",
            reward=_short_floats(r.reward),
            next_observation=r.next_observation or "unknown",
            next=(", next " + (", ".join(changed) or "same")) if nxt else "",
            fix=f", fix {r.correction}" if r.correction else "",
        ).rstrip("\n")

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
        if self.encoding == "compact":
            dyn = self._sub("uav_dynamic", situation=uav_situation(ctx.features, ctx.observation))
        else:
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


def _short_floats(xs: list[float]) -> str:
    """[1, 2.5, -3, 0]: one decimal, no trailing zeros (fewer tokens than _floats)."""
    return "[" + ", ".join(f"{round(x, 1) + 0.0:g}" for x in xs) + "]"  # + 0.0: no '-0'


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
        node = "the HAPS" if o.serving_node == HAPS else f"base station {o.serving_node}"
        sinr = "n/a" if o.sinr_db is None else f"{o.sinr_db:.1f} dB"
        parts.append(f"served by {node}, SINR {sinr}, rate {_mbps(o.rate_bps)}")
    if o.last_reward is not None:
        parts.append(f"last reward [R_tran, R_tele, -C_safe, -C_HO] = {_floats(o.last_reward)}")
    return "; ".join(parts) + "."


def uav_situation(f: dict[str, str], o: UavObservation | None = None) -> str:
    """The compact p_dyn of prompts v3: T(o) in five groups, with the numbers that refine it when the
    observation is given, e.g. 'nb high ahead 12m n1; tgt far 890m on_track 8m/s; alt low; link fair 3.2dB
    bs2; haps none'. Only what the decision needs: no position, rate or last reward (P_mem carries rewards)."""
    risk, threat = f.get("risk", "none"), f.get("threat", "none")
    if risk == "none" and threat == "none":
        nb = "nb none"
    else:
        nb = f"nb {risk} {threat}"
        if o is not None and o.neighbours:
            near = min(math.hypot(*n.rel_position_m) for n in o.neighbours)
            nb += f" {near:.0f}m n{len(o.neighbours)}"
    tgt = f"tgt {f.get('progress', 'unknown')}"
    if o is not None:
        tgt += f" {math.dist(o.position_m, o.target_m):.0f}m"
    tgt += f" {f.get('heading', 'unknown')}"
    if o is not None:
        tgt += f" {math.hypot(*o.velocity_mps):.0f}m/s"
    link = f"link {f.get('signal', 'unknown')}"
    if o is not None and o.sinr_db is not None:
        link += f" {o.sinr_db:.0f}dB"
    link += f" {f.get('serving', 'none')}"
    return f"{nb}; {tgt}; alt {f.get('altitude', 'unknown')}; {link}; haps {f.get('haps_directive', 'none')}"


def situation_of_text(text: str) -> str:
    """A memory record's T(o) text (discretize.features_text) in the compact encoding: the UAV's five
    groups without numbers, any other features (the HAPS's) as 'name value' pairs."""
    f = features_of_text(text)
    if not f:
        return text
    if set(f) <= set(UAV_FEATURE_NAMES):
        return uav_situation(f)
    return "; ".join(f"{k} {v}" for k, v in f.items())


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
