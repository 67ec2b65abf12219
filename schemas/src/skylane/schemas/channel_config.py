"""Radio settings (part of the scenario). Owner: the channel service. See docs/channel-model.md.

Defaults come from the paper where it gives a value (frequencies, powers, N0, K, Q_c, C_max) and are
documented choices where it does not (TBS bandwidth, BS height, elements, tilt, B_H, noise figure, γ);
docs/channel-model.md gives the reason for each choice and what the defaults produce.
"""

from __future__ import annotations

from enum import Enum

from pydantic import Field, model_validator

from .base import Model


class AerialScenario(str, Enum):
    """3GPP TR 36.777 Annex B aerial-UE deployment scenario."""

    uma_av = "uma_av"
    umi_av = "umi_av"
    rma_av = "rma_av"


class LosMode(str, Enum):
    draw = "draw"  # TR 36.777: LoS or NLoS drawn per link
    average = "average"  # paper eq. (6): P·L_LoS + (1−P)·L_NLoS in dB


class FullNodePolicy(str, Enum):
    outage = "outage"  # hard quota: a UAV no node can take has no service
    soft_quota = "soft_quota"  # the least-loaded BS takes it beyond Q_c; the WR share divides the rate


class InterferenceModel(str, Enum):
    per_bs = "per_bs"  # paper eq. (7): each other co-channel BS is one transmitter (its sector facing the UAV)
    all_sectors = "all_sectors"  # 3GPP full buffer: every other co-channel sector transmits, own BS's too


class HapsBandwidthSplit(str, Enum):
    quota_slots = "quota_slots"  # b = 1/Q_H: the HAPS band is cut into Q_H fixed sub-bands, one per user
    equal_share = "equal_share"  # b = 1/n_H: the band is shared equally among the current HAPS users


class AssociationMode(str, Enum):
    controlled = "controlled"  # UAV tele actions + HAPS directives decide (the proposed framework)
    greedy = "greedy"  # ablation "w/o meta-controller": each UAV takes the best-rate node within quotas


class InitialAssociation(str, Enum):
    haps_first = "haps_first"  # the HAPS takes up to Q_H UAVs (worst BS SINR first), the rest their best BS
    best_bs = "best_bs"  # every UAV starts on its best-SINR BS with room


