"""The training configuration, grouped by concern, and its command-line flags.

The defaults are the paper's: TD3 with its original hyper-parameters (Fujimoto et al. 2018), two hidden
layers of 200 ReLU units, mini-batches of 100, 100,000 steps.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import json
from pathlib import Path
from typing import Any

from f1tenth_mj import cli_errors, files
from f1tenth_mj.presets import Preset, get_preset

ACTIVATIONS = ("relu", "tanh", "leaky_relu")
WARMUP_POLICIES = ("uniform", "actor", "search")
ORACLE_TEACHERS = ("search", "search_fine")
"""collector.teacher values that name a search oracle (planners.search.ORACLES without their in-sight suffix)."""
NOISE_KINDS = ("gaussian", "ou", "held")
LOGGERS = ("csv", "tensorboard")


ENSEMBLE_SEPARATOR = "+"
"""Joins the runs of an ensemble: an agent's name (evaluation) or a teacher (collector.teacher)."""


def is_run_step(text: str) -> bool:
    """Whether text names a checkpoint as RUN_DIR:STEP (network.init_from, collector.teacher)."""
    folder, colon, step = text.rpartition(":")
    return bool(colon and folder and step.isdigit())


@dataclasses.dataclass
class EnvConfig:
    """Which task the agent trains on."""

    task: str = "cth_mincurve"
    """Task name, one of tasks.ALL_TASKS."""
    track: str = "oval_small"
    """Built-in track name or path to a map YAML."""
    simulator: str = "mujoco"
    """Simulator: mujoco or kinematic."""
    obstacles: bool = True
    """Spawn random obstacles each episode, as the paper trains."""
    seed: int = 0
    """Seed of torch and of every episode's task randomness."""
    preset: str = "testbed"
    """Environment preset (f1tenth_mj.presets): testbed, paper_text or paper_code."""
    speed_rule: str = "preset"
    """Speed rule of the modification planner: raceline, steering, lateral_accel, or preset (the preset's)."""
    start: str = "preset"
    """Where training episodes start: line, random (anywhere on the center line), or preset (the preset's)."""
    num_beams: int = 0
    """Range-finder beams, or 0 for the preset's (the paper: 10)."""
    crash_margin: float = 0.0
    """Clearance (m) round the car's footprint that counts as a crash in training, a margin the agent learns to
    keep; it races, as it is evaluated, with its body as the crash test."""
    preset_changes: dict = dataclasses.field(default_factory=dict)
    """Changes to the preset's settings by field, as JSON (e.g. {"obstacle_rule": "passable", "sim.collision":
    "footprint"}): a rung between presets; {} for none."""
    training_changes: dict = dataclasses.field(default_factory=dict)
    """Changes to the preset's settings in training only, on top of preset_changes, as JSON (e.g.
    {"sim.num_obstacles": [6, 8]}): the agent races, as it is evaluated, without them; {} for none."""

    def preset_settings(self, training: bool = False) -> Preset:
        """The preset the agent races in (its changes), or with training, the one it trains in."""
        return get_preset(self.preset, {**self.preset_changes, **self.training_changes} if training else self.preset_changes)

    def task_options(self, training: bool = True) -> dict:
        """The keyword arguments of tasks.load besides the task name: the preset and what overrides it (with
        training, the training-only changes too)."""
        changed = self.preset_changes or (training and self.training_changes)
        options = dict(track=self.track, simulator=self.simulator, obstacles=self.obstacles, seed=self.seed,
                       preset=self.preset_settings(training) if changed else self.preset)
        if self.speed_rule != "preset":
            options["speed_rule"] = self.speed_rule
        if self.start != "preset":
            options["start"] = self.start
        if self.num_beams:
            options["num_beams"] = self.num_beams
        if self.crash_margin:
            options["crash_margin"] = self.crash_margin
        return options

    def race_options(self) -> dict:
        """The task options an agent of this config races in: its training task's from the start line, the
        training-only settings (start, crash margin, training changes) left out."""
        options = self.task_options(training=False)
        options.pop("crash_margin", None)
        return {**options, "start": "line"}


