"""Run a script again inside a network namespace of its own, whose loopback carries
multicast: python-can's udp_multicast then works between the script's processes and nothing
else on the machine hears them. Needs root and iproute2."""

import os
import shutil
import subprocess
import sys
import uuid


def available() -> bool:
    return os.geteuid() == 0 and shutil.which("ip") is not None


def in_namespace(script: str, argv) -> int:
    """``script argv... --inside`` in a fresh namespace (deleted afterwards); its exit status."""
    ns = f"fl{uuid.uuid4().hex[:6]}"
    setup = [["ip", "netns", "add", ns], ["ip", "-n", ns, "link", "set", "lo", "up"],
             ["ip", "-n", ns, "link", "set", "lo", "multicast", "on"],
             ["ip", "-n", ns, "route", "add", "224.0.0.0/4", "dev", "lo"]]
    try:
        for c in setup:
            subprocess.run(c, check=True, capture_output=True)
        return subprocess.call(["ip", "netns", "exec", ns, sys.executable, script, *argv, "--inside"])
    finally:
        subprocess.run(["ip", "netns", "del", ns], capture_output=True)
