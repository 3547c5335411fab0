"""fpc_bench_delivery: how many stereo pairs from a camera driver in a plain environment reach fpc_vo's
input callbacks, per QoS and transport setting of the node's subscription.

The driver is a separate process as a user's would be: no FASTRTPS_DEFAULT_PROFILES_FILE (unless a
way gives it one), default QoS (reliable, keep last 10; ``--driver-qos sensor_data`` for a
best-effort driver), KITTI-size images (1242x375 mono8 or rgb8) left and right back to back at
``--rate``. It starts streaming once both topics are matched and ``--settle`` seconds have passed
(the steady state a node sees after it has come up). The receiving process runs fpc_vo's own input
side (fpc_ros/ros/inputs.py StereoInput with the node's parameters and, as the node does, the
project's Fast DDS profile unless a way leaves it out) and counts what its callbacks got.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from fpc_ros.errors import InputError, cli_main, number_arg

EXAMPLE = """example:
  nice -n 5 python -m fpc_ros.tools.bench_delivery --pairs 100 --rate 10 --encoding mono8
  nice -n 5 python -m fpc_ros.tools.bench_delivery --ways default reliable --encoding rgb8 --json out/delivery.json
"""
PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
ENCODINGS = {"mono8": 1, "rgb8": 3}
#: the largest ROS domain id Fast DDS takes with its default ports
MAX_DOMAIN_ID = 232


@dataclass(frozen=True)
class Way:
    """One setting: the node's parameters, whether the node process uses the project's profile, and
    whether the driver process is given it."""

    name: str
    text: str
    node_params: dict = field(default_factory=dict)
    node_profile: bool = True
    driver_profile: bool = False


WAYS = {w.name: w for w in (
    Way("default", "node defaults (image_qos auto), profile on the node's side only"),
    Way("sensor_data", "node.image_qos sensor_data (best effort), profile on the node's side only",
        {"node.image_qos": "sensor_data"}),
    Way("reliable", "node.image_qos reliable, profile on the node's side only", {"node.image_qos": "reliable"}),
    Way("sensor_data_no_profile", "node.image_qos sensor_data without the profile (builtin transports on both sides)",
        {"node.image_qos": "sensor_data"}, node_profile=False),
    Way("default_no_profile", "node defaults (auto) without the profile", node_profile=False),
    Way("sensor_data_driver_profile", "node.image_qos sensor_data; the driver started with "
        "FASTRTPS_DEFAULT_PROFILES_FILE=<the profile>", {"node.image_qos": "sensor_data"}, driver_profile=True),
)}


def _plain_env(domain: int) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in PROFILE_VARS}
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    return env


# --- the two processes ----------------------------------------------------------------------------
def run_driver(a) -> int:
    """The camera driver: publish ``a.pairs`` pairs at ``a.rate`` once both topics are matched."""
    import numpy as np
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Image

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=a.domain_id)
    node = rclpy.create_node("camera_driver", context=ctx)
    qos = qos_profile_sensor_data if a.driver_qos == "sensor_data" else 10
    pubs = [node.create_publisher(Image, f"stereo/{s}/image_raw", qos) for s in ("left", "right")]
    ch = ENCODINGS[a.encoding]
    rng = np.random.default_rng(0)
    msgs = []
    for side in ("left", "right"):
        img = rng.integers(0, 256, (a.height, a.width, ch) if ch > 1 else (a.height, a.width), dtype=np.uint8)
        msgs.append(Image(height=a.height, width=a.width, encoding=a.encoding, is_bigendian=0, step=a.width * ch,
                          data=img.tobytes()))
        msgs[-1].header.frame_id = f"camera_{side}_optical"
    end = time.monotonic() + a.timeout
    while not all(p.get_subscription_count() > 0 for p in pubs):
        if time.monotonic() > end:
            print(json.dumps({"error": "no subscriber matched"}), flush=True)
            return 1
        time.sleep(0.02)
    time.sleep(a.settle)
    t0 = time.monotonic()
    for k in range(a.pairs):
        delay = t0 + k / a.rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        stamp_ns = 1_000_000_000 + int(k * 1e9 / a.rate)
        for p, m in zip(pubs, msgs):
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
            p.publish(m)
    time.sleep(a.linger)
    print(json.dumps({"sent": a.pairs}), flush=True)
    node.destroy_node()
    ctx.try_shutdown()
    return 0


def run_receiver(a) -> int:
    """fpc_vo's input side with the node's parameters (``a.param`` NAME=VALUE overrides); prints READY,
    then the counts as JSON when the file ``a.done`` appears (or ``a.timeout`` passes)."""
    import rclpy

    from fpc_ros.ros import params as pm
    from fpc_ros.ros.diagnostics import COUNTERS
    from fpc_ros.ros.inputs import StereoInput

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=a.domain_id)
    node = rclpy.create_node("fpc_vo", context=ctx)
    s = {name: spec.default for name, spec in pm.NODE_PARAMS.items()}
    for p in a.param:
        name, value = p.split("=", 1)
        s[name] = value
    counters = dict.fromkeys(COUNTERS, 0)
    inputs = StereoInput(node, s, counters)
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    print("READY", flush=True)
    end = time.monotonic() + a.timeout
    while not Path(a.done).exists() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    pc = inputs.pairer.counters
    print(json.dumps({"left": pc.received["left"], "right": pc.received["right"], "paired": pc.paired,
                      "dds_lost_left": counters["dds_lost_left"], "dds_lost_right": counters["dds_lost_right"]}),
          flush=True)
    ex.shutdown(timeout_sec=1.0)
    node.destroy_node()
    ctx.try_shutdown()
    return 0


# --- the measurement ------------------------------------------------------------------------------
def measure(way: Way, pairs: int = 100, rate: float = 10.0, width: int = 1242, height: int = 375,
            encoding: str = "mono8", driver_qos: str = "default", domain: int = 0, settle_s: float = 2.0,
            timeout_s: float = 120.0) -> dict:
    """Run the driver and the receiving side for ``way`` once; the counts with received fractions."""
    from fpc_ros.ros import transport
    me = [sys.executable, "-m", "fpc_ros.tools.bench_delivery"]
    common = ["--domain-id", str(domain), "--timeout", str(timeout_s)]
    node_env = _plain_env(domain)
    if way.node_profile:
        transport.default_env(node_env)       # as fpc_vo's main does before its first participant
    driver_env = _plain_env(domain)
    if way.driver_profile:
        driver_env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(transport.profile_path())
    with tempfile.TemporaryDirectory(prefix="fpc_delivery_") as tmp:
        done = Path(tmp) / "done"
        rx = subprocess.Popen(me + ["--role", "receiver", "--done", str(done), *common,
                                    *sum((["--param", f"{k}={v}"] for k, v in way.node_params.items()), [])],
                              env=node_env, stdout=subprocess.PIPE, text=True)
        try:
            if rx.stdout.readline().strip() != "READY":
                raise InputError(f"way '{way.name}': the receiving process did not start")
            tx = subprocess.run(me + ["--role", "driver", "--pairs", str(pairs), "--rate", str(rate),
                                      "--width", str(width), "--height", str(height), "--encoding", encoding,
                                      "--driver-qos", driver_qos, "--settle", str(settle_s), *common],
                                env=driver_env, capture_output=True, text=True, timeout=timeout_s + 60)
            sent = json.loads(tx.stdout.strip().splitlines()[-1]) if tx.stdout.strip() else {"error": tx.stderr[-300:]}
            if "error" in sent:
                raise InputError(f"way '{way.name}': the driver failed: {sent['error']}")
            done.touch()
            got = json.loads(rx.communicate(timeout=30)[0].strip().splitlines()[-1])
        finally:
            if rx.poll() is None:
                rx.kill()
                rx.wait(5)
    got.update(way=way.name, text=way.text, sent=pairs, encoding=encoding, size=f"{width}x{height}",
               driver_qos=driver_qos, rate_hz=rate)
    for k in ("left", "right", "paired"):
        got[f"{k}_pct"] = 100.0 * got[k] / pairs
    return got


def table(rows: list[dict]) -> str:
    lines = ["| way | driver QoS | images | left received | right received | pairs | lost |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['text']} | {r['driver_qos']} | {r['size']} {r['encoding']} | {r['left']}/{r['sent']} | "
                     f"{r['right']}/{r['sent']} | {r['paired']}/{r['sent']} ({r['paired_pct']:.0f} %) | "
                     f"{100.0 - r['paired_pct']:.0f} % |")
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fpc_bench_delivery", description=__doc__.split("\n\n")[0], epilog=EXAMPLE,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--ways", nargs="+", choices=list(WAYS), default=list(WAYS), help="settings to measure (default all)")
    p.add_argument("--pairs", type=number_arg(int, 1, 100000), default=100)
    p.add_argument("--rate", type=number_arg(float, 0.1, 1000.0), default=10.0, help="pairs per second (default 10)")
    p.add_argument("--width", type=number_arg(int, 8, 8192), default=1242)
    p.add_argument("--height", type=number_arg(int, 8, 8192), default=375)
    p.add_argument("--encoding", choices=list(ENCODINGS), default="mono8")
    p.add_argument("--driver-qos", choices=("default", "sensor_data"), default="default",
                   help="the driver's publisher QoS: rclpy's default (reliable, depth 10) or sensor data (best effort)")
    p.add_argument("--settle", type=number_arg(float, 0, 60), default=2.0,
                   help="seconds the driver waits after matching before it streams (default 2)")
    p.add_argument("--domain-id", type=number_arg(int, 0, MAX_DOMAIN_ID), default=None,
                   help="ROS domain (default: ROS_DOMAIN_ID, or 0)")
    p.add_argument("--timeout", type=number_arg(float, 1, 3600), default=120.0, help=argparse.SUPPRESS)
    p.add_argument("--json", type=Path, help="also write the rows here (atomically)")
    # the two processes' own options
    p.add_argument("--role", choices=("driver", "receiver"), help=argparse.SUPPRESS)
    p.add_argument("--param", action="append", default=[], help=argparse.SUPPRESS)
    p.add_argument("--done", help=argparse.SUPPRESS)
    p.add_argument("--linger", type=float, default=2.0, help=argparse.SUPPRESS)
    return p


@cli_main
def main(argv=None) -> int:
    a = _parser().parse_args(argv)
    if a.domain_id is None:
        from fpc_ros.tools.bench_node import domain_from_env
        a.domain_id = domain_from_env()
    if a.role == "driver":
        return run_driver(a)
    if a.role == "receiver":
        return run_receiver(a)
    rows = []
    for name in a.ways:
        rows.append(measure(WAYS[name], a.pairs, a.rate, a.width, a.height, a.encoding, a.driver_qos, a.domain_id,
                            a.settle, a.timeout))
        print(f"{name}: {rows[-1]['paired']}/{a.pairs} pairs", file=sys.stderr, flush=True)
    print(table(rows))
    if a.json is not None:
        from fpc_ros.core.fileio import write_text_atomic
        write_text_atomic(a.json, json.dumps({"rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
