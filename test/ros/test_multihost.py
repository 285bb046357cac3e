"""Multi-host: the simulator and each agent on their own host (a network namespace).

The test builds its own network: a "switch" namespace holding a bridge, one
namespace per node joined to it by a veth pair, addresses that exist only inside
those namespaces (10.201.7.0/24). Fast DDS would use shared memory between
processes of one machine even across namespaces, so the UDP transport is forced
(FASTDDS_BUILTIN_TRANSPORTS=UDPv4) and discovery uses the subnet (multicast on
the bridge only). tcpdump on the bridge shows the RTPS traffic crossed the links.
The run must equal the single-host offline run bit for bit. Everything is
removed afterwards (deleting a namespace deletes its veth end and processes' links).
"""

import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from proc import communicate, spawn, stop, wait_for_line

from helpers import ROOT, measured_timing, read_table

CFG = ROOT / "config"
pytestmark = [
    pytest.mark.ros,
    pytest.mark.skipif(os.geteuid() != 0, reason="network namespaces need root"),
    pytest.mark.skipif(shutil.which("ip") is None, reason="iproute2 not installed"),
    pytest.mark.skipif(shutil.which("tcpdump") is None, reason="tcpdump not installed"),
]

SUBNET = "10.201.7"


def sh(*args):
    subprocess.run(list(args), check=True, capture_output=True, text=True, timeout=30)


class Network:
    """A bridge in its own namespace and one namespace ("host") per node."""

    def __init__(self, tag, hosts):
        self.tag = tag
        self.switch = f"blf{tag}sw"
        self.hosts = {h: f"blf{tag}{h}" for h in hosts}
        self.addr = {}

    def __enter__(self):
        sh("ip", "netns", "add", self.switch)
        sh("ip", "-n", self.switch, "link", "add", "br0", "type", "bridge")
        sh("ip", "-n", self.switch, "link", "set", "br0", "up")
        for k, (h, ns) in enumerate(self.hosts.items(), start=1):
            sh("ip", "netns", "add", ns)
            sh("ip", "-n", ns, "link", "set", "lo", "up")
            sh("ip", "link", "add", f"blf{self.tag}{k}a", "type", "veth", "peer", "name", f"blf{self.tag}{k}b")
            sh("ip", "link", "set", f"blf{self.tag}{k}a", "netns", ns)
            sh("ip", "link", "set", f"blf{self.tag}{k}b", "netns", self.switch)
            sh("ip", "-n", ns, "link", "set", f"blf{self.tag}{k}a", "name", "eth0")
            sh("ip", "-n", self.switch, "link", "set", f"blf{self.tag}{k}b", "master", "br0")
            sh("ip", "-n", self.switch, "link", "set", f"blf{self.tag}{k}b", "up")
            self.addr[h] = f"{SUBNET}.{10 + k}"
            sh("ip", "-n", ns, "addr", "add", f"{self.addr[h]}/24", "dev", "eth0")
            sh("ip", "-n", ns, "link", "set", "eth0", "up", "multicast", "on")
            sh("ip", "-n", ns, "route", "add", "224.0.0.0/4", "dev", "eth0")
        return self

    def __exit__(self, *exc):
        for ns in list(self.hosts.values()) + [self.switch]:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=30)

    def run(self, host, cmd, env, log):
        return spawn(
            ["ip", "netns", "exec", self.hosts[host], *cmd], env=env, stdout=open(log, "w"), stderr=subprocess.STDOUT
        )


def swarm_params(tmp_path, horizon, step_timeout):
    """Scenario 1 over *horizon* s and its shared parameter file (as blf-launch writes it, run id 0:
    the simulator draws one); returns (Scenario, path)."""
    from blf_core.scenario.config import load_scenario
    from blf_sim.plan import shared_parameters

    sets = [f"horizon={horizon}"]
    scn = load_scenario(CFG / "s1_distributed.yaml", sets)
    pfile = tmp_path / "params.yaml"
    pfile.write_text(yaml.safe_dump(shared_parameters(scn, CFG / "s1_distributed.yaml", 0, step_timeout, sets)))
    return scn, pfile


def run_swarm(net, scn, pfile, tmp_path, env, timeout):
    """The simulator and one agent per host of *net*, started in their namespaces; waits at
    most *timeout* s for the simulator, stops every process; returns its exit code."""
    procs = []
    try:
        sim = net.run(
            "sim",
            [
                sys.executable,
                "-m",
                "blf_sim.sim_node",
                "--ros-args",
                "--params-file",
                str(pfile),
                "-p",
                f"out_dir:={tmp_path / 'run'}",
                "-p",
                f"startup_timeout:={float(timeout) / 2}",
            ],
            env,
            tmp_path / "sim.log",
        )
        procs.append(sim)
        for a in scn.graph.agent_ids:
            procs.append(
                net.run(
                    f"a{a}",
                    [
                        sys.executable,
                        "-m",
                        "blf_agent.agent_node",
                        "--ros-args",
                        "--params-file",
                        str(pfile),
                        "-p",
                        f"agent_id:={a}",
                    ],
                    env,
                    tmp_path / f"agent{a}.log",
                )
            )
        code = communicate(sim, timeout)[0]
        for p in procs[1:]:
            communicate(p, 30)
        return code
    finally:
        for p in procs:
            stop(p)