@dataclasses.dataclass
class CollectorConfig:
    """How experience is gathered."""

    steps: int = 100_000
    """Environment steps of the whole run."""
    warmup_steps: int = 1_000
    """Initial steps before the first update (the TD3 paper: 1000 outside fixed-length tasks)."""
    warmup_policy: str = "uniform"
    """Actions of the warm-up: uniform (random in [-1, 1], the TD3 paper), actor (actor plus noise, the paper's
    code) or search (planners.search's oracle, which knows the squares: demonstrations of passes; kinematic only)."""
    label_every: int = 0
    """Steps between the teacher's labels of every member's own state after the warm-up, demonstrations for
    optim.bc_weight on the states the actor drives into (DAgger, Ross et al. 2011); 0: none."""
    teacher: str = "search"
    """Who labels (label_every): search, the search oracle (planners.search; kinematic only), search_fine, the same
    choosing among its finer corrections (it is also the warm-up's oracle), or RUN_DIR:STEP, a
    trained actor reading the same policy vector, in a population folder each member's own task and seed's run
    (several joined by `+`: the median of their actions, an ensemble teacher); a
    privileged actor's (network.privileged_actor) distils what it knows of the squares into an actor that sees them
    only through its beams (learning by cheating, Chen et al. 2019)."""
    oracle_in_sight: bool = False
    """The search oracle of the warm-up and the labels knows only the squares within the range finder's reach of
    the car, which the agent could see, instead of all of the lap's: a teacher the actor can follow from its inputs."""
    oracle_margin: float = 0.0
    """Metres the search oracle of the warm-up and the labels grows the car's body by on every side when it plans:
    its passes leave that much room for the pupil's error in copying them (its own laps still end on the body)."""


@dataclasses.dataclass
class ReplayBufferConfig:
    """Where transitions are kept."""

    buffer_size: int = 1_000_000
    """Capacity in transitions (the TD3 paper keeps the whole run)."""


@dataclasses.dataclass
class NetworkConfig:
    """Shape of the actor and the twin critics."""

    hidden_sizes: tuple[int, ...] = (200, 200)
    """Units of each hidden layer."""
    activation: str = "relu"
    """Hidden activation: relu, tanh or leaky_relu."""
    critic_layer_norm: bool = False
    """Normalise each hidden layer of the critics before its activation (LayerNorm without a learned scale or
    shift); the actors are unchanged."""
    privileged_critic: bool = False
    """The critics also read what the range finder may not show, the car's place across the track and the next
    squares' places and side gaps (`envs.RacingTask.privileged_observation`): an asymmetric actor-critic (Pinto et
    al. 2018). Training only: the actors, and so every evaluation, read the policy vector alone."""
    privileged_actor: bool = False
    """The actors read the privileged observation too, and so do the critics: an agent told where the next squares
    are, the teacher of a distillation (collector.teacher) and the measure of what the beams hide. It races only in
    this project's simulators, which can tell it (`checkpoint.Policy.bind`)."""
    privileged_head: float = 0.0
    """Weight of an auxiliary task for actors that read the policy vector alone: a linear head on each actor's last
    hidden layer predicts the privileged observation (mean squared error over its entries, added to the actor's
    loss on every actor update), so the features the actor steers by learn where the squares are (auxiliary
    tasks, Jaderberg et al. 2017). Training only: the critics and the saved actor read the policy vector alone;
    0: no head."""
    heads: int = 1
    """Actor-critic heads per agent: one car, driven by the median of the heads' actions, whose transitions each
    head trains on with its own twin critics (an ensemble within one run's steps; head j drawn as seed + 1000 j)."""
    init_from: str = ""
    """RUN_DIR:STEP, a checkpoint whose actor and critics (targets included) and privileged head a new run starts
    from instead of freshly drawn ones (a population folder: each member its own task and seed's run there); ""
    for none."""

    @property
    def privileged(self) -> bool:
        """Whether each stored observation carries the privileged entries after the policy vector."""
        return self.critics_privileged or self.privileged_head > 0

    @property
    def critics_privileged(self) -> bool:
        """Whether the critics read the privileged entries (with a privileged critic or actor)."""
        return self.privileged_critic or self.privileged_actor


