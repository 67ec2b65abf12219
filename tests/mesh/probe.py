"""A bus client for the meshed-router tests, run inside a namespace (``ip netns exec``) as its own process:

    python probe.py CONFIG subscribe EPISODE SECONDS   every EpisodeStatus seen on the episode's key, one JSON line each
    python probe.py CONFIG forge EPISODE               publish a "completed" status for the episode (10 times, 1 s)
    python probe.py CONFIG start EPISODE               ask the sims to start the episode; prints what came back
    python probe.py CONFIG alive                       the liveliness tokens this client sees

CONFIG is a Zenoh JSON5 file (the client's endpoint, credentials, TLS). The last line printed is one JSON object
with the outcome; a session the router refuses prints {"open": "<error>"} and exits 2.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from skylane.bus import Bus, BusError, BusSettings
from skylane.schemas import EpisodeAck, EpisodeStart, EpisodeState, EpisodeStatus, keys, scenarios


def main(argv: list[str]) -> int:
    config, cmd, *args = argv
    try:
        bus = Bus(BusSettings(config_file=Path(config)), name="probe")
    except BusError as exc:
        print(json.dumps({"open": str(exc)}), flush=True)
        return 2
    try:
        if cmd == "subscribe":
            ep, seconds = args[0], float(args[1])
            seen: list[str] = []

            def on(st: EpisodeStatus, _k: str) -> None:
                seen.append(st.state.value)
                print(json.dumps({"state": st.state.value, "tick": st.tick, "reason": st.reason}), flush=True)

            bus.subscribe(keys.status(ep), EpisodeStatus, on)
            print(json.dumps({"subscribed": keys.status(ep)}), flush=True)
            time.sleep(seconds)
            print(json.dumps({"count": len(seen), "states": seen}), flush=True)
        elif cmd == "forge":
            ep = args[0]
            for _ in range(10):
                bus.publish(
                    keys.status(ep), EpisodeStatus(episode_id=ep, state=EpisodeState.completed, reason="forged")
                )
                time.sleep(0.1)
            print(json.dumps({"forged": 10}), flush=True)
        elif cmd == "start":
            sc = scenarios.load("default").model_copy(update={"n_uavs": 2, "duration_s": 1.0})
            try:
                ack = bus.request(keys.ctl("start"), EpisodeStart(episode_id=args[0], scenario=sc), EpisodeAck, 3.0)
                print(json.dumps({"start": "accepted" if ack.accepted else f"refused: {ack.detail}"}), flush=True)
            except BusError as exc:
                print(json.dumps({"start": type(exc).__name__, "detail": str(exc)}), flush=True)
        elif cmd == "alive":
            print(json.dumps({"alive": sorted(bus.alive(keys.alive_all(), timeout_s=2.0))}), flush=True)
        else:
            raise SystemExit(f"unknown command {cmd!r}")
    finally:
        bus.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
