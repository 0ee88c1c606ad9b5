"""Exported models in onnxruntime, one thread, no torch: what runs on the companion computer."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from minesar.sim.spec import OBS_DIM


class OnnxPolicy:
    """``act(obs)`` for one observation: UAV float32 [4] in [-1, 1], UGV the Table I index."""

    def __init__(self, path: str | Path, agent: str, frames: int = 1) -> None:
        """``frames``: how many observation frames the model takes stacked (the manifest's
        ``history_steps``; 1 for the paper's one-frame observation)."""
        import onnxruntime as ort
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        try:
            self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception types for bad files
            raise ValueError(f"{path}: not a loadable ONNX model ({e})") from None
        inp = self.session.get_inputs()[0]
        width = OBS_DIM[agent] * int(frames)
        if inp.name != "obs" or inp.shape[-1] != width:
            raise ValueError(f"{path}: input {inp.name!r} {inp.shape}, want 'obs' [N, {width}] for {agent} "
                             f"({frames} frame{'s' if frames != 1 else ''})")
        self.agent = agent
        self.times_us: list[float] = []

    def act(self, obs: np.ndarray) -> np.ndarray | int:
        x = np.asarray(obs, np.float32).reshape(1, -1)
        t = time.perf_counter()
        out = self.session.run(["action"], {"obs": x})[0]
        self.times_us.append((time.perf_counter() - t) * 1e6)
        return out[0].astype(np.float32) if self.agent == "uav" else int(out[0])