@dataclasses.dataclass
class OptimConfig:
    """TD3 losses and optimisers."""

    actor_lr: float = 1e-3
    """Adam learning rate of the actor."""
    critic_lr: float = 1e-3
    """Adam learning rate of the critics."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Soft target update rate."""
    policy_noise: float = 0.2
    """Std of the target policy smoothing noise."""
    noise_clip: float = 0.5
    """Clip of the target policy smoothing noise."""
    policy_delay: int = 2
    """Critic updates per actor and target update."""
    exploration_noise: float = 0.1
    """Std of the noise added to the actor's action while collecting."""
    exploration_kind: str = "gaussian"
    """Exploration noise: gaussian (white), ou (Ornstein-Uhlenbeck) or held (one draw held for exploration_hold steps)."""
    exploration_hold: int = 5
    """Decisions a held noise draw lasts."""
    exploration_theta: float = 0.15
    """Mean reversion of the Ornstein-Uhlenbeck noise per decision."""
    exploration_spread: bool = False
    """Draw each episode's noise std uniformly from [0, exploration_noise] (a spread of scales, as Ape-X's actors)."""
    exploration_final: float = 1.0
    """The noise std at the run's last step, as a share of exploration_noise, reached linearly from the first (1: constant)."""
    batch_size: int = 100
    """Transitions per mini-batch."""
    updates_per_step: int = 1
    """Critic updates per environment step (the actor and targets every policy_delay of them)."""
    n_step: int = 1
    """Rewards summed before the critics' target bootstraps: 1 is TD3's one-step target, n the n-step return."""
    priority_alpha: float = 0.0
    """Prioritized replay's exponent: transitions drawn in proportion to |TD error|**alpha (0: uniformly, TD3's)."""
    priority_beta: float = 0.4
    """Prioritized replay's importance-sampling exponent at the first step, raised linearly to 1 by collector.steps."""
    mirror_share: float = 0.0
    """Share of each mini-batch replaced by its left-right mirror image (the same steps on the mirrored track,
    steering negated): data augmentation that trains passing on both sides (0: none, TD3's)."""
    bc_weight: float = 0.0
    """Weight of a behaviour-cloning term in the actor's loss, the squared distance to the demonstrated actions on
    a mini-batch of them, the search oracle's warm-up steps and the teacher's labels (collector.label_every) (TD3+BC,
    Fujimoto & Gu 2021, on demonstrations as in DDPGfD); the Q term is then divided by its batch's mean |Q|, so a
    weight means the same under every reward signal (0: TD3's)."""


@dataclasses.dataclass
class LoggingConfig:
    """What the run writes and shows."""

    checkpoint_every: int = 10_000
    """Steps between checkpoints (taken at the first episode end after each multiple)."""
    log_every: int = 1_000
    """Steps between rows of updates.csv."""
    curve_window: int = 100
    """Episodes in the moving average of training_curve.png and of the completion rate."""
    progress_bar: bool = True
    """Show a tqdm progress bar."""
    logger: str = "csv"
    """TorchRL logger of losses, returns, completion rate and lap times: csv or tensorboard (RUN_DIR/logs)."""