def equals_offline(scn, tmp_path):
    """The run record in tmp_path/run equals the offline run of *scn* bit for bit; raises an
    AssertionError naming the shapes or the first row that differs."""
    from blf_core.engine import run

    run(scn, tmp_path / "offline", progress=False)
    a = read_table(tmp_path / "run")
    b = read_table(tmp_path / "offline")
    assert a.shape == b.shape, f"rows x columns: swarm {a.shape}, offline {b.shape}"
    same = np.all((a == b) | (np.isnan(a) & np.isnan(b)), axis=1)
    assert same.all(), f"first row that differs: {int(np.argmin(same))} of {len(same)}"
    return True


@pytest.mark.timeout(300)
def test_swarm_across_network_namespaces_equals_the_single_host_run(tmp_path):
    scn, pfile = swarm_params(tmp_path, 1, 20.0)
    env = dict(os.environ, FASTDDS_BUILTIN_TRANSPORTS="UDPv4", ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET")
    hosts = ["sim", "a1", "a2", "a3"]
    tag = f"{os.getpid() % 10000}"
    with Network(tag, hosts) as net:
        pcap = tmp_path / "bridge.pcap"
        cap = spawn(
            [
                "ip",
                "netns",
                "exec",
                net.switch,
                "tcpdump",
                "-i",
                "br0",
                "-n",
                "-U",
                "-w",
                str(pcap),
                "udp and portrange 7400-32767",
            ]
        )
        wait_for_line(cap, "listening on br0", 30)  # attached before any traffic starts
        try:
            code = run_swarm(net, scn, pfile, tmp_path, env, 200)
        finally:
            time.sleep(0.5)
            stop(cap)
        assert code == 0, (tmp_path / "sim.log").read_text()[-2000:]
        r = subprocess.run(["tcpdump", "-n", "-r", str(pcap)], capture_output=True, text=True, timeout=60)
        seen = {
            h: sum(1 for ln in r.stdout.splitlines() if f" {ip}." in ln.split(">")[0]) for h, ip in net.addr.items()
        }
    print("RTPS packets per host on the bridge:", seen)
    # every host sent RTPS traffic over the links (not shared memory)
    assert set(seen) == set(hosts), seen
    assert all(n > 50 for n in seen.values()), seen
    assert equals_offline(scn, tmp_path)
    # nothing of the test network is left
    left = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert f"blf{tag}" not in left


def add_loss(ns, percent):
    """An nftables rule in namespace *ns*: every UDP datagram it sends on eth0 is dropped with
    probability *percent* %, before the wire (the DDS stack sees real lost datagrams). The
    table lives in the namespace and goes with it."""
    sh("ip", "netns", "exec", ns, "nft", "add", "table", "inet", "blfloss")
    sh(
        "ip",
        "netns",
        "exec",
        ns,
        "nft",
        "add",
        "chain",
        "inet",
        "blfloss",
        "out",
        "{ type filter hook output priority 0 ; }",
    )
    sh(
        "ip",
        "netns",
        "exec",
        ns,
        "nft",
        "add",
        "rule",
        "inet",
        "blfloss",
        "out",
        "oifname",
        "eth0",
        "meta",
        "l4proto",
        "udp",
        "numgen",
        "random",
        "mod",
        "1000",
        "<",
        str(int(percent * 10)),
        "counter",
        "drop",
    )


def dropped(ns):
    out = subprocess.run(
        ["ip", "netns", "exec", ns, "nft", "list", "chain", "inet", "blfloss", "out"],
        capture_output=True,
        text=True,
        timeout=30,
    ).stdout
    return sum(int(n) for n in __import__("re").findall(r"counter packets (\d+)", out))


@pytest.mark.timeout(400)
@pytest.mark.skipif(shutil.which("nft") is None, reason="nftables not installed (apt-get install nftables)")
@pytest.mark.slow
def test_datagrams_lost_on_the_wire_are_retransmitted_and_change_nothing(tmp_path):
    """1 % of every host's UDP datagrams dropped by nftables on its link (this kernel has no
    netem): reliable DDS retransmits what was lost, the lockstep only waits, and the record
    equals the single-host run bit for bit."""
    scn, pfile = swarm_params(tmp_path, 0.5, 30.0)
    env = dict(os.environ, FASTDDS_BUILTIN_TRANSPORTS="UDPv4", ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET")
    hosts = ["sim", "a1", "a2", "a3"]
    tag = f"{(os.getpid() + 1) % 10000}"
    with Network(tag, hosts) as net:
        for ns in net.hosts.values():
            add_loss(ns, 1.0)
        t0 = time.monotonic()
        code = run_swarm(net, scn, pfile, tmp_path, env, 330)
        wall = time.monotonic() - t0
        lost = {h: dropped(ns) for h, ns in net.hosts.items()}
    print(f"datagrams dropped on the links: {lost}; run {wall:.1f} s")
    assert code == 0, f"exit {code} after {wall:.1f} s: " + (tmp_path / "sim.log").read_text()[-2000:]
    assert sum(lost.values()) > 0, (lost, wall)  # the rule did drop datagrams of the run
    assert equals_offline(scn, tmp_path)
    left = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert f"blf{tag}" not in left


ROBUST = "s1_distributed_robust.yaml"
"""The main job's scenario and form (the paper form's fragility under timing noise is the
robustness studies' subject, not this transport test's)."""


@pytest.mark.timeout(400)
@pytest.mark.skipif(shutil.which("nft") is None, reason="nftables not installed (apt-get install nftables)")
@pytest.mark.slow
def test_real_time_swarm_with_best_effort_links_flies_through_lost_datagrams(tmp_path):
    """Real time across the namespaces, consensus best effort (depth 1): 5 % of every agent
    host's UDP datagrams dropped on its link are consensus messages that never arrive (no
    retransmission) or controls that reliable DDS resends late. Nobody waits: the run
    completes, holds every barrier, and tracks as the offline asynchronous engine with 5 %
    consensus loss and the run's measured timing (helpers.measured_timing: tick lateness, and
    delivery delays with the resends in them) does: the position RMSE within 10 % of the seeds'
    mean (the robust form's RMSE is mostly its initial shift, planned from each agent's first
    state), and the steady-state error below the main job's 5 mm in every run. (The
    steady-state error itself, about 1 mm here, is compared with that bound, not with the
    seeds' mean: at that scale the host's timing noise is most of it.)"""
    from blf_core.scenario.config import load_scenario
    from blf_core.engine import run
    from blf_sim.plan import shared_parameters

    sets = ["horizon=10", "timing.mode=realtime", "timing.qos=best_effort"]
    scn = load_scenario(CFG / ROBUST, sets)
    pfile = tmp_path / "params.yaml"
    # a run id for every node, as blf-launch gives: with best-effort state links an agent may lose the
    # state of step 0, and without a run id of its own it would refuse the run it then finds going
    run_id = 1 + os.getpid() % 100000
    pfile.write_text(yaml.safe_dump(shared_parameters(scn, CFG / ROBUST, run_id, 20.0, sets)))
    env = dict(os.environ, FASTDDS_BUILTIN_TRANSPORTS="UDPv4", ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET")
    tag = f"{(os.getpid() + 2) % 10000}"
    with Network(tag, ["sim", "a1", "a2", "a3"]) as net:
        for h in ("a1", "a2", "a3"):
            add_loss(net.hosts[h], 5.0)
        code = run_swarm(net, scn, pfile, tmp_path, env, 330)
        lost = {h: dropped(net.hosts[h]) for h in ("a1", "a2", "a3")}
    assert code == 0, (tmp_path / "sim.log").read_text()[-2000:]
    assert all(v > 0 for v in lost.values()), lost
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["completed"] and m["timing"]["qos"] == "best_effort"
    timing = measured_timing(tmp_path / "run")  # the run's tick lateness and delivery, resends included
    offline = [
        run(
            load_scenario(
                CFG / ROBUST,
                [s.replace("realtime", "async") for s in sets]
                + timing
                + ["timing.loss=bernoulli:0.05", f"timing.seed={k}"],
            ),
            tmp_path / f"offline{k}",
            progress=False,
        )
        for k in range(3)
    ]
    for k, v in m["min_barrier_margin"].items():
        assert v > 0 and all(o["min_barrier_margin"][k] > 0 for o in offline), k
    mean = float(np.mean([o["rmse_position_m"]["mean"] for o in offline]))
    got = m["rmse_position_m"]["mean"]
    assert abs(got - mean) <= 0.10 * mean, (got, mean)
    for r in [m] + offline:  # the main job's steady-state figure, 5 mm, holds through the losses
        assert max(r["steady_state_error_m"]["per_agent"].values()) < 5e-3, r["steady_state_error_m"]
    left = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert f"blf{tag}" not in left
