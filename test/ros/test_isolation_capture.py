"""While ROS processes talk, no DDS (RTPS) packet leaves the loopback interface.

tcpdump captures RTPS ports (7400 + 250 * domain + offsets) on loopback and on
every other interface that is up while a publisher/subscriber pair runs. The
loopback capture must see traffic (the capture works and the pair talked over
UDP); the others must see none.
"""

import os
import pathlib
import shutil
import subprocess
import sys
import time

import pytest

from proc import communicate, spawn, stop, wait_for_line

RTPS_FILTER = "udp and portrange 7400-32767"


def _interfaces_up():
    out = []
    for dev in sorted(os.listdir("/sys/class/net")):
        if dev == "lo":
            continue
        state = pathlib.Path(f"/sys/class/net/{dev}/operstate").read_text().strip()
        if state in ("up", "unknown"):
            out.append(dev)
    return out


@pytest.mark.ros
@pytest.mark.skipif(shutil.which("tcpdump") is None, reason="tcpdump not installed (apt-get install tcpdump)")
@pytest.mark.skipif(os.geteuid() != 0, reason="packet capture needs root")
def test_no_dds_traffic_leaves_loopback(tmp_path):
    devs = ["lo"] + _interfaces_up()
    caps = {}
    for dev in devs:
        pcap = tmp_path / f"{dev}.pcap"
        caps[dev] = (pcap, spawn(["tcpdump", "-i", dev, "-n", "-U", "-w", str(pcap), RTPS_FILTER]))
    for dev, (_, cap) in caps.items():  # attached: a late start would capture nothing and pass
        wait_for_line(cap, f"listening on {dev}", 30)
    env = dict(os.environ, FASTDDS_BUILTIN_TRANSPORTS="UDPv4")  # no shared memory: UDP must be visible
    smoke = [sys.executable, "-m", "blf_agent.smoke"]
    sub = spawn(smoke + ["sub", "--count", "10", "--timeout", "30"], env=env)
    pub = spawn(smoke + ["pub", "--count", "10", "--timeout", "30"], env=env)
    try:
        assert communicate(sub, 45)[0] == 0
        assert communicate(pub, 45)[0] == 0
    finally:
        stop(sub)
        stop(pub)
        time.sleep(0.5)
        for _, p in caps.values():
            stop(p)
    counts = {}
    for dev, (pcap, _) in caps.items():
        r = subprocess.run(["tcpdump", "-n", "-r", str(pcap)], capture_output=True, text=True, timeout=30)
        counts[dev] = len([ln for ln in r.stdout.splitlines() if ln.strip()])
    assert counts["lo"] > 0, f"capture saw no RTPS traffic on lo at all: {counts}"
    leaked = {d: n for d, n in counts.items() if d != "lo" and n}
    assert not leaked, f"RTPS packets left loopback: {leaked}"
