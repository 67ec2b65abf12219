"""Load every numba kernel of a service once, at image build time, so that a container's start loads them.

    python warm_up.py SERVICE        (channel | memory-store | sim | uav-agent)

Run by the Dockerfiles AFTER ``USER skylane``: numba keeps a cache only where it may write, and the package
directory belongs to root, so the machine code lands in the service user's ~/.cache/numba, where the same user
finds it when the container starts. Without it every container compiled its kernels on start or on its first
episode (tens of seconds on a loaded machine: the uav-agent's decoder then missed the sim's 15 s assignment
deadline). numba specializes on argument types, not values, so each call below uses the types of the service's
own calls (the warm-ups the services run themselves). On another CPU model numba compiles again.
"""

from __future__ import annotations

import sys


def channel() -> None:
    from skylane.channel.model import ChannelModel
    from skylane.schemas import ChannelConfig

    ChannelModel(ChannelConfig(), 1)


def memory_store() -> None:
    from skylane.memory_store.exact import warm_up

    warm_up()


def sim() -> None:
    from skylane.schemas import PhysicsBackend
    from skylane.sim.world import warm_up

    for backend in PhysicsBackend:  # what SimService.on_start loads
        warm_up(backend, "default")


def uav_agent() -> None:
    from skylane.schemas import DroneModel
    from skylane.uav_agent.decoder import MotionDecoder
    from skylane.uav_agent.host_kernel import warm_up

    warm_up(4)  # the host's kernels, as HostEpisode loads them at assignment
    # The decoder loads its kernel when it is built (at assignment). The drone comes from the sim at run time;
    # any valid parameters give the kernel the same types.
    drone = DroneModel(
        name="warm-up",
        mass_kg=1.5,
        arm_length_m=0.25,
        inertia_kgm2=(0.03, 0.03, 0.05),
        kf_n_per_rpm2=1.0e-7,
        km_nm_per_rpm2=1.5e-9,
        prop_radius_m=0.12,
        rpm_min=1000.0,
        rpm_max=10000.0,
        drag_coeff_n_s_per_m=(0.1, 0.1, 0.2),
        ground_effect_coeff=1.0,
    )
    MotionDecoder(drone, 2, 0.05, no_fly_zones=[(0.0, 0.0, 50.0, 100.0)])


SERVICES = {"channel": channel, "memory-store": memory_store, "sim": sim, "uav-agent": uav_agent}


def main(argv: list[str]) -> int:
    if len(argv) != 1 or argv[0] not in SERVICES:
        print(f"usage: python warm_up.py {{{' | '.join(SERVICES)}}}", file=sys.stderr)
        return 2
    SERVICES[argv[0]]()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
