"""Wire cost of one lockstep tick's messages at M UAVs: bytes, encode and decode (validation) per message.

    .venv/bin/python bench/codec.py [--n-uavs 30] [--n 2000]

Prints JSON. The messages are those of a tick: the runner's ChannelStepRequest (positions and the last
tele actions), the channel's NetworkState (from a real ChannelModel step), one host's ObservationBatch
(with TeleHints, as bench/agent_host.py builds it) and its ActionBatch. Encode/decode are the bus's own
(`skylane.bus.session.encode` / `decode`: JSON, validated on the way in); median µs per call.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
from agent_host import batches

from skylane.bus.session import decode, encode
from skylane.channel.model import ChannelModel, encode_tele_actions
from skylane.schemas import ActionBatch, ChannelStepRequest, ScenarioConfig, TeleAction, TeleKind, scenarios


def median_us(fn, n: int) -> float:
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return round(float(np.median(ts)) * 1e6, 1)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n-uavs", type=int, default=30)
    ap.add_argument("--n", type=int, default=2000)
    args = ap.parse_args()
    m, rng = args.n_uavs, np.random.default_rng(0)
    data = scenarios.load("default").model_dump()
    data.update(n_uavs=m)
    sc = ScenarioConfig.model_validate(data)
    channel = ChannelModel(sc.episode_channel(), m, seed=0)
    pos = rng.uniform((0, 0, 120), (1000, 1000, 250), (m, 3))
    tele = [TeleAction(kind=TeleKind.handover, target_bs=i % 4) if i % 7 == 0 else TeleAction() for i in range(m)]
    channel.step(pos)
    channel.step(pos, tele)
    kind, target = encode_tele_actions(tele, m)
    msgs = {
        "ChannelStepRequest": ChannelStepRequest(
            episode_id="bench", tick=1, positions_m=pos, tele_kind=kind, tele_target=target,
            active=np.ones(m, dtype=bool),
        ),
        "NetworkState": channel.to_message("bench", 1),
        "ObservationBatch": batches(m, 2, rng)[1],
        "ActionBatch": ActionBatch(
            episode_id="bench", tick=1, uav_ids=list(range(m)), rpm=rng.uniform(4000, 6000, (m, 4)),
            tele_kind=kind, tele_target=target,
        ),
    }  # fmt: skip
    out: dict = {"bench": "codec", "n_uavs": m, "load_avg_1m": os.getloadavg()[0], "messages": {}}
    for name, msg in msgs.items():
        raw, model = encode(msg), type(msg)
        out["messages"][name] = {
            "bytes": len(raw),
            "encode_us": median_us(lambda msg=msg: encode(msg), args.n),
            "decode_us": median_us(lambda raw=raw, model=model: decode(model, raw), args.n),
        }
    v = out["messages"].values()
    out["per_tick_us"] = round(sum(x["encode_us"] + x["decode_us"] for x in v), 1)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