@dataclasses.dataclass
class TrainConfig:
    """Everything a training run needs, saved as config.json in the run folder."""

    env: EnvConfig = dataclasses.field(default_factory=EnvConfig)
    collector: CollectorConfig = dataclasses.field(default_factory=CollectorConfig)
    replay_buffer: ReplayBufferConfig = dataclasses.field(default_factory=ReplayBufferConfig)
    network: NetworkConfig = dataclasses.field(default_factory=NetworkConfig)
    optim: OptimConfig = dataclasses.field(default_factory=OptimConfig)
    logging: LoggingConfig = dataclasses.field(default_factory=LoggingConfig)

    def __post_init__(self):
        positive = {
            "collector.steps": self.collector.steps,
            "replay_buffer.buffer_size": self.replay_buffer.buffer_size,
            "optim.batch_size": self.optim.batch_size,
            "optim.policy_delay": self.optim.policy_delay,
            "optim.updates_per_step": self.optim.updates_per_step,
            "optim.n_step": self.optim.n_step,
            "optim.exploration_hold": self.optim.exploration_hold,
            "network.heads": self.network.heads,
            "logging.checkpoint_every": self.logging.checkpoint_every,
            "logging.log_every": self.logging.log_every,
            "logging.curve_window": self.logging.curve_window,
        }
        for name, value in positive.items():
            if value < 1:
                raise ValueError(f"{name} must be >= 1, got {value}")
        if not 0 <= self.env.crash_margin < 1:
            raise ValueError(f"env.crash_margin must be in [0, 1) m, got {self.env.crash_margin}")
        self.env.preset_settings(training=True)  # an unknown preset or setting is named before any work
        if self.env.num_beams < 0:
            raise ValueError(f"env.num_beams must be >= 0 (0: the preset's), got {self.env.num_beams}")
        if self.collector.warmup_steps < 0:
            raise ValueError(f"collector.warmup_steps must be >= 0, got {self.collector.warmup_steps}")
        if not 0 < self.optim.gamma <= 1:
            raise ValueError(f"optim.gamma must be in (0, 1], got {self.optim.gamma}")
        if not 0 < self.optim.tau <= 1:
            raise ValueError(f"optim.tau must be in (0, 1], got {self.optim.tau}")
        if self.collector.warmup_policy not in WARMUP_POLICIES:
            raise ValueError(f"collector.warmup_policy must be one of {WARMUP_POLICIES}, got {self.collector.warmup_policy!r}")
        teacher = self.collector.teacher
        network_teacher = teacher not in ORACLE_TEACHERS
        oracle = self.collector.warmup_policy == "search" or (self.collector.label_every > 0 and not network_teacher)
        searching = self.collector.warmup_policy == "search" and self.collector.warmup_steps > 0
        if self.collector.label_every < 0:
            raise ValueError(f"collector.label_every must be >= 0 (0: no labels), got {self.collector.label_every}")
        if network_teacher and not all(is_run_step(part) for part in teacher.split(ENSEMBLE_SEPARATOR)):
            raise ValueError(f"collector.teacher must be one of {', '.join(ORACLE_TEACHERS)}, RUN_DIR:STEP or "
                             f"RUN_DIR:STEP+RUN_DIR:STEP+..., got {teacher!r}")
        if network_teacher and not self.collector.label_every:
            raise ValueError(f"collector.teacher {teacher!r} labels the states after the warm-up: it needs "
                             "collector.label_every > 0")
        if network_teacher and self.collector.warmup_policy == "search":
            raise ValueError(f"collector.teacher {teacher!r} labels after the warm-up; warmup_policy 'search' "
                             "demonstrates with the search oracle: warm up with 'actor' or 'uniform'")
        for name, used in (("warmup_policy 'search'", self.collector.warmup_policy == "search"),
                           (f"label_every {self.collector.label_every}", self.collector.label_every > 0 and not network_teacher)):
            if used and self.env.simulator != "kinematic":
                raise ValueError(f"collector.{name} predicts with the kinematic model; env.simulator is "
                                 f"{self.env.simulator!r}, not 'kinematic'")
        if self.optim.bc_weight < 0:
            raise ValueError(f"optim.bc_weight must be >= 0, got {self.optim.bc_weight}")
        if self.optim.bc_weight and not (searching or self.collector.label_every):
            raise ValueError(f"optim.bc_weight {self.optim.bc_weight} clones demonstrations: it "
                             f"needs collector.warmup_policy 'search' with warmup_steps > 0 (got "
                             f"{self.collector.warmup_policy!r}, {self.collector.warmup_steps}) or collector.label_every > 0")
        if self.collector.oracle_in_sight and not oracle:
            raise ValueError("collector.oracle_in_sight limits the search oracle's knowledge: it needs "
                             "collector.warmup_policy 'search' or collector.label_every > 0 with an oracle teacher")
        if not 0 <= self.collector.oracle_margin < 1:
            raise ValueError(f"collector.oracle_margin must be in [0, 1) m, got {self.collector.oracle_margin}")
        if self.collector.oracle_margin and not oracle:
            raise ValueError(f"collector.oracle_margin {self.collector.oracle_margin} is the search oracle's: it needs "
                             "collector.warmup_policy 'search' or collector.label_every > 0 with an oracle teacher")
        if self.collector.label_every and not self.optim.bc_weight:
            raise ValueError(f"collector.label_every {self.collector.label_every} labels demonstrations for the "
                             "behaviour-cloning term: it needs optim.bc_weight > 0")
        if self.network.privileged_head < 0:
            raise ValueError(f"network.privileged_head must be >= 0, got {self.network.privileged_head}")
        if self.network.privileged_head and self.network.privileged_actor:
            raise ValueError(f"network.privileged_head {self.network.privileged_head} teaches actors that read the "
                             "policy vector alone what network.privileged_actor's actors are told: use one or the "
                             "other")
        if self.network.privileged and self.optim.mirror_share:
            which = next(name for name in ("privileged_actor", "privileged_critic", "privileged_head")
                         if getattr(self.network, name))
            raise ValueError(f"optim.mirror_share {self.optim.mirror_share} mirrors the policy vector only; "
                             f"network.{which}'s inputs have no mirror image: use one or the other")
        if self.optim.exploration_kind not in NOISE_KINDS:
            raise ValueError(f"optim.exploration_kind must be one of {NOISE_KINDS}, got {self.optim.exploration_kind!r}")
        if self.optim.exploration_final < 0:
            raise ValueError(f"optim.exploration_final must be >= 0, got {self.optim.exploration_final}")
        for name in ("priority_alpha", "priority_beta", "mirror_share"):
            if not 0 <= getattr(self.optim, name) <= 1:
                raise ValueError(f"optim.{name} must be in [0, 1], got {getattr(self.optim, name)}")
        if self.optim.exploration_noise < 0:
            raise ValueError(f"optim.exploration_noise must be >= 0, got {self.optim.exploration_noise}")
        if not 0 < self.optim.exploration_theta <= 1:
            raise ValueError(f"optim.exploration_theta must be in (0, 1], got {self.optim.exploration_theta}")
        if self.logging.logger not in LOGGERS:
            raise ValueError(f"logging.logger must be one of {LOGGERS}, got {self.logging.logger!r}")
        if self.network.activation not in ACTIVATIONS:
            raise ValueError(f"network.activation must be one of {ACTIVATIONS}, got {self.network.activation!r}")
        if self.network.init_from and not is_run_step(self.network.init_from):
            raise ValueError(f"network.init_from must be RUN_DIR:STEP, got {self.network.init_from!r}")
        if not self.network.hidden_sizes or min(self.network.hidden_sizes) < 1:
            raise ValueError(f"network.hidden_sizes must be positive, got {self.network.hidden_sizes}")

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Plain nested dict (JSON-ready)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, dict[str, Any]]) -> TrainConfig:
        """Inverse of to_dict; unknown sections or fields raise ValueError."""
        sections = {}
        for section in dataclasses.fields(cls):
            values = dict(data.get(section.name, {}))
            known = {f.name for f in dataclasses.fields(section.default_factory)}
            unknown = set(values) - known
            if unknown:
                raise ValueError(f"unknown {section.name} fields {sorted(unknown)}")
            if "hidden_sizes" in values:
                values["hidden_sizes"] = tuple(values["hidden_sizes"])
            sections[section.name] = section.default_factory(**values)
        unknown = set(data) - set(sections)
        if unknown:
            raise ValueError(f"unknown config sections {sorted(unknown)}")
        return cls(**sections)

    def save(self, path: Path) -> None:
        """Write the config as JSON, replacing the file at once (a resume rewrites it)."""
        files.write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: Path) -> TrainConfig:
        """Read a config written by save."""
        return cls.from_dict(json.loads(Path(path).read_text()))


