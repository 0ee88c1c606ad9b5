"""The sim-to-firmware gap: the same policies, seeds and mines through minesar.eval (the training
simulator), deploy.sitl + deploy.fly (our MAVLink vehicle) and ArduCopter SITL (the real firmware,
deploy.fly_ardupilot), stage 1 (the UAV: success = arrival over the victim).

    python -m experiments.ardupilot_gap --models paper-protocol dr-full-v2 --layouts original complex \
        --episodes 50 [--seed 0] [--speedup 5] [--out docs/results/ardupilot/ardupilot.json]
    python -m experiments.ardupilot_gap --table docs/results/ardupilot/ardupilot.json   # the markdown table only

Results merge into --out (one entry per model x layout x runner), so runs can be split; the
table in docs/results/ardupilot/ardupilot.md is generated from that JSON.
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from deploy.fly_ardupilot import DEFAULT_THRUST_TO_WEIGHT
from experiments.report_out import replace_marked

ROOT = Path(__file__).resolve().parents[1]


def export(model: str, out: Path) -> Path:
    d = out / model
    if not (d / "manifest.json").exists():
        subprocess.run([sys.executable, "-m", "deploy.export", "--checkpoint", str(ROOT / "models" / model), "--out",
                        str(d)], check=True, cwd=ROOT)
    return d


def run_eval(model: str, layout: str, episodes: int, seed: int, vehicle_scale: float | None = None) -> dict:
    """minesar.eval on the same seeds; ``vehicle_scale``: every episode a vehicle drawn from the
    training ranges widened that many times (the simulator's own test of how much the policy
    leans on the nominal vehicle)."""
    vehicle = [] if vehicle_scale is None else ["--randomize-vehicle", str(vehicle_scale)]
    with tempfile.NamedTemporaryFile(suffix=".json") as f:
        subprocess.run([sys.executable, "-m", "minesar.eval", "--checkpoint", str(ROOT / "models" / model), "--layout",
                        layout, "--episodes", str(episodes), "--seed", str(seed), "--stage", "1", "--workers", "1",
                        *vehicle, "--json", f.name], check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
        r = json.loads(Path(f.name).read_text())
    return {"episodes": r["episodes"], "success_rate": r["success_rate"], "ci95": r["ci95"],
            "collision_rate": r["collision_rate"], "timeout_rate": r["timeout_rate"]}


def run_sitl(policy: Path, layout: str, episodes: int, seed: int) -> dict:
    from deploy.bridge import FlightBridge
    from deploy.link import free_udp_ports
    from deploy.sitl import MineSITL
    pu, pg = free_udp_ports(2)
    sitl = MineSITL(layout, seed, f"udpout:127.0.0.1:{pu}", f"udpout:127.0.0.1:{pg}", speed=0, lockstep=True,
                    episodes=episodes, stage=1, quiet=True)
    bridge = FlightBridge(policy, f"udpin:127.0.0.1:{pu}", None, episodes=episodes, log=lambda s: None)
    out: dict = {}
    th = threading.Thread(target=lambda: out.update(sitl.run()), daemon=True)
    th.start()
    try:
        bridge.run()
    finally:
        bridge.close()
        th.join(30)
        sitl.stop = True
    return {"episodes": out["episodes"], "success_rate": out["success_rate"], "ci95": out["ci95"],
            "results": [r["success"] for r in out["results"]]}


def run_ardupilot(policy: Path, layout: str, episodes: int, seed: int, speedup: float,
                  params: dict[str, float] | None = None,
                  thrust_to_weight: float = DEFAULT_THRUST_TO_WEIGHT, disarm_on_crash: bool = False,
                  restart_per_episode: bool = False, yaw_tune: bool = True) -> dict:
    from deploy.fly_ardupilot import airframe, fly, fly_fresh
    kw = dict(speedup=speedup, extra_params=params, quad=airframe(thrust_to_weight), disarm_on_crash=disarm_on_crash,
              yaw_tune=yaw_tune)
    if restart_per_episode:
        o = fly_fresh(policy, layout, episodes, seed, log=lambda s: print(s, flush=True), **kw)
    else:
        o = fly(policy, layout, episodes, seed, log=lambda s: None, **kw)
    return flight_entry(o, params)


def flight_entry(o: dict, params: dict[str, float] | None = None) -> dict:
    """One table entry from what ``deploy.fly_ardupilot.fly`` returns (and ``--json`` writes)."""
    w = o["world"] or {}
    return {"episodes": w.get("episodes"), "success_rate": w.get("success_rate"), "ci95": w.get("ci95"),
            "results": [r["success"] for r in w.get("results", [])], "bridge_success_rate": o["bridge"]["success_rate"],
            "wall_s": o["wall_s"], "speedup": o["speedup"], "firmware_params": params or {},
            "thrust_to_weight": o["thrust_to_weight"], "disarm_on_crash": o.get("disarm_on_crash", True),
            "outcomes": {k: sum(r[k] for r in w.get("results", [])) for k in ("uav_arrived", "collided", "timeout")},
            "restart_per_episode": bool(o.get("restart_per_episode")), "yaw_tune": bool(o.get("yaw_tune")),
            "workdir": o.get("workdir")}


# the columns after the default harness, in this order: each step of the harness back in time, then variants
VARIANT_LABELS = {"eval-vehicle": "minesar.eval, vehicle randomised (training ranges)",
                  "ardupilot-yaw-defaults": "ArduCopter with its default yaw gains (not the airframe's yaw tune)",
                  "ardupilot-before-sign": "ArduCopter before the quaternion sign fix, default yaw gains (session 8's harness; the columns after it are older still)",
                  "ardupilot-brake": "ArduCopter, stand braked, crashed UAV armed, BRAKE after any end",
                  "ardupilot-no-hold": "ArduCopter, stand braked, crashed UAV armed, setpoints stopped at the end",
                  "ardupilot-disarm": "ArduCopter, stand braked, crashed UAV disarmed (fresh arming after each crash)",
                  "ardupilot-reset-glitch": "ArduCopter before the stand braked (EKF glitch at every reset)",
                  "ardupilot-tw2": "ArduCopter, T/W 2 airframe (the training vehicle's), with the reset glitch",
                  "ardupilot-tuned": "ArduCopter, firmware parameters added (its firmware_params in the JSON)",
                  "ardupilot-tuned-before-sign": "ArduCopter, yaw loop tuned, before the sign fix",
                  "ardupilot-fresh": "ArduCopter, one flight per episode (SITL booted for each; before the sign fix, default yaw gains)",
                  "ardupilot-tuned-fresh": "ArduCopter, one flight per episode, firmware parameters added"}


def variant_key(firmware_params: list[str], thrust_to_weight: float, disarm_on_crash: bool = False,
                restart_per_episode: bool = False, yaw_tune: bool = True) -> str:
    """Where an ArduCopter run's result goes: the default airframe, firmware and harness ("ardupilot"),
    or a variant of any (its own table column)."""
    key = "ardupilot"
    if thrust_to_weight != DEFAULT_THRUST_TO_WEIGHT:
        key += f"-tw{thrust_to_weight:g}"
    if not yaw_tune:
        key += "-yaw-defaults"
    if firmware_params:
        key += "-tuned"
    if disarm_on_crash:
        key += "-disarm"
    if restart_per_episode:
        key += "-fresh"
    return key


def merge_result(out: Path, key: str, column: str, result: dict, command: str) -> dict:
    """Write one result into ``out`` as the file is now: a flight takes minutes, and another
    invocation (``--add-flight``, a second model list) may have written the file meanwhile."""
    data = json.loads(out.read_text()) if out.exists() else {"runs": {}}
    data["command"] = command
    data["runs"].setdefault(key, {})[column] = result
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(data, indent=2))
    return data


def table(data: dict, columns: list[str] | None = None) -> str:
    """The markdown table: eval, deploy.sitl and the default ArduCopter harness, then each variant
    column present (``columns``: only these variants, in this order)."""
    present = {k for e in data["runs"].values() for k in e if k.startswith("ardupilot-") or k == "eval-vehicle"}
    extra = [k for k in VARIANT_LABELS if k in present] + sorted(present - set(VARIANT_LABELS))
    if columns is not None:
        extra = [k for k in columns if k in present]
    head = (f"| model | layout | episodes | minesar.eval | deploy.sitl | ArduCopter SITL "
            f"(T/W {DEFAULT_THRUST_TO_WEIGHT:g} airframe) | gap (eval - ArduCopter) |")
    for k in extra:
        head += f" {VARIANT_LABELS.get(k, k)} | gap |"
    rows = [head, "|---|---|---|---|---|---|---|" + "---|---|" * len(extra)]

    def pct(r: dict | None) -> str:
        return "-" if not r or r.get("success_rate") is None else f"{100 * r['success_rate']:.0f} %"

    def gap(ev: dict | None, fw: dict | None) -> str:
        if not ev or not fw or fw.get("success_rate") is None:
            return "-"
        return f"{100 * (ev['success_rate'] - fw['success_rate']):+.0f} points"
    for key in sorted(data["runs"]):
        e = data["runs"][key]
        model, layout = key.split("/")
        n = (e.get("ardupilot") or e.get("sitl") or e.get("eval") or {}).get("episodes", "-")
        row = (f"| {model} | {layout} | {n} | {pct(e.get('eval'))} | {pct(e.get('sitl'))} | "
               f"{pct(e.get('ardupilot'))} | {gap(e.get('eval'), e.get('ardupilot'))} |")
        for k in extra:
            row += f" {pct(e.get(k))} | {gap(e.get('eval'), e.get(k))} |"
        rows.append(row)
    return "\n".join(rows) + "\n"


# docs/deploy.md's two generated tables: the flights as the harness is now (beside the simulator's
# vehicle-randomised eval, ArduCopter's default yaw gains and one flight per episode), and every harness
NOW_COLUMNS = ["eval-vehicle", "ardupilot-yaw-defaults", "ardupilot-fresh"]


def write_docs(doc: Path, data: dict) -> None:
    """Rewrite the ``ardupilot-now`` and ``ardupilot-all`` blocks of ``doc`` from ``data``."""
    text = replace_marked(doc.read_text(), "ardupilot-now", table(data, NOW_COLUMNS))
    doc.write_text(replace_marked(text, "ardupilot-all", table(data)))


def rate_table(paths: list[str]) -> str:
    """Markdown table of deploy.rate_step results (JSON files), beside uav.py's first-order lag."""
    rows = ["| physics | firmware settings | steps | delay to 10 % | t63 | rise 10-90 % | overshoot | fit: delay + tau |",
            "|---|---|---|---|---|---|---|---|"]
    u = None

    def ms(v: float) -> str:
        return "not reached" if math.isnan(v) else f"{v * 1e3:.0f} ms"
    for p in paths:
        d = json.loads(Path(p).read_text())
        m, u = d["mean"], d["uav_py"]
        params = ", ".join(f"{k}={v:g}" for k, v in d.get("params", {}).items()) or "defaults"
        physics = d["physics"] if d["physics"] != "json" else f"json, T/W {d.get('thrust_to_weight') or 2:g}"
        if d.get("axis", "roll") != "roll":
            physics += f", {d['axis']} axis"
        rows.append(f"| {physics} | {params} | {len(d['steps'])} | {ms(m['delay_10pct_s'])} | "
                    f"{ms(m['t63_s'])} | {ms(m['rise_10_90_s'])} | {m['overshoot']:+.0%} | "
                    f"{m['fit_delay_s'] * 1e3:.0f} + {m['fit_tau_s'] * 1e3:.0f} ms |")
    if u:
        rows.append(f"| minesar/sim/uav.py | first-order lag | - | {u['delay_10pct_s'] * 1e3:.0f} ms | "
                    f"{u['t63_s'] * 1e3:.0f} ms | {u['rise_10_90_s'] * 1e3:.0f} ms | +0% | 0 + {u['rate_tau_s'] * 1e3:.0f} ms |")
    return "\n".join(rows) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", nargs="+", default=["paper-protocol", "dr-full-v2"])
    ap.add_argument("--layouts", nargs="+", default=["original", "complex"])
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--speedup", type=float, default=5.0)
    ap.add_argument("--runners", nargs="+", default=["eval", "sitl", "ardupilot"], choices=["eval", "eval-vehicle", "sitl", "ardupilot"],
                    help="eval-vehicle: minesar.eval with --randomize-vehicle 1 (default: eval sitl ardupilot)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "results" / "ardupilot" / "ardupilot.json"))
    ap.add_argument("--onnx", default="/tmp/minesar-onnx", help="where exported models are kept")
    ap.add_argument("--firmware-param", action="append", default=[], metavar="NAME=VALUE",
                    help="an ArduCopter parameter for the ardupilot runner (repeatable); results go under 'ardupilot-tuned'")
    ap.add_argument("--thrust-to-weight", type=float, default=DEFAULT_THRUST_TO_WEIGHT,
                    help="the airframe (deploy.fly_ardupilot --thrust-to-weight; default: %(default)s, its default); "
                         "results of another go under 'ardupilot-twN'")
    ap.add_argument("--disarm-on-crash", action="store_true",
                    help="the ardupilot runner force-disarms a crashed UAV (deploy.fly_ardupilot --disarm-on-crash); "
                         "results go under 'ardupilot-disarm'")
    ap.add_argument("--yaw-defaults", action="store_true",
                    help="the ardupilot runner flies ArduCopter's default yaw gains, not the airframe's yaw tune "
                         "(deploy.fly_ardupilot --yaw-defaults); results go under 'ardupilot-yaw-defaults'")
    ap.add_argument("--restart-per-episode", action="store_true",
                    help="the ardupilot runner flies each episode as a flight of its own (deploy.fly_ardupilot "
                         "--restart-per-episode); results go under 'ardupilot-fresh'")
    ap.add_argument("--add-flight", nargs=2, action="append", default=[], metavar=("MODEL/LAYOUT", "FLIGHT_JSON"),
                    help="record a flight made with python -m deploy.fly_ardupilot --json (its default firmware "
                         "parameters) as that model and layout's ArduCopter result, instead of flying again")
    ap.add_argument("--table", default=None, help="only print the table of this JSON")
    ap.add_argument("--docs", default=None, metavar="MARKDOWN",
                    help="with --table: rewrite this file's ardupilot-now and ardupilot-all blocks (docs/deploy.md)")
    ap.add_argument("--columns", nargs="+", default=None, metavar="COLUMN",
                    help="with --table: only these variant columns, in this order (e.g. ardupilot-tuned ardupilot-fresh)")
    ap.add_argument("--rate-table", nargs="+", default=None, metavar="JSON",
                    help="only print the rate-step table of these python -m deploy.rate_step --json files")
    args = ap.parse_args()
    if args.rate_table:
        print(rate_table(args.rate_table), end="")
        return 0
    if args.table:
        data = json.loads(Path(args.table).read_text())
        if args.docs:
            write_docs(Path(args.docs), data)
            print(f"rewrote the ardupilot-now and ardupilot-all blocks of {args.docs}")
        else:
            print(table(data, args.columns), end="")
        return 0
    out = Path(args.out)
    data = json.loads(out.read_text()) if out.exists() else {"runs": {}}
    data["command"] = " ".join(sys.argv)
    for key, flight in args.add_flight:
        o = json.loads(Path(flight).read_text())
        if o.get("layout") != key.split("/")[-1]:
            ap.error(f"--add-flight {key}: {flight} flew layout {o.get('layout')!r}")
        r = flight_entry(o)
        r["seed"], r["runner_wall_s"], r["command"] = o["seed"], o["wall_s"], o.get("command")
        column = variant_key(sorted(r["firmware_params"]), r["thrust_to_weight"], r["disarm_on_crash"],
                             r["restart_per_episode"], r["yaw_tune"])
        data = merge_result(out, key, column, r, data["command"])
    if args.add_flight:
        args.models = []
    for model in args.models:
        policy = export(model, Path(args.onnx))
        for layout in args.layouts:
            key = f"{model}/{layout}"
            for runner in args.runners:
                t0 = time.monotonic()
                print(f"[gap] {key}: {runner} ({args.episodes} episodes, seed {args.seed})", flush=True)
                if runner == "eval":
                    r = run_eval(model, layout, args.episodes, args.seed)
                elif runner == "eval-vehicle":
                    r = run_eval(model, layout, args.episodes, args.seed, vehicle_scale=1.0)
                elif runner == "sitl":
                    r = run_sitl(policy, layout, args.episodes, args.seed)
                else:
                    fw = {k: float(v) for k, v in (p.split("=", 1) for p in args.firmware_param)}
                    r = run_ardupilot(policy, layout, args.episodes, args.seed, args.speedup, fw or None,
                                      args.thrust_to_weight, args.disarm_on_crash, args.restart_per_episode,
                                      yaw_tune=not args.yaw_defaults)
                r["seed"], r["runner_wall_s"], r["command"] = args.seed, time.monotonic() - t0, data["command"]
                column = variant_key(args.firmware_param, args.thrust_to_weight, args.disarm_on_crash,
                                     args.restart_per_episode, not args.yaw_defaults) \
                    if runner == "ardupilot" else runner
                print(f"[gap] {key}: {runner} success {r['success_rate']} in {r['runner_wall_s']:.0f} s", flush=True)
                data = merge_result(out, key, column, r, data["command"])
    data = json.loads(out.read_text()) if out.exists() else data
    md = out.with_suffix(".md")
    md.write_text("# ArduCopter SITL vs deploy.sitl vs minesar.eval (stage 1, UAV arrival)\n\n"
                  f"Generated by `python -m experiments.ardupilot_gap --table {out.name}` from `{out.name}`; "
                  f"command: `{data['command']}`.\n\n" + table(data))
    print(table(data), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