class ChannelConfig(Model):
    """Every knob of the multi-tier radio model, with units in the names."""

    # --- terrestrial layout ----------------------------------------------------------------------
    n_bs: int = Field(default=4, ge=1, le=64, description="Number of terrestrial BSs B (paper: 4).")
    area_m: tuple[float, float] = Field(
        default=(1000.0, 1000.0), description="Ground area x, y (m) the BSs are spread over (paper: 1000 × 1000)."
    )
    bs_positions_xy_m: list[tuple[float, float]] | None = Field(
        default=None,
        description="Explicit BS ground positions (n_bs of them); None = regular grid, one BS per grid cell centre.",
    )
    bs_height_m: float = Field(default=25.0, gt=0, description="BS antenna height (TR 36.777 UMa: 25 m).")
    sector_azimuths_deg: tuple[float, ...] = Field(
        default=(30.0, 150.0, 270.0), min_length=1, description="Boresight azimuth of each sector (deg from +x)."
    )
    # --- terrestrial radio -----------------------------------------------------------------------
    carrier_ghz: float = Field(default=2.1, gt=0, description="TBS carrier frequency f_c (paper: 2.1 GHz).")
    bs_tx_power_dbm: float = Field(default=40.0, description="P_T per transmitting sector/BS (paper: 40 dBm).")
    bs_bandwidth_hz: float = Field(default=20e6, gt=0, description="Bandwidth B_b of each TBS carrier (not in paper).")
    bs_reuse_factor: int = Field(
        default=1, ge=1, description="Frequency reuse: BS b uses carrier b mod r; only co-channel BSs interfere."
    )
    interference: InterferenceModel = Field(default=InterferenceModel.per_bs, description="Who interferes.")
    element_gain_dbi: float = Field(default=8.0, description="Peak element gain B_max (paper: 8 dBi).")
    element_beamwidth_deg: float = Field(default=65.0, gt=0, description="3 dB beamwidth, both planes (65°).")
    element_front_back_db: float = Field(default=30.0, ge=0, description="A_m: horizontal / total cap (30 dB).")
    element_sla_db: float = Field(default=30.0, ge=0, description="SLA_V: vertical side-lobe cap (30 dB).")
    n_vertical_elements: int = Field(default=8, ge=1, le=64, description="Elements N of the vertical ULA.")
    element_spacing_wavelengths: float = Field(default=0.5, gt=0, description="Vertical spacing d_V / λ.")
    downtilt_deg: float = Field(default=10.0, ge=-90, le=90, description="Electrical down-tilt β (> 0: below horizon).")
    array_null_depth_db: float = Field(
        default=30.0, ge=0, description="Array gain floor below its peak 10·log10(N), so nulls stay finite."
    )
    scenario: AerialScenario = Field(default=AerialScenario.uma_av, description="TR 36.777 scenario.")
    los_mode: LosMode = Field(default=LosMode.draw, description="LoS/NLoS drawn per link (TR) or averaged (eq. 6).")
    los_redraw_ticks: int = Field(
        default=0, ge=0, description="draw mode: redraw the per-link uniform every this many ticks (0 = per episode)."
    )
    shadow_fading: bool = Field(default=False, description="Seeded log-normal shadowing per link (TR σ).")
    noise_psd_dbm_hz: float = Field(default=-174.0, description="N0 (paper: −174 dBm/Hz).")
    ue_noise_figure_db: float = Field(default=9.0, ge=0, description="UAV receiver noise figure (downlink).")
    # --- HAPS ------------------------------------------------------------------------------------
    haps_altitude_m: float = Field(default=20000.0, gt=0, description="HAPS altitude (paper: 20 km).")
    haps_xy_m: tuple[float, float] | None = Field(default=None, description="HAPS ground point; None = area centre.")
    haps_carrier_ghz: float = Field(default=2.0, gt=0, description="HAPS carrier (paper: 2.0 GHz).")
    haps_bandwidth_hz: float = Field(default=20e6, gt=0, description="B_HAPS (paper: 20 MHz).")
    haps_antenna_gain_dbi: float = Field(default=10.0, description="B_H, HAPS receive antenna gain (not in paper).")
    haps_noise_figure_db: float = Field(default=0.0, ge=0, description="HAPS receiver noise figure (eq. 10: none).")
    haps_capacity_bps: float = Field(default=100e6, gt=0, description="C_max^HAPS (paper: 100 Mb/s).")
    haps_bandwidth_split: HapsBandwidthSplit = Field(
        default=HapsBandwidthSplit.quota_slots, description="How b^{H,m} is chosen."
    )
    haps_power_fraction: float = Field(default=1.0, gt=0, le=1, description="p^{H,m}: fraction of P_max used.")
    haps_admission_control: bool | None = Field(
        default=None,
        description=(
            "Deny Request HAPS when it would push ℓ over C_max. None: on exactly when the meta-controller runs "
            "(between its decisions its capacity policy is enforced at the HAPS node); off in greedy mode."
        ),
    )
    haps_weighted_share: bool = Field(
        default=True,
        description="WR of HAPS users divided by min(Q, n_H) as eq. (11) says; False: not (b already shares it).",
    )
    rician_k_db: float = Field(default=15.0, description="Rician K of the UAV–HAPS link (paper: 15 dB).")
    uav_tx_power_dbm: float = Field(default=23.0, description="UAV P_max (paper: 23 dBm).")
    # --- association -----------------------------------------------------------------------------
    quota_per_node: int = Field(default=5, ge=1, description="Q_c for every node (paper: 5).")
    handover_penalty_gamma: float = Field(default=0.5, ge=0, le=1, description="γ of the weighted rate.")
    full_node_policy: FullNodePolicy = Field(default=FullNodePolicy.soft_quota, description="When every node is full.")
    association_mode: AssociationMode = Field(default=AssociationMode.controlled, description="Who associates.")
    initial_association: InitialAssociation = Field(default=InitialAssociation.haps_first, description="Tick 0.")
    greedy_switch_margin: float = Field(
        default=0.1, ge=0, description="greedy mode: switch only if the new rate beats the current by this fraction."
    )
    # --- validation ------------------------------------------------------------------------------
    airspace_height_m: float = Field(default=300.0, gt=0, description="Ceiling of the airspace (m).")
    airspace_margin_m: float = Field(
        default=10.0, ge=0, description="Positions up to this far outside the area/ceiling are still accepted."
    )

    @model_validator(mode="after")
    def _consistent(self) -> ChannelConfig:
        if self.bs_positions_xy_m is not None and len(self.bs_positions_xy_m) != self.n_bs:
            raise ValueError(f"bs_positions_xy_m has {len(self.bs_positions_xy_m)} entries, n_bs is {self.n_bs}")
        if self.area_m[0] <= 0 or self.area_m[1] <= 0:
            raise ValueError(f"area_m must be positive, got {self.area_m}")
        return self
