"""Rate-step response of ArduCopter's inner loop against the training vehicle's (minesar/sim/uav.py).

    python -m deploy.rate_step [--physics json|quad] [--axis roll|pitch|yaw] [--rate 1.0] [--steps 3] [--json OUT]

ArduCopter SITL (the real firmware) in GUIDED_NOGPS, GUID_OPTIONS=8, ATC_ANGLE_BOOST=0, hovering
on SET_ATTITUDE_TARGET (type_mask 128) at 50 Hz, gets body-rate steps (``--axis``, roll by default) of ``--rate`` rad/s for
0.3 s (then back to 0); ATTITUDE is streamed at 100 Hz. Physics: ``json`` = deploy.quad's
motor-level body (what the mine flights use) served here as the JSON backend; ``quad`` =
ArduPilot's own SITL quad (another body, the firmware's default tuning target).
Per step: delay (to 10 % of the step), t63, 10-90 % rise, overshoot, and a least-squares
first-order-plus-delay fit (delay d, lag tau), beside uav.py's first-order lag (tau = rate_tau,
no delay) for the same step.
"""
from __future__ import annotations

import argparse
import json
import math
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from deploy import ardupilot, px4
from deploy.link import UdpLink, free_udp_ports
from deploy.mine_json import json_frame, parse_servo
from deploy.quad import MotorQuad, QuadParams
from minesar.mavlink import FrameReader, FrameWriter

M = mavlink2


class FreeFlightJSON:
    """deploy.quad's body as a JSON backend with no mine: held until ``free``, then flies."""

    def __init__(self, port: int, params: QuadParams) -> None:
        self.quad = MotorQuad(params)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.free = False
        self.stop = False
        self.t = 0.0
        self.th = threading.Thread(target=self.run, daemon=True)
        self.th.start()

    def run(self) -> None:
        q, last = self.quad, -1
        while not self.stop:
            try:
                data, addr = self.sock.recvfrom(65535)
            except socket.timeout:
                continue
            got = parse_servo(data)
            if got is None:
                continue
            rate, count, pwm = got
            if count != last:
                last = count
                dt = min(max(1.0 / rate, 1 / 4000), 0.02)
                if self.free:
                    q.step(pwm, dt)
                else:
                    q.hold()
                self.t += dt
            self.sock.sendto(json_frame(self.t, (q.wx, q.wy, q.wz), q.accel_body, (q.x, q.y, q.z), (q.vx, q.vy, q.vz),
                                        (q.qw, q.qx, q.qy, q.qz)), addr)

    def close(self) -> None:
        self.stop = True
        self.th.join(2)
        self.sock.close()


AXES = ("roll", "pitch", "yaw")


class Client:
    def __init__(self, port: int, axis: str = "roll") -> None:
        self.axis = AXES.index(axis)
        self.link = UdpLink(f"udpin:127.0.0.1:{port}")
        self.w, self.r = FrameWriter(255, M.MAV_COMP_ID_ONBOARD_COMPUTER), FrameReader()
        self.armed, self.mode, self.params, self.acks = False, -1, {}, {}
        self.att: list[tuple[int, float]] = []
        self.boot_ms = 0

    def send(self, msg) -> None:
        self.link.send(self.w.pack(msg))

    def poll(self, seconds: float = 0.0) -> None:
        end = time.monotonic() + seconds
        while True:
            for data in self.link.recv_all():
                for m in self.r.read(data):
                    if m.get_srcSystem() != 1 or m.get_srcComponent() != 1:
                        continue
                    t = m.get_type()
                    if t == "HEARTBEAT":
                        self.armed, self.mode = bool(m.base_mode & px4.BASE_ARMED), m.custom_mode
                    elif t == "ATTITUDE":
                        self.att.append((m.time_boot_ms, (m.rollspeed, m.pitchspeed, m.yawspeed)[self.axis]))
                        self.boot_ms = m.time_boot_ms
                    elif t == "PARAM_VALUE":
                        self.params[m.param_id] = m.param_value
                    elif t == "COMMAND_ACK":
                        self.acks[m.command] = m.result
            if time.monotonic() >= end:
                return
            time.sleep(0.002)

    def command(self, cmd: int, *p: float) -> None:
        p = list(p) + [0.0] * (7 - len(p))
        self.send(M.MAVLink_command_long_message(1, 1, cmd, 0, *p))

    def setpoint(self, rate: float, thrust: float) -> None:
        """``rate`` (rad/s) on this client's axis, 0 on the others."""
        rates = [0.0, 0.0, 0.0]
        rates[self.axis] = rate
        self.send(M.MAVLink_set_attitude_target_message(self.boot_ms, 1, 1, 128, [1, 0, 0, 0], *rates, thrust))


