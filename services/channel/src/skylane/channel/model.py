"""ChannelModel: the network side of one episode (links, associations, loads, weighted rates, HAPS load).

``step(positions, tele_actions, active)`` for tick k applies the tele actions decided at k−1 under the
quotas (C2) and HAPS gating, then computes links/SINR/rates/WR/HO at the tick-k positions.
``apply_haps(directive)`` applies Offload/Recall on the same channel realization and recomputes.
Everything is seeded from ``seed``: fading, LoS draws, shadowing and tie-breaking use separate streams.
"""

from __future__ import annotations

import numpy as np

from skylane.schemas import HapsDirective, HapsMetaObservation
from skylane.schemas.channel_config import (
    AssociationMode,
    ChannelConfig,
    FullNodePolicy,
    HapsBandwidthSplit,
    InitialAssociation,
)
from skylane.schemas.haps import HapsActionKind
from skylane.schemas.network import ChannelInfo, DenialReason, NetworkState, TeleAction
from skylane.schemas.nodes import NO_NODE

from . import compiled as kc
from .association import attach_overflow, attach_to_bs, attach_to_haps, grant_by_quota, node_loads
from .haps_link import rician_power
from .links import LinkCalculator, Links
from .state import NetworkArrays

_FADE_BLOCK = 256  # ticks of fading drawn at once (fixed, so the sequence does not depend on call pattern)
#: The compiled kernels' denial codes (``compiled.DENY_*``) as the reasons they stand for.
DENIAL_REASONS = {
    kc.DENY_QUOTA: DenialReason.quota_full,
    kc.DENY_OFFLOADED: DenialReason.haps_offloaded,
    kc.DENY_CAPACITY: DenialReason.haps_capacity,
}
_NO_PRIORITY = np.zeros(0)


def encode_tele_actions(actions: list[TeleAction], n_uavs: int) -> tuple[np.ndarray, np.ndarray]:
    """The tele columns (kind (M,) int8, target (M,) int64) of TeleAction objects (for clients and tests)."""
    if len(actions) != n_uavs:
        raise ValueError(f"tele_actions has {len(actions)} entries, the episode has {n_uavs} UAVs")
    codes = np.array([a.codes for a in actions], dtype=np.int64).reshape(n_uavs, 2)
    return codes[:, 0].astype(np.int8), codes[:, 1].copy()