def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass, by field name."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body
    docs = {}
    for node, after in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant):
            docs[node.target.id] = after.value.value
    return docs


def add_config_flags(parser: argparse.ArgumentParser, exclude: tuple[str, ...] = ()) -> None:
    """One flag per config field (--task, --warmup-steps, --obstacles/--no-obstacles, ...), absent unless given;
    none for the fields named in `exclude` ("section.field")."""
    for section in dataclasses.fields(TrainConfig):
        group = parser.add_argument_group(section.name)
        docs = field_docs(section.default_factory)
        for field in dataclasses.fields(section.default_factory):
            if f"{section.name}.{field.name}" in exclude:
                continue
            flag = "--" + field.name.replace("_", "-")
            default = field.default
            kwargs = dict(
                dest=f"{section.name}.{field.name}",
                default=argparse.SUPPRESS,
                help=f"{docs[field.name]} (default: {default})",
                metavar=None if isinstance(default, bool) else field.name.upper(),
            )
            if field.default is dataclasses.MISSING:  # a dict, given as JSON
                kwargs.update(help=f"{docs[field.name]}", metavar="JSON")
                group.add_argument(flag, type=cli_errors.json_object, **kwargs)
            elif isinstance(default, bool):
                group.add_argument(flag, action=argparse.BooleanOptionalAction, **kwargs)
            elif isinstance(default, tuple):
                group.add_argument(flag, type=int, nargs="+", **kwargs)
            else:
                group.add_argument(flag, type=type(default), **kwargs)


def given_flags(args: argparse.Namespace) -> dict[str, Any]:
    """The config fields given on the command line, by "section.field"."""
    return {key: value for key, value in vars(args).items() if "." in key}


def apply_settings(config: TrainConfig, settings: dict[str, Any]) -> TrainConfig:
    """The config with `settings` ("section.field": value) applied; an unknown name raises ValueError naming it."""
    data = config.to_dict()
    for key, value in settings.items():
        section, _, name = key.partition(".")
        if section not in data or name not in data[section]:
            raise ValueError(f"unknown training setting {key!r}; settings are named section.field, e.g. optim.batch_size")
        data[section][name] = value
    return TrainConfig.from_dict(data)


def apply_flags(config: TrainConfig, args: argparse.Namespace) -> TrainConfig:
    """The config with every flag given on the command line applied."""
    return apply_settings(config, given_flags(args))
