"""The world a run trains in, as one typed, validated value that travels with the run.

A run's config states its env (``env:`` in the trainer YAML): the layout, at most one layout
randomisation with its ranges, and the vehicle randomisation. The learner records it in
``config.yaml`` and in every checkpoint, and sends it to its actors inside every weights
message (`to_wire`, which also carries the layout's full geometry, so an actor on another
machine needs neither the layout file nor any env flag). ``minesar.eval`` evaluates in the
recorded env unless told otherwise.

numpy/pymunk-free at import (the generators are read lazily): the flight bridge can import it.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

# randomisations of the layout, at most one per run (the env refuses two):
#   obstacles: the paper's protocol: the geometry kept, obstacles, victim distance and start poses
#              redrawn every episode (minesar.sim.layout.jitter_layout)
#   layout:    a random width, fork angle, target angle and obstacles (random_layout)
#   mine:      every geometric field a mine varies, and the start poses (random_mine)
RANDOMIZATIONS: tuple[str, ...] = ("none", "obstacles", "layout", "mine")
_KEYS = ("layout", "randomize", "ranges", "stage2_ranges", "randomize_vehicle", "vehicle_ranges", "uav_history_steps",
         "uav_history_from_stage", "layout_spec")


class EnvConfigError(ValueError):
    """A bad env config; the message names the key (``env.randomize``) and what is allowed."""


def _generator_ranges(randomize: str) -> dict[str, Any]:
    from minesar.sim.layout import JITTER_RANGES, LAYOUT_RANGES, MINE_RANGES
    return {"obstacles": JITTER_RANGES, "layout": LAYOUT_RANGES, "mine": MINE_RANGES}.get(randomize, {})


def _plain(v: Any) -> Any:
    """Tuples to lists, recursively (YAML, JSON and msgpack all read lists back)."""
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    return v


def _check_numbers(v: Any, what: str) -> None:
    if isinstance(v, (list, tuple)):
        for i, x in enumerate(v):
            _check_numbers(x, f"{what}[{i}]")
    elif isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise EnvConfigError(f"{what}: {v!r} is not a finite number")


@dataclass(frozen=True)
class EnvConfig:
    layout: str = "original"              # a builtin name or a layout YAML path
    randomize: str = "none"               # one of RANDOMIZATIONS
    ranges: dict[str, Any] = field(default_factory=dict)   # overrides of that generator's ranges
    # a curriculum: these ranges replace those keys of ``ranges`` from stage 2 on (once the UAV has
    # passed Algorithm 1's gate), e.g. victims deeper in their branch only after stage 1 is learned
    stage2_ranges: dict[str, Any] = field(default_factory=dict)
    randomize_vehicle: bool = False       # every episode draws a vehicle (minesar.sim.vehicle_noise)
    vehicle_ranges: dict[str, Any] = field(default_factory=dict)  # overrides of VehicleRandomization
    # the UAV's observation: the frames at these ages (control steps), stacked newest first; [0] is
    # one frame, the paper's observation (minesar.sim.history says why frames are spaced)
    uav_history_steps: list[int] = field(default_factory=lambda: [0])   # minesar.sim.history
    # the stage from which the past frames are seen: 1, always; 2, zeros until promotion (the policy
    # learns stage 1 as a one-frame policy and its weights on the past frames start at zero)
    uav_history_from_stage: int = 1
    # the layout's geometry as Layout.to_dict() gives it, used instead of loading ``layout``: set by
    # from_wire, so a remote actor builds the learner's layout without its file, or inline in a config
    layout_spec: dict[str, Any] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        # one form for the mappings (lists, not tuples), so a config equals itself after YAML or the wire
        for name in ("ranges", "stage2_ranges", "vehicle_ranges", "layout_spec"):
            v = getattr(self, name)
            if isinstance(v, Mapping):
                object.__setattr__(self, name, _plain(v))
        if isinstance(self.uav_history_steps, tuple):
            object.__setattr__(self, "uav_history_steps", list(self.uav_history_steps))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None, where: str = "env") -> "EnvConfig":
        """Validate and build; missing keys take the defaults. Every problem raises
        `EnvConfigError` naming ``where.key``."""
        data = dict(data or {})
        unknown = sorted(set(data) - set(_KEYS))
        if unknown:
            raise EnvConfigError(f"{where}.{unknown[0]}: unknown key, allowed: {list(_KEYS)}")
        if data.get("layout_spec") is not None and not isinstance(data["layout_spec"], Mapping):
            raise EnvConfigError(f"{where}.layout_spec: expected a mapping (a layout's fields)")
        cfg = cls(**{k: data[k] for k in _KEYS if k in data})
        cfg.validate(where)
        return cfg

    def validate(self, where: str = "env") -> "EnvConfig":
        """Check every field once, before anything starts (builds the layout and draws one
        episode's world from the randomiser with these ranges)."""
        if not isinstance(self.layout, str) or not self.layout:
            raise EnvConfigError(f"{where}.layout: expected a builtin name or a YAML path, got {self.layout!r}")
        if self.randomize not in RANDOMIZATIONS:
            raise EnvConfigError(f"{where}.randomize: {self.randomize!r} not allowed, allowed: {list(RANDOMIZATIONS)}")
        if not isinstance(self.randomize_vehicle, bool):
            raise EnvConfigError(f"{where}.randomize_vehicle: {self.randomize_vehicle!r} is not true/false")
        for name in ("ranges", "stage2_ranges", "vehicle_ranges"):
            if not isinstance(getattr(self, name), Mapping):
                raise EnvConfigError(f"{where}.{name}: expected a mapping, got {type(getattr(self, name)).__name__}")
        known = _generator_ranges(self.randomize)
        for name in ("ranges", "stage2_ranges"):
            if getattr(self, name) and self.randomize == "none":
                raise EnvConfigError(f"{where}.{name}: given, but {where}.randomize is 'none'")
            for k, v in getattr(self, name).items():
                if k not in known:
                    raise EnvConfigError(f"{where}.{name}.{k}: unknown for randomize={self.randomize}, "
                                         f"allowed: {sorted(known)}")
                _check_numbers(v, f"{where}.{name}.{k}")
        from minesar.sim.history import HistoryError, check_history_steps
        try:
            check_history_steps(self.uav_history_steps, f"{where}.uav_history_steps")
        except HistoryError as e:
            raise EnvConfigError(str(e)) from None
        if isinstance(self.uav_history_from_stage, bool) or self.uav_history_from_stage not in (1, 2):
            raise EnvConfigError(f"{where}.uav_history_from_stage: {self.uav_history_from_stage!r} is not 1 or 2")
        if self.uav_history_from_stage != 1 and list(self.uav_history_steps) == [0]:
            raise EnvConfigError(f"{where}.uav_history_from_stage: given, but {where}.uav_history_steps is one "
                                 f"frame ([0]): there is no past to start")
        if self.vehicle_ranges and not self.randomize_vehicle:
            raise EnvConfigError(f"{where}.vehicle_ranges: given, but {where}.randomize_vehicle is false")
        try:
            self.vehicle()
        except ValueError as e:
            raise EnvConfigError(f"{where}.vehicle_ranges: {e}") from None
        from minesar.sim.layout import LayoutError
        try:
            base = self.load_layout()
        except LayoutError as e:
            raise EnvConfigError(f"{where}.layout: {e}") from None
        if self.randomize != "none":
            # stage 2 draws differently only with a curriculum: one draw otherwise (this runs on
            # every weights message an actor receives)
            draws = [(1, "ranges")] + ([(2, "stage2_ranges")] if self.stage2_ranges else [])
            for stage, name in draws:
                try:
                    self._draw(0, base, stage)
                except (ValueError, TypeError, LayoutError) as e:
                    raise EnvConfigError(f"{where}.{name}: randomize={self.randomize} refuses them: {e}") from None
        return self

    def ranges_for(self, stage: int) -> dict[str, Any]:
        """The range overrides episodes of ``stage`` draw with: ``ranges``, and from stage 2 on
        ``stage2_ranges`` over them."""
        return {**self.ranges, **self.stage2_ranges} if stage >= 2 else dict(self.ranges)

    def _draw(self, seed: int, base: Any, stage: int = 1) -> Any:
        from minesar.sim import layout as L
        fn = {"obstacles": L.jitter_layout, "layout": L.random_layout, "mine": L.random_mine}[self.randomize]
        return fn(seed, base, **{k: L.as_tuples(v) for k, v in self.ranges_for(stage).items()})

    def replace(self, **changes: Any) -> "EnvConfig":
        """A copy with ``changes``, validated (the layout spec is dropped if the layout changes)."""
        if "layout" in changes and changes["layout"] != self.layout:
            changes.setdefault("layout_spec", None)
        return dataclasses.replace(self, **changes).validate()

    # ------------------------------------------------------------------ use
    def load_layout(self):
        """The base Layout: from the travelled spec if there is one, else the name/file."""
        from minesar.sim.layout import layout_from_dict, load_layout
        if self.layout_spec is not None:
            return layout_from_dict(self.layout_spec, source=f"layout {self.layout!r} (from the learner)")
        return load_layout(self.layout)

    def vehicle(self):
        """The `VehicleRandomization` episodes draw from, or None (the nominal vehicle)."""
        if not self.randomize_vehicle:
            return None
        from minesar.sim.vehicle_noise import VehicleRandomization
        return VehicleRandomization.from_dict(dict(self.vehicle_ranges)) if self.vehicle_ranges \
            else VehicleRandomization()

    def env_kwargs(self, stage: int = 1) -> dict[str, Any]:
        """Keyword arguments of `minesar.sim.make_env` for this env's episodes of ``stage``."""
        ranges = self.ranges_for(stage)
        rnd: Any = ranges if ranges else True
        vehicle = self.vehicle()
        return {"randomize_layout": rnd if self.randomize == "layout" else False,
                "randomize_obstacles": rnd if self.randomize == "obstacles" else False,
                "randomize_mine": rnd if self.randomize == "mine" else False,
                "vehicle_randomization": vehicle.to_dict() if vehicle is not None else None,
                "uav_history_steps": tuple(self.uav_history_steps),
                "uav_history_blank_past": self.history_blank(stage)}

    def history_blank(self, stage: int) -> bool:
        """Whether the UAV's past frames are zeros in episodes of ``stage``."""
        return stage < self.uav_history_from_stage

    def obs_dims(self) -> dict[str, int]:
        """Each agent's observation width in this env (the UAV's frames stacked): what its policy
        takes and what the learner accepts on the wire."""
        from minesar.sim.history import HISTORY_AGENTS, ONE_FRAME, stacked_obs_dim
        from minesar.sim.spec import AGENTS
        return {a: stacked_obs_dim(a, tuple(self.uav_history_steps) if a in HISTORY_AGENTS else ONE_FRAME)
                for a in AGENTS}

    def check_obs_widths(self, widths: Mapping[str, int | None], source: str = "policy", hint: str = "") -> None:
        """Each agent's policy must take the observation this env gives it (one frame, or the UAV's
        stacked frames), or it would read the wrong values: a ValueError names the first that does
        not, with both widths, then ``hint``. ``widths``: agent -> observation width (None: unknown,
        not checked).
        The one check of a policy against an env: actors on weights, the evaluation on policies."""
        dims = self.obs_dims()
        for agent, width in widths.items():
            if width is not None and int(width) != dims[agent]:
                raise ValueError(f"{source}[{agent}]: takes {int(width)} observation values, this env "
                                 f"({self.describe()}) observes {dims[agent]}" + (f": {hint}" if hint else ""))

    def make_env(self, stage: int = 2, seed: int | None = None, layout: Any = None, **overrides: Any):
        """A `MineEnv` of this env (``layout``: an already loaded base Layout, to load it once)."""
        from minesar.sim.env import make_env
        return make_env(layout if layout is not None else self.load_layout(), stage=stage, seed=seed,
                        **{**self.env_kwargs(stage), **overrides})

    # ------------------------------------------------------------------ records and wire
    def to_dict(self) -> dict[str, Any]:
        """What config.yaml and checkpoints record (plain lists and dicts; the layout's geometry
        too when it is inline rather than a name or file)."""
        d = {"layout": self.layout, "randomize": self.randomize, "ranges": _plain(self.ranges),
             "randomize_vehicle": self.randomize_vehicle, "vehicle_ranges": _plain(self.vehicle_ranges)}
        if self.stage2_ranges:                    # as do runs without a curriculum
            d["stage2_ranges"] = _plain(self.stage2_ranges)
        if list(self.uav_history_steps) != [0]:   # one-frame runs keep their records as they were
            d["uav_history_steps"] = list(self.uav_history_steps)
        if self.uav_history_from_stage != 1:
            d["uav_history_from_stage"] = int(self.uav_history_from_stage)
        if self.layout_spec is not None:
            d["layout_spec"] = _plain(self.layout_spec)
        return d

    def to_wire(self) -> dict[str, Any]:
        """`to_dict` plus the layout's full geometry, for actors that lack the layout file."""
        return {**self.to_dict(), "layout_spec": _plain(self.load_layout().to_dict())}

    @classmethod
    def from_wire(cls, data: Mapping[str, Any]) -> "EnvConfig":
        """The env a weights message carries (`to_wire`'s form), validated."""
        if not isinstance(data, Mapping):
            raise EnvConfigError(f"env: expected a mapping, got {type(data).__name__}")
        d = dict(data)
        spec = d.pop("layout_spec", None)
        if spec is not None and not isinstance(spec, Mapping):
            raise EnvConfigError("env.layout_spec: expected a mapping")
        return cls.from_dict({**d, "layout_spec": dict(spec) if spec is not None else None}, where="env")

    def effective_ranges(self) -> dict[str, Any]:
        """Every range the randomiser draws from: its defaults with this config's overrides."""
        return _plain({**_generator_ranges(self.randomize), **self.ranges})

    def provenance(self) -> dict[str, Any]:
        """The run record's env: `to_dict` plus the ranges in effect and the legacy flags
        (``randomize_obstacles`` ...) that metrics rows and older readers use."""
        vehicle = self.vehicle()
        return {**self.to_dict(), **self.flags(), "randomization_ranges": self.effective_ranges(),
                "vehicle_randomization": vehicle.to_dict() if vehicle is not None else None}

    def flags(self) -> dict[str, Any]:
        """One boolean per randomisation (the keys metrics rows carry)."""
        return {"layout": self.layout, "randomize_layout": self.randomize == "layout",
                "randomize_obstacles": self.randomize == "obstacles", "randomize_mine": self.randomize == "mine",
                "randomize_vehicle": self.randomize_vehicle}

    def describe(self) -> str:
        """One line for logs and progress: ``original, obstacles randomised, vehicle nominal``."""
        rnd = "fixed" if self.randomize == "none" else f"{self.randomize} randomised" + (
            f" ({', '.join(sorted(self.ranges))} widened)" if self.ranges else "")
        if self.stage2_ranges:
            rnd += f", from stage 2 {', '.join(f'{k}={_plain(v)}' for k, v in sorted(self.stage2_ranges.items()))}"
        hist = "" if list(self.uav_history_steps) == [0] else \
            f", UAV frames {list(self.uav_history_steps)} steps old" + (
                f" from stage {self.uav_history_from_stage}" if self.uav_history_from_stage != 1 else "")
        return f"{self.layout}, {rnd}, vehicle {'randomised' if self.randomize_vehicle else 'nominal'}{hist}"

    def conflicts(self, given: Mapping[str, Any]) -> list[str]:
        """The fields of ``given`` (what an actor's flags said) that differ from this env."""
        mine = self.to_dict()
        return [f"{k}={_plain(v)!r} (the learner's run: {mine[k]!r})" for k, v in given.items()
                if k in mine and k != "layout_spec" and _plain(v) != mine[k]]



# ---------------------------------------------------------------------- command line
def add_env_arguments(parser: Any, layout_help: str = "builtin layout or YAML file") -> None:
    """The env flags every command that builds an env from an `EnvConfig` shares (the learner,
    ``deploy.sitl``, ``deploy.mine_json``): ``--layout``, one of ``--randomize-obstacles`` /
    ``--randomize-layout`` / ``--randomize-mine`` / ``--no-randomize``, ``--randomize-vehicle``.
    Each defaults to None (not given); `env_from_arguments` applies the given ones to a base env."""
    parser.add_argument("--layout", default=None, help=layout_help)
    rnd = parser.add_mutually_exclusive_group()
    rnd.add_argument("--randomize-obstacles", action="store_const", dest="randomize", const="obstacles",
                     help="the paper's protocol: the layout's geometry kept, obstacles, victim distance and start "
                          "poses redrawn every episode (minesar.sim.layout.jitter_layout)")
    rnd.add_argument("--randomize-layout", action="store_const", dest="randomize", const="layout",
                     help="a new seeded random layout (width, fork angle, target angle, obstacles) every episode")
    rnd.add_argument("--randomize-mine", action="store_const", dest="randomize", const="mine",
                     help="every episode a new mine: tunnel length, width, height, fork and target angles, branch "
                          "width and length, victim place, obstacles and start poses (minesar.sim.layout.random_mine)")
    rnd.add_argument("--no-randomize", action="store_const", dest="randomize", const="none",
                     help="the layout as it is, every episode (whatever the config says)")
    parser.add_argument("--randomize-vehicle", action="store_true", default=None,
                        help="every episode draws a vehicle: lidar noise and dropouts, mass (so hover thrust), "
                             "rate-loop lag, 0-2 steps of control latency (minesar.sim.vehicle_noise; with a layout "
                             "randomisation or alone)")


def env_from_arguments(args: Any, base: EnvConfig | None = None) -> EnvConfig:
    """``base`` (default: the original layout, fixed) with the env flags ``args`` gave
    (`add_env_arguments`), validated; EnvConfigError names the bad one."""
    env = base if base is not None else EnvConfig().validate()
    if getattr(args, "layout", None) is not None:
        env = env.replace(layout=args.layout)
    randomize = getattr(args, "randomize", None)
    if randomize is not None and randomize != env.randomize:
        env = env.replace(randomize=randomize, ranges={})  # the base's ranges were another generator's
    if getattr(args, "randomize_vehicle", None):
        env = env.replace(randomize_vehicle=True)
    return env