def first_order_fit(t: np.ndarray, r: np.ndarray, step: float) -> tuple[float, float]:
    """Least-squares delay d and lag tau of r(t) = step (1 - exp(-(t - d) / tau)) for t > d."""
    best = (math.inf, 0.0, 0.0)
    for d in np.arange(0.0, 0.15, 0.0025):
        for tau in np.arange(0.005, 0.4, 0.0025):
            model = np.where(t > d, step * (1 - np.exp(-(t - d) / tau)), 0.0)
            err = float(np.sum((model - r) ** 2))
            if err < best[0]:
                best = (err, float(d), float(tau))
    return best[1], best[2]


def step_metrics(t: np.ndarray, r: np.ndarray, step: float) -> dict[str, float]:
    f = r / step

    def first(level: float) -> float:
        idx = np.nonzero(f >= level)[0]
        return float(t[idx[0]]) if len(idx) else math.nan
    d, tau = first_order_fit(t, r, step)
    return {"delay_10pct_s": first(0.1), "t63_s": first(0.632), "rise_10_90_s": first(0.9) - first(0.1),
            "overshoot": float(f.max() - 1.0), "final_fraction": float(f[-5:].mean()), "fit_delay_s": d, "fit_tau_s": tau}


def measure(physics: str = "json", rate: float = 1.0, steps: int = 3, speedup: float = 1.0, log=print,
            extra_params: dict[str, float] | None = None, thrust_to_weight: float = 2.0,
            axis: str = "roll") -> dict[str, Any]:
    """``thrust_to_weight``: of deploy.quad's body (json physics; 2 is the training vehicle's);
    ``axis``: the body rate stepped (roll, pitch or yaw)."""
    from minesar.sim.uav import UAVParams
    work = Path(tempfile.mkdtemp(prefix="minesar-ratestep-"))
    (port,) = free_udp_ports(1)
    instance = ardupilot.free_instance()
    qp = QuadParams(hover_thrust=1.0 / thrust_to_weight)
    server = FreeFlightJSON(9002 + 10 * instance, qp) if physics == "json" else None
    params = {"GUID_OPTIONS": 8, "ATC_ANGLE_BOOST": 0, "FS_THR_ENABLE": 0, "FENCE_ENABLE": 0}
    if physics == "json":
        params.update(qp.firmware_params())
    params.update(extra_params or {})
    sitl = ardupilot.ArduCopterSITL(work, f"udpclient:127.0.0.1:{port}",
                                    model="JSON:127.0.0.1" if physics == "json" else "quad", params=params,
                                    speedup=speedup, instance=instance)
    c = Client(port, axis)
    results: list[dict[str, float]] = []
    try:
        sitl.start()
        deadline = time.monotonic() + 90
        while c.mode == -1 and time.monotonic() < deadline:
            c.poll(0.1)
        c.command(px4.CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 10000)
        c.send(M.MAVLink_param_request_read_message(1, 1, b"MOT_THST_HOVER", -1))
        c.poll(0.5)
        hover = float(c.params.get("MOT_THST_HOVER", 0.5))
        while not (c.armed and c.mode == 20):
            if time.monotonic() > deadline:
                raise RuntimeError("ArduCopter did not arm in GUIDED_NOGPS within 90 s:\n" + sitl.log_tail())
            c.command(px4.CMD_DO_SET_MODE, 1, 20)
            c.poll(0.3)
            c.command(px4.CMD_ARM_DISARM, 1)
            c.poll(0.7)
        log(f"[rate_step] armed in GUIDED_NOGPS ({physics} physics, hover thrust {hover:.3f})")
        if server:
            server.free = True

        def hold(rate: float, seconds: float, thrust: float) -> None:
            end = time.monotonic() + seconds / speedup
            while time.monotonic() < end:
                c.setpoint(rate, thrust)
                c.poll(0.02 / speedup)
        hold(0.0, 2.0, 0.6)      # lift off the ground (ArduPilot's own physics starts on the ground)
        hold(0.0, 2.0, hover)
        for k in range(steps):
            for sign in (1.0, -1.0):
                c.poll(0.0)
                t0 = c.boot_ms
                n0 = len(c.att)
                hold(sign * rate, 0.3, hover)
                seg = [(tm, v) for tm, v in c.att[n0:] if tm > t0]
                t = np.array([(tm - t0) / 1000.0 for tm, _ in seg])
                r = np.array([v for _, v in seg])
                if len(t) > 10:
                    results.append({"sign": sign, **step_metrics(t, r, sign * rate)})
                hold(0.0, 1.0, hover)
    finally:
        sitl.stop()
        if server:
            server.close()
        c.link.close()
    tau = UAVParams().rate_tau
    keys = results[0].keys() if results else []
    mean = {k: float(np.nanmean([r[k] for r in results])) for k in keys if k != "sign"}
    return {"physics": physics, "axis": axis, "step_rad_s": rate, "params": extra_params or {}, "steps": results, "mean": mean,
            "thrust_to_weight": thrust_to_weight if physics == "json" else None,
            "uav_py": {"model": "first-order lag", "rate_tau_s": tau, "delay_10pct_s": -tau * math.log(0.9),
                       "t63_s": tau, "rise_10_90_s": tau * math.log(9.0), "overshoot": 0.0},
            "workdir": str(work)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.rate_step", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--physics", choices=("json", "quad"), default="json")
    ap.add_argument("--rate", type=float, default=1.0, help="rate step (rad/s)")
    ap.add_argument("--axis", choices=AXES, default="roll", help="the body rate stepped (default: roll)")
    ap.add_argument("--steps", type=int, default=3, help="step pairs (+rate, -rate)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--thrust-to-weight", type=float, default=2.0,
                    help="json physics: the body's maximum thrust over weight (default: %(default)s, the training "
                         "vehicle's; deploy.fly_ardupilot flies 4)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="an ArduCopter parameter for the measurement (repeatable)")
    args = ap.parse_args(argv)
    try:
        extra = {k: float(v) for k, v in (p.split("=", 1) for p in args.param)}
    except ValueError:
        print(f"error: --param needs NAME=VALUE, got {args.param}", file=sys.stderr)
        return 2
    if ardupilot.binary() is None:
        print(f"error: {ardupilot.why_absent()}", file=sys.stderr)
        return 2
    if not 1.2 <= args.thrust_to_weight <= 10:
        print(f"error: --thrust-to-weight must be in 1.2..10, got {args.thrust_to_weight}", file=sys.stderr)
        return 2
    out = measure(args.physics, args.rate, args.steps, extra_params=extra, thrust_to_weight=args.thrust_to_weight,
                  axis=args.axis)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    m, u = out["mean"], out["uav_py"]
    print(f"rate_step ({args.physics}, {args.axis}): firmware t63 {m.get('t63_s', math.nan) * 1e3:.0f} ms, fit delay "
          f"{m.get('fit_delay_s', math.nan) * 1e3:.0f} ms + tau {m.get('fit_tau_s', math.nan) * 1e3:.0f} ms, overshoot "
          f"{m.get('overshoot', math.nan):.0%} | uav.py tau {u['rate_tau_s'] * 1e3:.0f} ms", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
