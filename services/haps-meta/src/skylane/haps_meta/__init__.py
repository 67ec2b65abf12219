"""skylane.haps_meta: The HAPS meta-controller: Offload / Recall / Idle on the slow timescale."""
