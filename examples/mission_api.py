#!/usr/bin/env python3
"""A mission flown from Python on a running swarm (blf_ros.swarm, the mission API).

Start the swarm first, in real time, on its own ROS domain, for example

    blf-launch config/mission_demo.yaml --timing realtime --domain-id 42 --out runs/api

then, in another shell with the same ROS_DOMAIN_ID (and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST):

    python examples/mission_api.py

Each command is flown first on the simulator's twin of the swarm; a refused one raises
CommandRefused with the reason (which barrier, when, and a duration that holds), and the swarm
flies on untouched. The script ends after the landing.
"""

import sys

from blf_core.errors import BlfError
from blf_ros.swarm import CommandRefused, Swarm

WIDE = [[1.5, 0.0, 0.0], [-0.75, 1.299038105676658, 0.0], [-0.75, -1.299038105676658, 0.0]]


def main():
    with Swarm(timeout=30.0) as swarm:
        print(f"run {swarm.run_id} at t = {swarm.t:.2f} s")
        print("takeoff:", swarm.takeoff(1.5, duration=3.0))
        try:
            swarm.go_to([10.0, 0.0, 1.5], duration=1.0)  # too fast: the prediction refuses it
        except CommandRefused as exc:
            print("refused as expected:", exc)
        print("formation:", swarm.formation(WIDE, duration=3.0))
        print("go_to:", swarm.go_to([1.0, 0.5, 1.5], speed=0.5))
        print("land:", swarm.land(duration=4.0))
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except BlfError as exc:
        print(f"mission_api: error: {exc}", file=sys.stderr)
        sys.exit(1)