class ChannelModel:
    """Per-episode network state over M UAVs, B BSs (S sectors each) and one HAPS."""

    def __init__(self, config: ChannelConfig, n_uavs: int, seed: int = 0) -> None:
        if n_uavs < 1:
            raise ValueError(f"n_uavs must be ≥ 1, got {n_uavs}")
        self.config = config
        self.n_uavs = n_uavs
        self.n_bs = config.n_bs
        self.haps = config.n_bs  # node index of the HAPS inside the library
        self.links_calc = LinkCalculator(config)
        c = config
        self._airspace_lo = np.full(3, -c.airspace_margin_m)
        self._airspace_hi = np.array([c.area_m[0], c.area_m[1], c.airspace_height_m]) + c.airspace_margin_m
        slots = c.haps_bandwidth_split is HapsBandwidthSplit.quota_slots
        self._finalize_par = np.array(
            [c.quota_per_node, c.haps_bandwidth_hz, c.handover_penalty_gamma, c.haps_weighted_share, slots],
            dtype=float,
        )
        self._tele_par = np.array(
            [c.quota_per_node, bool(c.haps_admission_control), slots, c.haps_bandwidth_hz, c.haps_capacity_bps],
            dtype=float,
        )
        # Compile (or load) the kernels now, as LinkCalculator does the link kernel: not at tick 0.
        one, z, yes = np.zeros(1, dtype=np.int64), np.zeros((1, self.n_bs)), np.ones(1, dtype=bool)
        kc.finalize_kernel(
            one, one, yes, one, z, z, z, z.astype(np.int64), np.ones(1), np.ones(1), self._finalize_par,
            np.empty(self.n_bs + 1, np.int64), np.empty((5, 1)), np.empty((3, 1), np.int64), np.empty((2, 1), bool),
        )  # fmt: skip
        kc.first_outside_kernel(np.zeros((1, 3)), self._airspace_lo, self._airspace_hi, yes)
        kc.tele_requests_kernel(one.astype(np.int8), one, one, yes, yes, self.haps, np.empty(1, np.int64))
        kc.tele_grant_kernel(one - 1, one.copy(), yes, np.ones(0), np.ones(1), self.haps, self._tele_par)
        grant_by_quota(one, np.ones(1), one)
        kc.greedy_kernel(one - 1, yes, z, np.ones(1), c.quota_per_node, 1.0)
        kc.release_inactive_kernel(one.copy(), yes)
        self.reset(seed)

    # --- lifecycle ------------------------------------------------------------------------------
    def reset(self, seed: int) -> None:
        """Fresh episode: no associations (the first step associates), new random streams."""
        m, b = self.n_uavs, self.n_bs
        self.seed = seed
        fade_ss, los_ss, shadow_ss, prio_ss = np.random.SeedSequence(seed).spawn(4)
        self._fade_rng = np.random.default_rng(fade_ss)
        self._los_rng = np.random.default_rng(los_ss)
        self._prio_rng = np.random.default_rng(prio_ss)
        self._los_u = self._los_rng.random((m, b))
        self._shadow_z = np.random.default_rng(shadow_ss).standard_normal((m, b)) if self.config.shadow_fading else None
        self._fade_buf = np.empty((0, m))
        self._fade_pos = 0
        self.serving = np.full(m, NO_NODE, dtype=np.int64)
        self.prev_serving = self.serving.copy()
        self.offloaded = np.zeros(m, dtype=bool)
        self.ho_count = np.zeros(m, dtype=np.int64)
        self._ho_base = self.ho_count.copy()
        self.n_steps = 0
        self.links: Links | None = None
        self.active = np.ones(m, dtype=bool)
        self.latest: NetworkArrays | None = None
        self._denials: list[tuple[int, int, DenialReason]] = []

    def _next_fading(self) -> np.ndarray:
        if self._fade_pos >= self._fade_buf.shape[0]:
            self._fade_buf = rician_power(self._fade_rng, (_FADE_BLOCK, self.n_uavs), self.config.rician_k_db)
            self._fade_pos = 0
        row = self._fade_buf[self._fade_pos]
        self._fade_pos += 1
        return row

    # --- validation -----------------------------------------------------------------------------
    def _check_positions(self, positions_m: np.ndarray, active: np.ndarray) -> np.ndarray:
        c = self.config
        pos = np.ascontiguousarray(positions_m, dtype=float)
        if pos.shape != (self.n_uavs, 3):
            raise ValueError(f"positions_m has shape {pos.shape}, expected ({self.n_uavs}, 3) for this episode")
        u = kc.first_outside_kernel(pos, self._airspace_lo, self._airspace_hi, active)
        if u >= 0:
            if not np.isfinite(pos[u]).all():
                raise ValueError(f"positions_m of UAV {u} is not finite: {pos[u].tolist()}")
            raise ValueError(
                f"UAV {u} at {pos[u].round(1).tolist()} m is outside the airspace "
                f"[0, {c.area_m[0]}] × [0, {c.area_m[1]}] × [0, {c.airspace_height_m}] m "
                f"(± {c.airspace_margin_m} m)"
            )
        if np.count_nonzero(active) < active.size:  # inactive UAVs hold no link: parked somewhere harmless
            pos = pos.copy()
            pos[~active] = (c.area_m[0] / 2.0, c.area_m[1] / 2.0, c.airspace_height_m / 2.0)
        return pos

    # --- the tick -------------------------------------------------------------------------------
    def step(
        self,
        positions_m: np.ndarray,
        tele_actions: list[TeleAction] | None = None,
        active: np.ndarray | None = None,
    ) -> NetworkArrays:
        """Tick k: apply the tele actions of k−1, then compute the network state at ``positions_m`` (M, 3)."""
        if tele_actions is None:
            return self.step_arrays(positions_m, None, None, active)
        kind, target = encode_tele_actions(tele_actions, self.n_uavs)
        return self.step_arrays(positions_m, kind, target, active)

    def step_arrays(
        self,
        positions_m: np.ndarray,
        tele_kind: np.ndarray | None,
        tele_target: np.ndarray | None,
        active: np.ndarray | None = None,
    ) -> NetworkArrays:
        """``step`` with the tele columns: kind (M,) TELE_CODE (0 stay, 1 handover, 2 request HAPS), target (M,)
        the BS of a handover (NO_NODE otherwise)."""
        m = self.n_uavs
        act = np.ones(m, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        if act.shape != (m,):
            raise ValueError(f"active has {act.size} entries, the episode has {m} UAVs")
        pos = self._check_positions(positions_m, act)
        tele = None
        if tele_kind is not None:
            tele_kind = np.asarray(tele_kind, dtype=np.int8)  # one kernel signature (TeleKind codes 0..2)
            tele_target = np.asarray(tele_target, dtype=np.int64)
            if tele_kind.shape != (m,) or tele_target.shape != (m,):
                raise ValueError(f"tele actions must have one entry per UAV ({m})")
            # Before any state changes: the requests of active UAVs see the association they will be applied to.
            req = np.empty(m, dtype=np.int64)
            n_move, n_cand, u = kc.tele_requests_kernel(
                tele_kind, tele_target, self.serving, act, self.offloaded, self.haps, req
            )
            tele = (req, n_move, n_cand)
            if u >= 0:
                raise ValueError(
                    f"UAV {u} requests handover to BS {int(tele_target[u])}, but the BS ids are 0..{self.n_bs - 1}"
                )

        c = self.config
        if c.los_redraw_ticks and self.n_steps and self.n_steps % c.los_redraw_ticks == 0:
            self._los_u = self._los_rng.random((m, self.n_bs))
        self.links = self.links_calc.compute(pos, self._next_fading(), self._los_u, self._shadow_z)
        self.prev_serving = self.serving.copy()
        self._ho_base = self.ho_count.copy()
        self._denials = []
        self.active = act
        # (the tele and greedy steps only move UAVs between nodes: the unserved after them are these)
        n_unserved = kc.release_inactive_kernel(self.serving, act)

        if c.association_mode is AssociationMode.greedy:
            self._greedy()
        elif tele is not None and self.n_steps > 0:
            self._apply_tele(*tele)
        if n_unserved:
            self._attach_unserved(first=self.n_steps == 0)
        self.n_steps += 1
        return self._finalize()

    # --- associations ---------------------------------------------------------------------------
    def _loads(self) -> np.ndarray:
        return node_loads(self.serving, self.n_bs + 1)

    def _haps_fraction(self, n_haps: int) -> float:
        if self.config.haps_bandwidth_split is HapsBandwidthSplit.quota_slots:
            return 1.0 / self.config.quota_per_node
        return 1.0 / max(n_haps, 1)

    def candidate_haps_rates(self) -> np.ndarray:
        """(M,) rate each UAV would get on the HAPS now (members: their current rate)."""
        n_h = int(np.count_nonzero(self.serving == self.haps))
        on_h = self.serving == self.haps
        frac = np.where(on_h, self._haps_fraction(n_h), self._haps_fraction(n_h + 1))
        return self.links_calc.haps_rates(self.links.haps_snr_per_hz, frac)

    def _node_rates(self) -> np.ndarray:
        """(M, B+1) link rate each UAV would get on each node (BS full-carrier rate; HAPS its sub-band rate)."""
        return np.column_stack([self.links.rate_bs_bps, self.candidate_haps_rates()])

    def _apply_tele(self, req: np.ndarray, n_move: int, n_cand: int) -> None:
        """The tele requests of :func:`.compiled.tele_requests_kernel` under the quotas (C2), the offload gate and
        (optionally) admission control: granted ones move, denied ones are reported."""
        if n_move == 0:  # every UAV stays where it is: nothing to gate, grant or deny
            return
        prio = self._prio_rng.random(n_cand) if n_cand else _NO_PRIORITY  # competing requests in random order
        uav, node, reason = kc.tele_grant_kernel(
            req, self.serving, self.offloaded, prio, self.links.haps_snr_per_hz, self.haps, self._tele_par
        )
        if uav.size:
            why = map(DENIAL_REASONS.__getitem__, reason.tolist())
            self._denials.extend(zip(uav.tolist(), node.tolist(), why, strict=True))

    def _greedy(self) -> None:
        """Ablation: each active UAV moves to the node with the best link rate that has room (hysteresis):
        :func:`.compiled.greedy_kernel`."""
        c = self.config
        kc.greedy_kernel(
            self.serving, self.active, self.links.rate_bs_bps, self.candidate_haps_rates(), c.quota_per_node,
            1.0 + c.greedy_switch_margin,
        )  # fmt: skip

    def _attach_unserved(self, first: bool) -> None:
        """Give every active UAV without a node one: HAPS first on the first tick (if so configured), else the
        best BS with room, then the HAPS, then ``full_node_policy`` (soft quota: the least-loaded BS)."""
        c = self.config
        srv = self.serving
        pending = np.flatnonzero(self.active & (srv == NO_NODE))
        if pending.size == 0:
            return
        loads = self._loads()
        q = c.quota_per_node
        if c.full_node_policy is FullNodePolicy.outage and (loads >= q).all():
            return  # every node full: they stay in outage (the common case at M > 25, so decided cheaply)
        greedy = c.association_mode is AssociationMode.greedy
        eligible_h = np.ones(self.n_uavs, dtype=bool) if greedy else ~self.offloaded
        sinr = self.links.sinr_bs
        if first and not greedy and c.initial_association is InitialAssociation.haps_first:
            # The HAPS takes the UAVs the terrestrial tier serves worst.
            order = pending[np.argsort(sinr[pending].max(axis=1), kind="stable")]
            pending = np.sort(attach_to_haps(srv, order, eligible_h, loads, q, self.haps))
        pending = attach_to_bs(srv, pending, sinr, loads, q)
        if pending.size:
            pending = attach_to_haps(srv, pending, eligible_h, loads, q, self.haps)
        if pending.size and c.full_node_policy is FullNodePolicy.soft_quota:
            # Beyond Q_c only on BSs: the HAPS has exactly Q_H sub-bands (quota_slots), a BS shares its carrier.
            allowed = np.zeros((self.n_uavs, self.n_bs + 1), dtype=bool)
            allowed[:, : self.n_bs] = True
            attach_overflow(srv, pending, self._node_rates(), allowed, loads)

    # --- HAPS directives ------------------------------------------------------------------------
    def apply_haps(self, directive: HapsDirective) -> NetworkArrays:
        """Offload(U): UAVs of U on the HAPS move to their best BS with room; Recall(U): offloaded UAVs of U may
        return (and rejoin the HAPS while its quota allows); Idle: nothing. Then recompute this tick's state."""
        if self.links is None:
            raise ValueError("no tick has been stepped yet in this episode; step before applying a HAPS directive")
        ids = np.asarray(directive.uav_ids, dtype=np.int64)
        if ids.size and ids.max() >= self.n_uavs:
            raise ValueError(f"directive names UAV {int(ids.max())}, the episode has UAVs 0..{self.n_uavs - 1}")
        if directive.action is not HapsActionKind.idle and self.config.association_mode is AssociationMode.greedy:
            raise ValueError("association_mode 'greedy' (ablation w/o meta-controller) takes no Offload/Recall")
        ids = ids[np.sort(np.unique(ids, return_index=True)[1])]  # unique, keeping the directive's order
        if directive.action is HapsActionKind.offload:
            self._offload(ids)
        elif directive.action is HapsActionKind.recall:
            self._recall(ids)
        return self._finalize()

    def _offload(self, ids: np.ndarray) -> None:
        srv = self.serving
        movers = ids[srv[ids] == self.haps]
        if movers.size == 0:
            return
        loads = self._loads()
        loads[self.haps] -= movers.size
        trial = srv.copy()
        trial[movers] = NO_NODE
        rest = attach_to_bs(trial, movers.copy(), self.links.sinr_bs, loads, self.config.quota_per_node)
        if rest.size and self.config.full_node_policy is FullNodePolicy.soft_quota:
            allowed = np.zeros((self.n_uavs, self.n_bs + 1), dtype=bool)
            allowed[:, : self.n_bs] = True
            attach_overflow(trial, rest, self._node_rates(), allowed, loads)
            rest = np.zeros(0, dtype=np.int64)
        for k in rest.tolist():  # outage policy and every BS full: the UAV stays on the HAPS
            trial[k] = self.haps
            self._denials.append((k, int(np.argmax(self.links.sinr_bs[k])), DenialReason.no_node_available))
        moved = movers[trial[movers] != self.haps]
        srv[moved] = trial[moved]
        self.offloaded[moved] = True

    def _recall(self, ids: np.ndarray) -> None:
        back = ids[self.offloaded[ids]]
        if back.size == 0:
            return
        self.offloaded[back] = False
        srv = self.serving
        loads = self._loads()
        free = max(self.config.quota_per_node - int(loads[self.haps]), 0)
        cand = back[self.active[back] & (srv[back] != self.haps)]
        srv[cand[:free]] = self.haps
        for k in cand[free:].tolist():
            self._denials.append((k, self.haps, DenialReason.quota_full))

    # --- state ----------------------------------------------------------------------------------
    def _finalize(self) -> NetworkArrays:
        lk = self.links
        m = self.n_uavs
        # the outputs allocated here, the kernel writes them (cheaper than arrays handed back by it)
        loads, f, i, b = (
            np.empty(self.n_bs + 1, np.int64),
            np.empty((5, m)),
            np.empty((3, m), np.int64),
            np.empty((2, m), bool),
        )
        haps_load, over = kc.finalize_kernel(
            self.serving,
            self.prev_serving,
            self.active,
            self._ho_base,
            lk.rate_bs_bps,
            lk.sinr_bs_db,
            lk.d3d_bs_m,
            lk.best_sector,
            lk.haps_snr_per_hz,
            lk.d_haps_m,
            self._finalize_par,
            loads,
            f,
            i,
            b,
        )
        rate, wr, sinr_db, dist, haps_sinr_db = f
        ho_count, sector, codes = i
        ho, outage = b
        self.ho_count = ho_count
        self.latest = NetworkArrays(
            serving=self.serving.copy(),
            haps_index=self.haps,
            serving_sector=sector,
            serving_distance_m=dist,
            sinr_db=sinr_db,
            rate_bps=rate,
            weighted_rate_bps=wr,
            handover=ho,
            handover_count=ho_count.copy(),
            loads=loads,
            haps_load_bps=haps_load,
            haps_capacity_bps=self.config.haps_capacity_bps,
            offloaded=self.offloaded.copy(),
            outage=outage,
            over_quota=over,
            best_sinr_db_per_bs=lk.sinr_bs_db,
            haps_distance_m=lk.d_haps_m,
            denials=list(self._denials),
            haps_sinr_db=haps_sinr_db,
            codes=codes,
        )
        return self.latest

    def to_message(self, episode_id: str, tick: int) -> NetworkState:
        """The latest state as the bus message."""
        if self.latest is None:
            raise ValueError("no tick has been stepped yet in this episode")
        return self.latest.to_message(episode_id, tick)

    def meta_observation(self, episode_id: str, tick: int) -> HapsMetaObservation:
        """The HAPS meta-observation o^HAPS from the latest state: ℓ, C_rem, distances and WR of HAPS users."""
        st = self.latest
        if st is None:
            raise ValueError("no tick has been stepped yet in this episode")
        return st.meta_observation(episode_id, tick, self.candidate_haps_rates(), self.config.quota_per_node)

    def info(self, episode_id: str, tick: int = 0) -> ChannelInfo:
        c = self.config
        lc = self.links_calc
        return ChannelInfo(
            episode_id=episode_id,
            tick=tick,
            bs_positions_m=[tuple(map(float, p)) for p in lc.bs_m],
            bs_sector_azimuth_deg=[list(c.sector_azimuths_deg) for _ in range(c.n_bs)],
            haps_position_m=tuple(map(float, lc.haps_m)),
            haps_capacity_bps=c.haps_capacity_bps,
            quota_per_node=c.quota_per_node,
            bs_bandwidth_hz=c.bs_bandwidth_hz,
            haps_bandwidth_hz=c.haps_bandwidth_hz,
            association_mode=c.association_mode.value,
        )
