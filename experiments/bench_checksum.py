"""What the wire frame's CRC32C costs per sample (issue 18, item 2).

Encodes and decodes the segments an actor sends (T = 64 steps, both agents) and a weights
message of the paper's networks, with the checksum and with `minesar.wire.frame.checksum`
replaced by a constant (the same code path otherwise), interleaved in rounds in one run. Prints
microseconds per sample (segments) and per message (weights), and the ratio with / without.

    .venv/bin/python -m experiments.bench_checksum --out docs/results/bench/bench_checksum.txt
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from experiments.report_out import emit_report
from minesar.segment import Segment
from minesar.sim.spec import ACTION_SPECS, AGENTS, OBS_DIM
from minesar.wire import decode_segment, decode_weights, encode_segment, encode_weights
from minesar.wire import frame

T = 64


def _segment(agent: str, rng: np.random.Generator) -> Segment:
    d, spec = OBS_DIM[agent], ACTION_SPECS[agent]
    acts = (rng.uniform(-1, 1, (T, spec.dim)).astype(np.float32) if spec.is_continuous
            else rng.integers(0, spec.dim, T).astype(np.int64))
    return Segment(agent, rng.standard_normal((T, d)).astype(np.float32), acts,
                   rng.standard_normal(T).astype(np.float32), rng.standard_normal(T).astype(np.float32),
                   np.zeros(T, bool), np.zeros(T, bool), rng.standard_normal((T, d)).astype(np.float32),
                   policy_version=1, stage=1)


def _weights_agents() -> dict:
    import torch
    torch.set_num_threads(1)
    from learner.config import default_config
    from learner.ppo import AgentTrainer
    from minesar.wire.policy_state import to_wire
    cfg = default_config()
    return {a: to_wire(AgentTrainer(a, cfg.agents[a], cfg).policy_state(1)) for a in AGENTS}


def _time(fn, n: int) -> float:
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rounds", type=int, default=7, help="interleaved rounds with / without (default 7)")
    p.add_argument("--reps", type=int, default=400, help="segment round trips per round (default 400)")
    p.add_argument("--out", default=None, help="also write the report here")
    args = p.parse_args(argv)
    rng = np.random.default_rng(0)
    segs = [_segment(a, rng) for a in AGENTS]
    agents = _weights_agents()
    real = frame.checksum

    def seg_trip() -> None:
        for s in segs:
            decode_segment(encode_segment("bench", "a-0", s), "bench")

    def w_trip() -> None:
        decode_weights(encode_weights("bench", 1, 1, agents), "bench")

    wbytes = len(encode_weights("bench", 1, 1, agents))
    sbytes = [len(encode_segment("bench", "a-0", s)) for s in segs]
    res: dict[str, list[float]] = {"seg_on": [], "seg_off": [], "w_on": [], "w_off": []}
    print(f"{args.rounds} rounds x {args.reps} round trips of {len(segs)} segments ...", flush=True)
    for r in range(args.rounds):
        for mode in ("on", "off") if r % 2 == 0 else ("off", "on"):
            # without: seal writes 0 and open_frame expects 0 (the same code path, no CRC computed)
            frame.checksum = real if mode == "on" else (lambda h, b: 0)
            res[f"seg_{mode}"].append(_time(seg_trip, args.reps) / (len(segs) * T) * 1e6)
            res[f"w_{mode}"].append(_time(w_trip, max(10, args.reps // 10)) * 1e6)
        frame.checksum = real
    crc_seg = _time(lambda: [real(b"x" * 12, bytes(n)) for n in sbytes], 2000) / (len(segs) * T) * 1e6
    med = {k: statistics.median(v) for k, v in res.items()}
    lines = [
        "CRC32C in the wire frame: encode + decode round trip (minesar.wire), median of "
        f"{args.rounds} interleaved rounds, one process, crc32c hardware={frame._crc32c.hardware_based}",
        f"segments (T={T}, {' + '.join(map(str, sbytes))} bytes for uav + ugv):",
        f"  with CRC {med['seg_on']:.3f} us/sample, without {med['seg_off']:.3f} us/sample: "
        f"ratio {med['seg_on'] / med['seg_off']:.3f} (+{med['seg_on'] - med['seg_off']:.3f} us/sample; "
        f"the CRC alone, both sides' calls on these sizes: {2 * crc_seg:.3f} us/sample)",
        f"weights (paper networks, {wbytes} bytes):",
        f"  with CRC {med['w_on']:.0f} us/message, without {med['w_off']:.0f} us/message: "
        f"ratio {med['w_on'] / med['w_off']:.3f}",
        "per round (us/sample with / without): " + ", ".join(
            f"{a:.2f}/{b:.2f}" for a, b in zip(res["seg_on"], res["seg_off"])),
    ]
    return emit_report(lines, args.out)


if __name__ == "__main__":
    raise SystemExit(main())
