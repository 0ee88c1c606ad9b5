"""Trainer configuration: dataclasses, defaults (the paper's table), YAML load/dump.

``load_config(path)`` checks every key before anything starts: an unknown key or a bad
value raises ``ValueError`` naming the dotted key (``agents.uav.epsilon``) and what is
allowed. Keys left out take the defaults below, which are the paper's values where the
paper gives one (Table "Hyperparameters used in Multi-stage RL") and ours otherwise.

Numbers written like ``3e-4`` (which PyYAML reads as a string) are accepted.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, get_type_hints

import yaml

from minesar.sim.env_config import EnvConfig
from minesar.sim.spec import AGENTS
from learner.schedule import SCHEDULES

# The paper's hyperparameter table, the default --config: package data (pyproject.toml), so a wheel install
# finds it; configs/paper.yaml in a checkout is a link here.
DEFAULT_CONFIG = Path(__file__).resolve().parent / "configs" / "paper.yaml"


def _p(default: Any, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
       hi_open: bool = False, choices: tuple[str, ...] | None = None) -> Any:
    """A field with its allowed range (closed unless *_open) or choices."""
    return field(default=default, metadata={"lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open, "choices": choices})


CURIOSITY_INPUTS = ("observation", "without_prev_action")


@dataclass
class AgentConfig:
    # --- the paper's table (defaults = UAV column) ---------------------------------
    learning_rate: float = _p(3e-4, 0.0, 1.0, lo_open=True)
    beta: float = _p(0.03, 0.0, 1.0)                 # entropy coefficient
    epsilon: float = _p(0.2, 0.0, 1.0, lo_open=True, hi_open=True)  # PPO clip (policy and value)
    lambd: float = _p(0.95, 0.0, 1.0)                # GAE lambda
    learning_rate_schedule: str = _p("linear", choices=SCHEDULES)
    extrinsic_gamma: float = _p(0.99, 0.0, 1.0)
    extrinsic_strength: float = _p(1.0, 0.0, None)
    curiosity_gamma: float = _p(0.99, 0.0, 1.0)
    curiosity_strength: float = _p(0.02, 0.0, None)
    curiosity_learning_rate: float = _p(3e-4, 0.0, 1.0, lo_open=True)  # constant (ML-Agents)
    # --- open in the paper: ours -------------------------------------------------------
    curiosity_enabled: bool = _p(True)               # False = the paper's PPO2 baseline
    curiosity_encoding_size: int = _p(128, 1, None)  # paper: encoder output 128
    # what the ICM sees: the whole observation (ML-Agents, the paper) or all of it but the
    # prev_action field, which hands the inverse model a and kills the reward (minesar/nn/icm.py)
    curiosity_inputs: str = _p("observation", choices=CURIOSITY_INPUTS)
    # false (ML-Agents, the paper): the ICM's reward is strength x error x reward_scale. true: it is
    # divided by the running std of its discounted return (learner/intrinsic_norm.py) and the
    # strength is then its return's std in the value heads' units (reward_scale not applied)
    curiosity_normalize: bool = _p(False)
    curiosity_schedule: str = _p("constant", choices=SCHEDULES)  # strength over max_steps (linear: to 0)
    beta_schedule: str = _p("linear", choices=SCHEDULES)     # ML-Agents: follows lr schedule
    epsilon_schedule: str = _p("linear", choices=SCHEDULES)
    buffer_size: int = _p(4096, 1, None)             # samples per update
    batch_size: int = _p(512, 1, None)               # minibatch
    num_epoch: int = _p(3, 1, None)
    time_horizon: int = _p(64, 1, None)              # segment length an actor sends
    hidden_units: int = _p(256, 1, None)             # paper: 256
    num_layers: int = _p(2, 1, None)                 # paper: 2
    max_grad_norm: float = _p(0.5, 0.0, None, lo_open=True)
    value_clip: bool = _p(True)                      # clip value change per head to epsilon
    init_log_std: float = _p(-1.0, -5.0, 2.0)        # continuous policies: initial log std (see paper.yaml)
    # true: the policy is mirror-equivariant (minesar.sim.mirror, minesar.nn.networks): in the
    # mirror image of a world it does the mirror image of what it does here, so it cannot favour a
    # side or a branch for no reason it observes (docs/learning.md, "Mirror symmetry")
    mirror_symmetric: bool = _p(False)


# The paper's UGV column where it differs from the UAV one.
UGV_PAPER: dict[str, Any] = {"learning_rate": 2e-4, "epsilon": 0.3, "curiosity_strength": 0.05}


@dataclass
class StageConfig:
    """Algorithm 1 (DESIGN section 7)."""

    window: int = _p(10000, 1, None)        # UAV env steps per window
    threshold: float = _p(5000.0)           # mean finished-episode UAV return of a good window
    count: int = _p(50, 1, None)            # consecutive good windows to enter stage 2
    single_stage: bool = _p(False)          # True: both agents train from the start (baseline)
    promote: bool = _p(True)                # False: stay in stage 1 (the paper's UAV-only comparisons, Fig. 4)


@dataclass
class EvalConfig:
    """Periodic evaluation while training (learner/periodic_eval.py): deterministic episodes of a
    fixed layout in a spawned, niced process, so the run says when its policy became good."""

    every_steps: int = _p(0, 0, None)        # env steps between evaluations; 0: none
    episodes: int = _p(100, 1, None)         # deterministic episodes per evaluation
    layout: str = _p("original")             # evaluated fixed (no randomisation)
    seed: int = _p(1_000_000, 0, None)       # episode seeds SEED.. (apart from minesar.eval's 0..999)
    from_stage: int = _p(2, 1, 2)            # evaluate from this stage on (2: the task is the UGV's)


@dataclass
class TrainerConfig:
    agents: dict[str, AgentConfig] = field(default_factory=lambda: default_agents())
    max_steps: int = _p(10_000_000, 1, None)  # env steps over which schedules decay; training stops there
    # a budget below max_steps: training stops here, the schedules still decay over max_steps (a
    # wall-clock-like cut of the paper's run, as experiments.run_table3 uses). 0: stop at max_steps.
    stop_at_steps: int = _p(0, 0, None)
    # reward_scale multiplies BOTH reward signals (extrinsic after its strength, intrinsic)
    # before GAE and value learning. The paper's rewards are O(10^4) and unnormalised
    # (terminal +-7000/-15000), which gives value targets of the same size and huge value
    # gradients. Because both signals are scaled by the same constant, the combined
    # advantage is scaled by that constant too, and per-batch advantage normalisation
    # removes it: the policy gradient is unchanged; only the value heads see O(1..10)
    # targets. (Value clipping at epsilon acts on the scaled values, as it must.)
    reward_scale: float = _p(0.001, 0.0, None, lo_open=True)
    stage: StageConfig = field(default_factory=StageConfig)
    max_policy_lag: int = _p(2, 0, None)      # drop segments more than this many versions old
    checkpoint_every: int = _p(50, 1, None)   # numbered checkpoint every K updates
    keep_checkpoints: int = _p(5, 1, None)    # keep the last N numbered ones (+ latest.pt)
    seed: int = _p(0, 0, None)
    # the world the run trains in (layout, randomisation, vehicle): recorded in config.yaml and
    # checkpoints, sent to every actor with the weights (minesar.sim.env_config)
    env: EnvConfig = field(default_factory=EnvConfig)
    evaluation: EvalConfig = field(default_factory=EvalConfig)


def default_agents() -> dict[str, AgentConfig]:
    return {"uav": AgentConfig(), "ugv": AgentConfig(**UGV_PAPER)}


def default_config() -> TrainerConfig:
    return TrainerConfig()


# ------------------------------------------------------------------------------------------
def _allowed(f: dataclasses.Field) -> str:
    m = f.metadata
    if m.get("choices"):
        return f"one of {list(m['choices'])}"
    lo, hi = m.get("lo"), m.get("hi")
    if lo is None and hi is None:
        return "any finite number"
    left = "(" if m.get("lo_open") else "["
    right = ")" if m.get("hi_open") else "]"
    return f"in {left}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}{right}"


def _coerce(key: str, typ: type, value: Any, f: dataclasses.Field) -> Any:
    kind = {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}[typ]
    bad = ValueError(f"{key}: {value!r} is not {kind}, allowed: {_allowed(f) if typ is not bool else 'true/false'}")
    if typ is bool:
        if not isinstance(value, bool):
            raise bad
        return value
    if typ is str:
        if not isinstance(value, str):
            raise bad
        out: Any = value
    else:
        if isinstance(value, bool):
            raise bad
        if isinstance(value, str):
            try:
                value = float(value)
            except ValueError:
                raise bad from None
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise bad
        if typ is int:
            if float(value) != int(value):
                raise bad
            out = int(value)
        else:
            out = float(value)
    m = f.metadata
    if m.get("choices") and out not in m["choices"]:
        raise ValueError(f"{key}: {out!r} not allowed, allowed: {_allowed(f)}")
    lo, hi = m.get("lo"), m.get("hi")
    if typ in (int, float) and (
        (lo is not None and (out < lo or (m.get("lo_open") and out == lo)))
        or (hi is not None and (out > hi or (m.get("hi_open") and out == hi)))
    ):
        raise ValueError(f"{key}: {out!r} out of range, allowed: {_allowed(f)}")
    return out


def _build(cls: type, data: Any, prefix: str, base: Any) -> Any:
    """A dataclass ``cls`` from ``data`` over ``base``'s values, checking each scalar key."""
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ValueError(f"{prefix.rstrip('.') or '<root>'}: expected a mapping, got {type(data).__name__}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if hints[f.name] in (bool, int, float, str)}
    unknown = [k for k in data if k not in fields]
    if unknown:
        raise ValueError(f"{prefix}{unknown[0]}: unknown key, allowed: {sorted(fields)}")
    values = {name: _coerce(prefix + name, hints[name], data[name], f) for name, f in fields.items() if name in data}
    return dataclasses.replace(base, **values)


def config_from_dict(data: Mapping[str, Any] | None) -> TrainerConfig:
    """Validate and build; missing keys take the defaults (the paper's values)."""
    data = dict(data or {})
    data.pop("provenance", None)  # written by the learner into a run's config.yaml: a record, not a setting
    base = default_config()
    top_allowed = sorted([f.name for f in dataclasses.fields(TrainerConfig)])
    for k in data:
        if k not in top_allowed:
            raise ValueError(f"{k}: unknown key, allowed: {top_allowed}")
    agents_data = data.pop("agents", None) or {}
    stage_data = data.pop("stage", None)
    env_data = data.pop("env", None)
    eval_data = data.pop("evaluation", None)
    if env_data is not None and not isinstance(env_data, Mapping):
        raise ValueError(f"env: expected a mapping, got {type(env_data).__name__}")
    if not isinstance(agents_data, Mapping):
        raise ValueError(f"agents: expected a mapping of {list(AGENTS)}, got {type(agents_data).__name__}")
    for k in agents_data:
        if k not in AGENTS:
            raise ValueError(f"agents.{k}: unknown agent, allowed: {list(AGENTS)}")
    cfg = _build(TrainerConfig, data, "", base)
    cfg.stage = _build(StageConfig, stage_data, "stage.", base.stage)
    cfg.env = EnvConfig.from_dict(env_data, "env")
    cfg.evaluation = _build(EvalConfig, eval_data, "evaluation.", base.evaluation)
    from minesar.sim.layout import LayoutError, load_layout
    try:
        load_layout(cfg.evaluation.layout)
    except LayoutError as e:
        raise ValueError(f"evaluation.layout: {e}") from None
    cfg.agents = {a: _build(AgentConfig, agents_data.get(a), f"agents.{a}.", base.agents[a]) for a in AGENTS}
    for a, ac in cfg.agents.items():
        if ac.batch_size > ac.buffer_size:
            raise ValueError(f"agents.{a}.batch_size: {ac.batch_size} out of range, allowed: <= buffer_size ({ac.buffer_size})")
    return cfg


def load_config(path: str | Path) -> TrainerConfig:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"config file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML ({exc})") from exc
    if data is not None and not isinstance(data, Mapping):
        raise ValueError(f"{path}: top level must be a mapping")
    try:
        return config_from_dict(data)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def config_to_dict(cfg: TrainerConfig) -> dict[str, Any]:
    """Plain nested dict (YAML/JSON/checkpoint-safe); ``config_from_dict`` reads it back."""
    d = dataclasses.asdict(dataclasses.replace(cfg, env=EnvConfig()))
    d["env"] = cfg.env.to_dict()
    return d


def save_config(cfg: TrainerConfig, path: str | Path, provenance: Mapping[str, Any] | None = None) -> Path:
    """Write ``cfg`` as YAML; ``provenance`` (env options, versions, command line) goes under a
    ``provenance:`` key that `load_config` skips, so the file both records and reloads the run."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    d = config_to_dict(cfg)
    if provenance:
        d["provenance"] = dict(provenance)
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    return path
