"""Learner and actors on two hosts: two network namespaces joined by a veth pair.

The learner listens on its namespace's veth address (not loopback) with usrpwd auth; the
actors run in the other namespace. Needs root (``ip netns``); skipped with the reason
otherwise. Every wait is bounded.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from test_distributed import TINY

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
pytestmark = pytest.mark.timeout(180)


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20)


@pytest.fixture
def two_hosts():
    """(learner_ns, actor_ns, learner_address); torn down afterwards."""
    if shutil.which("ip") is None:
        pytest.skip("needs the ip command (iproute2)")
    if os.geteuid() != 0:
        pytest.skip("needs root to create network namespaces (ip netns add)")
    tag = f"{os.getpid() % 100000}"
    ln, an = f"msarL{tag}", f"msarA{tag}"
    net = 16 + os.getpid() % 200
    la, aa = f"10.231.{net}.1", f"10.231.{net}.2"
    r = _ip("netns", "add", ln)
    if r.returncode != 0:
        pytest.skip(f"ip netns add is not permitted here: {r.stderr.strip()}")
    try:
        _ip("netns", "add", an).check_returncode()
        for cmd in (["link", "add", f"vl{tag}", "type", "veth", "peer", "name", f"va{tag}"],
                    ["link", "set", f"vl{tag}", "netns", ln], ["link", "set", f"va{tag}", "netns", an],
                    ["-n", ln, "addr", "add", f"{la}/24", "dev", f"vl{tag}"],
                    ["-n", an, "addr", "add", f"{aa}/24", "dev", f"va{tag}"],
                    ["-n", ln, "link", "set", f"vl{tag}", "up"], ["-n", an, "link", "set", f"va{tag}", "up"],
                    ["-n", ln, "link", "set", "lo", "up"], ["-n", an, "link", "set", "lo", "up"]):
            r = _ip(*cmd)
            if r.returncode != 0:
                pytest.skip(f"cannot set up the veth pair (ip {' '.join(cmd)}): {r.stderr.strip()}")
        yield ln, an, la
    finally:
        _ip("netns", "del", ln)
        _ip("netns", "del", an)


def test_learner_and_actors_on_two_hosts_with_auth(two_hosts, tmp_path):
    ln, an, addr = two_hosts
    ep = f"tcp/{addr}:7447"
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY.format(max_steps=200_000, window=10_000, threshold=5000.0, count=50))
    (tmp_path / "users.txt").write_text("host2:long-secret\n")
    (tmp_path / "good.txt").write_text("host2:long-secret\n")
    (tmp_path / "bad.txt").write_text("host2:wrong-secret\n")
    runs = tmp_path / "runs"
    procs: list[subprocess.Popen] = []

    def start(ns: str, log: str, *args: str) -> subprocess.Popen:
        p = subprocess.Popen(["ip", "netns", "exec", ns, PY, *args], cwd=ROOT,
                             stdout=open(tmp_path / log, "wb"), stderr=subprocess.STDOUT)
        procs.append(p)
        return p

    def actors(log: str, cred: str, prefix: str) -> subprocess.Popen:
        return start(an, log, "-m", "actors", "--connect", ep, "--run-id", "t", "--num-actors", "1",
                     "--envs-per-actor", "2", "--horizon", "32", "--auth", str(tmp_path / cred),
                     "--actor-prefix", prefix, "--status-every", "0.5", "--no-restart")

    try:
        learner = start(ln, "learner.log", "-m", "learner", "--config", str(cfg), "--run-id", "t",
                        "--runs-dir", str(runs), "--listen", ep, "--auth", str(tmp_path / "users.txt"), "--quiet")
        actors("good.log", "good.txt", "host2")
        t_bad = time.time()
        actors("bad.log", "bad.txt", "host2-bad")
        metrics = runs / "t" / "metrics.jsonl"
        said = f"no session with {ep}: unreachable or credentials refused"
        end = time.monotonic() + 120
        lines: list[dict] = []
        while time.monotonic() < end and learner.poll() is None:
            if metrics.is_file():
                lines = [json.loads(x) for x in metrics.read_text().splitlines() if x.strip()]
            if len(lines) >= 3 and said in (tmp_path / "bad.log").read_text():
                break
            time.sleep(0.5)
        logs = "\n".join((tmp_path / f).read_text(errors="replace")[-2000:] for f in ("learner.log", "good.log", "bad.log"))
        assert len(lines) >= 3, "the authorised actor on the other host trains\n" + logs
        seen = set().union(*(set(x["per_actor_samples"]) for x in lines))
        assert "host2-0" in seen and "host2-bad-0" not in seen, seen
        assert lines[-1]["version"] >= 3 and lines[-1]["env_steps"] > 0
        bad_log = (tmp_path / "bad.log").read_text()
        assert said in bad_log, bad_log
        # it says so within seconds of starting (the first line's timestamp; python startup included)
        stamp = re.search(r"^(\S+ \S+),\d+ .*" + re.escape(said), bad_log, re.M).group(1)
        delay = time.mktime(time.strptime(stamp, "%Y-%m-%d %H:%M:%S")) - t_bad
        assert delay < 20, f"took {delay:.0f} s to say the session was refused"
        # the learner listened on the veth address only (not loopback), and the other host reached it there
        assert lines[-1]["listen"] == ep and not addr.startswith("127.")
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
