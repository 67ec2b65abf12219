"""Radio settings (part of the scenario). Owner: the channel service. See docs/channel-model.md."""

from __future__ import annotations

from enum import Enum

from pydantic import Field

from .base import Model


class AerialScenario(str, Enum):
    uma_av = "uma_av"
    umi_av = "umi_av"
    rma_av = "rma_av"


class LosMode(str, Enum):
    draw = "draw"  # TR 36.777: LoS or NLoS drawn per link
    average = "average"  # paper eq. (6): P·L_LoS + (1−P)·L_NLoS in dB


class FullNodePolicy(str, Enum):
    outage = "outage"  # hard quota: a UAV no node can take has no service
    soft_quota = "soft_quota"  # the least-loaded node takes it beyond Q_c; the WR share divides the rate


class ChannelConfig(Model):
    n_bs: int = Field(default=4, ge=1)
    area_m: tuple[float, float] = Field(default=(1000.0, 1000.0))
    bs_height_m: float = Field(default=25.0, gt=0)
    carrier_ghz: float = Field(default=2.1, gt=0)
    bs_tx_power_dbm: float = 40.0
    bs_bandwidth_hz: float = Field(default=20e6, gt=0)
    element_gain_dbi: float = 8.0
    n_vertical_elements: int = Field(default=8, ge=1)
    downtilt_deg: float = 6.0
    scenario: AerialScenario = AerialScenario.uma_av
    los_mode: LosMode = LosMode.draw
    shadow_fading: bool = False
    noise_psd_dbm_hz: float = -174.0
    ue_noise_figure_db: float = 7.0
    haps_altitude_m: float = Field(default=20000.0, gt=0)
    haps_carrier_ghz: float = Field(default=2.0, gt=0)
    haps_bandwidth_hz: float = Field(default=20e6, gt=0)
    haps_antenna_gain_dbi: float = 0.0
    haps_capacity_bps: float = Field(default=100e6, gt=0)
    rician_k_db: float = 15.0
    uav_tx_power_dbm: float = 23.0
    quota_per_node: int = Field(default=5, ge=1)
    handover_penalty_gamma: float = Field(default=0.5, ge=0, le=1)
    full_node_policy: FullNodePolicy = FullNodePolicy.soft_quota
