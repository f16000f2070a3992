"""Agent configurations: spec defaults, JSON config files in ``data_specs/configs/`` and overrides.

A config file is a flat JSON object; an optional ``"base"`` key names another config whose
values it overrides. Every key a config may hold is a field of one of the groups below (the
spec's ``verbal_hard`` values, docs/agent.md "Configuration", with ``max_ask_budget`` 20 as in
effect in the original runs); unknown keys are a :class:`DataError`. :func:`load_config` returns
a frozen :class:`AgentConfig`; :meth:`AgentConfig.to_dict` is the flat form written to a run's
``config.json`` and checkpoints (same keys, same order as the files).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import data_specs
from vnla_tools.agent.multipriority import check_mp_tasks
from vnla_tools.errors import DataError
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.jsonfile import read_json
from vnla_tools.metrics import DEFAULT_RADIUS, MetricOptions
from vnla_tools.nav.actions import END, FIRST_GOAL, FORWARD, IGNORE, START

CONFIG_DIR = Path(data_specs.__file__).parent / "configs"
DEFAULT_CONFIG = "cpu_default"
META_KEYS = ("base", "name", "description")  # in files, not config values


COM_VARIANTS = ("com", "ro", "ws")
COM_NORMS = ("pmi", "row")
COM_DEFAULTS: dict[str, Any] = {
    "variant": "com",  # com | ro | ws: which build-com output (<root>/com/<variant>_<norm>)
    "norm": "pmi",  # pmi | row
    "path": None,  # explicit COM prefix or .pt file (absolute, or relative to the data root)
    "hidden_sizes": [1024, 512],  # the detection head's two hidden layers
    "detection_loss": 0.0,  # coefficient of the BCE supervision of Output A (0 = off, the dissertation)
    "pos_weight": 1.0,  # BCE weight of "in view" entries (1 = plain BCE; ~40 balances the embedded world's 2.3 %)
    "output": "sum",  # Output B = A · M (sum, the dissertation) or A · M / N (mean: the scale of a feature)
}
COM_OUTPUTS = ("sum", "mean")


@dataclass(frozen=True)
class ComSettings:
    """Resolved ``com`` config value."""

    variant: str
    norm: str
    path: str | None
    hidden_sizes: tuple[int, ...]
    detection_loss: float
    pos_weight: float = 1.0
    output: str = "sum"

    def source(self, root: DataRoot | None) -> Path:
        """The COM prefix or ``.pt`` file this setting names, on ``root``."""
        if self.path is not None:
            given = Path(self.path)
            if given.is_absolute() or root is None:
                return given
            return root.path / given
        if root is None:
            raise DataError("the COM module needs a data root to find its matrix", field="com")
        return root.com_dir / f"{self.variant}_{self.norm}"


def com_settings(value: Any) -> ComSettings | None:
    """Parse the ``com`` config value (None = module off); bad values are a :class:`DataError`."""
    if value is None or value is False:
        return None
    if isinstance(value, str):
        value = {"variant": value} if value in COM_VARIANTS else {"path": value}
    if not isinstance(value, dict):
        raise DataError("com must be null, a variant name, a path or an object", field="com")
    unknown = sorted(set(value) - set(COM_DEFAULTS))
    if unknown:
        raise DataError(
            f"unknown com key '{unknown[0]}' (expected {', '.join(COM_DEFAULTS)})", field=f"com.{unknown[0]}"
        )
    merged = {**COM_DEFAULTS, **value}
    if merged["variant"] not in COM_VARIANTS:
        raise DataError(
            f"com.variant '{merged['variant']}' is not one of {', '.join(COM_VARIANTS)}", field="com.variant"
        )
    if merged["norm"] not in COM_NORMS:
        raise DataError(f"com.norm '{merged['norm']}' is not one of {', '.join(COM_NORMS)}", field="com.norm")
    hidden = merged["hidden_sizes"]
    if not (isinstance(hidden, list) and len(hidden) == 2 and all(isinstance(h, int) and h > 0 for h in hidden)):
        raise DataError("com.hidden_sizes must be two positive integers", field="com.hidden_sizes")
    coef = merged["detection_loss"]
    coef = 1.0 if coef is True else 0.0 if coef is False else coef
    if not isinstance(coef, (int, float)) or coef < 0:
        raise DataError("com.detection_loss must be a coefficient >= 0 (or true/false)", field="com.detection_loss")
    pos_weight = merged["pos_weight"]
    if not isinstance(pos_weight, (int, float)) or isinstance(pos_weight, bool) or pos_weight <= 0:
        raise DataError("com.pos_weight must be a number > 0", field="com.pos_weight")
    if merged["output"] not in COM_OUTPUTS:
        raise DataError(f"com.output '{merged['output']}' is not one of {', '.join(COM_OUTPUTS)}", field="com.output")
    return ComSettings(
        merged["variant"],
        merged["norm"],
        merged["path"],
        tuple(hidden),
        float(coef),
        float(pos_weight),
        merged["output"],
    )


@dataclass(frozen=True)
class DataConfig:
    """Which task files of the data root and how instructions are read."""

    task_kind: str = "asknav"  # asknav | noroom
    no_room: int = 0
    max_input_length: int = 50
    min_word_count: int = 1
    split_by_spaces: bool = True


@dataclass(frozen=True)
class EpisodeConfig:
    """Episode length, success radius, help budget and the advisor's and oracles' options."""

    max_episode_length: int = 25
    success_radius: float = DEFAULT_RADIUS
    query_ratio: float = 0.4
    max_ask_budget: int = 20
    n_subgoal_steps: int = 4
    advisor: str = "verbal_hard"  # verbal_hard | verbal_easy
    verbal_hard_repeats: str = "emit"  # emit | drop (compat: repeated look up/down dropped)
    verbal_easy_empty: str = "drop"  # drop | keep (compat: empty <ignore> phrases kept)
    ended_agents: str = "step"  # step (original) | freeze
    reencode: str = "changed"  # changed | all (original: after a request every row is re-encoded, fresh dropout masks)
    first_goal: str = "intent"  # intent | compat (multi-priority <first_goal> handling, docs/agent.md)
    mp_lookahead: str = "copy"  # copy | compat (the MP code: a look-ahead passing a goal switches the agent's subtask)
    sem_single: str = "mean"  # evaluation time budget of a key with a single training trajectory


@dataclass(frozen=True)
class AskingConfig:
    """The asking teacher's thresholds and rules, and the training ask feedback."""

    deviate_threshold: float = 8.0
    uncertain_threshold: float = 1.0
    unmoved_threshold: int = 9
    ask_rules: str = "all"  # all | rule_a_e | rule_b_d
    ask_baseline: str = "teacher"  # teacher (learned head) | none | first | random


@dataclass(frozen=True)
class ModelConfig:
    """Layer sizes and the navigation head's classes."""

    word_embed_size: int = 256
    nav_embed_size: int = 32
    ask_embed_size: int = 32
    hidden_size: int = 512
    dropout_ratio: float = 0.5
    coverage_size: int = 10
    img_feature_size: int = 2048
    budget_embed_size: int = 16
    ask_hidden_size: int = 512
    backprop_softmax: int = 1
    backprop_ask_features: int = 0
    mp_ask_head: str = "mlp"  # mlp (VNLA) | lstm (the MP code's LSTM ask head)
    ask_loss_on_probabilities: bool = False  # True: the MP code's ask loss, cross-entropy over softmax outputs
    nav_classes: tuple[int, ...] = (0, 1, 2, 3, 4, 5)  # agent actions the nav head predicts; MP: add 8 (<first_goal>)
    extra_input_size: int = 0  # size of an extra decoder input vector per step (COM module hook)


@dataclass(frozen=True)
class TrainingConfig:
    """Seed, batches, schedule, feedback and validation."""

    seed: int = 1
    batch_size: int = 100
    n_iters: int = 100000
    log_every: int = 1000
    save_every: int = 1000
    lr: float = 1e-4
    weight_decay: float = 5e-4
    start_lr_decay: int = 5000
    decay_lr_every: int = 1000
    lr_decay_rate: float = 1.0
    nav_feedback: str = "sample"  # sample | argmax | teacher
    ask_feedback: str = "teacher"
    val_splits: tuple[str, ...] = ("val_seen", "val_unseen")
    val_max_tasks: int = 0  # 0 = every validation task
    init_from: str | None = None  # warm start: a run folder or checkpoint whose weights start this run (warm_start.py)


@dataclass(frozen=True)
class ComConfig:
    """The COM module (key ``com``: None = off, a variant name, a path or an object; see com_module)."""

    spec: Any = field(default=None, metadata={"key": "com"})

    @property
    def settings(self) -> ComSettings | None:
        """The parsed ``com`` value (None when the module is off)."""
        return com_settings(self.spec)


@dataclass(frozen=True)
class MpConfig:
    """Multi-priority tasks (key ``mp_tasks``: the folder ``<root>/mp/<mp_tasks>/``, None = original tasks) and the
    share of original episodes mixed into their training set."""

    tasks: str | None = field(default=None, metadata={"key": "mp_tasks"})
    mix_original: float = 0.0  # fraction of original episodes mixed into the MP training set (0 = off; MIX05 = 0.5)
    mix_total: int = 0  # size of the mixed training set (0 = the largest both task files can fill)


GROUPS: dict[str, type] = {
    "data": DataConfig,
    "episode": EpisodeConfig,
    "asking": AskingConfig,
    "model": ModelConfig,
    "training": TrainingConfig,
    "com": ComConfig,
    "mp": MpConfig,
}


def _key(f: dataclasses.Field[Any]) -> str:
    return str(f.metadata.get("key", f.name))


# flat config key -> (group attribute, field name), in file order
KEYS: dict[str, tuple[str, str]] = {
    _key(f): (group, f.name) for group, cls in GROUPS.items() for f in dataclasses.fields(cls)
}
TUPLE_KEYS = frozenset(
    _key(f) for cls in GROUPS.values() for f in dataclasses.fields(cls) if isinstance(f.default, tuple)
)


@dataclass(frozen=True)
class AgentConfig:
    """A resolved agent config: one frozen group per concern, plus the config's name."""

    name: str = DEFAULT_CONFIG
    data: DataConfig = field(default_factory=DataConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    asking: AskingConfig = field(default_factory=AskingConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    training: TrainingConfig = field(default_factory=TrainingConfig)
    com: ComConfig = field(default_factory=ComConfig)
    mp: MpConfig = field(default_factory=MpConfig)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], path: Path | None = None) -> AgentConfig:
        """From flat ``key: value`` pairs (missing keys take the defaults; ``name`` optional); validated."""
        groups: dict[str, dict[str, Any]] = {group: {} for group in GROUPS}
        for key, value in values.items():
            if key in META_KEYS:
                continue
            if key not in KEYS:
                raise DataError(f"unknown config key '{key}'", path=path, field=key)
            group, name = KEYS[key]
            groups[group][name] = tuple(value) if key in TUPLE_KEYS and isinstance(value, list) else value
        config = cls(
            name=str(values.get("name", DEFAULT_CONFIG)),
            **{group: GROUPS[group](**fields) for group, fields in groups.items()},
        )
        validate_config(config, path)
        return config

    def to_dict(self) -> dict[str, Any]:
        """The flat form (every key in file order, then ``name``; tuples as lists), as ``config.json`` holds it."""
        out: dict[str, Any] = {}
        for key, (group, name) in KEYS.items():
            value = getattr(getattr(self, group), name)
            out[key] = list(value) if isinstance(value, tuple) else value
        out["name"] = self.name
        return out

    def scoring(self, comparison: str = MetricOptions.comparison) -> MetricOptions:
        """The success test of this config's runs: ``success_radius`` with ``comparison``."""
        return MetricOptions(radius=self.episode.success_radius, comparison=comparison)

    def replace(self, **values: Any) -> AgentConfig:
        """A copy with the given flat keys changed (validated)."""
        return AgentConfig.from_dict({**self.to_dict(), **values})


DEFAULTS: dict[str, Any] = {key: value for key, value in AgentConfig().to_dict().items() if key != "name"}

CHOICES: dict[str, tuple[Any, ...]] = {
    "task_kind": ("asknav", "noroom"),
    "advisor": ("verbal_hard", "verbal_easy"),
    "verbal_hard_repeats": ("emit", "drop"),
    "verbal_easy_empty": ("drop", "keep"),
    "ended_agents": ("step", "freeze"),
    "reencode": ("changed", "all"),
    "first_goal": ("intent", "compat"),
    "mp_lookahead": ("copy", "compat"),
    "mp_ask_head": ("mlp", "lstm"),
    "ask_loss_on_probabilities": (False, True),
    "ask_rules": ("all", "rule_a_e", "rule_b_d"),
    "ask_baseline": ("teacher", "none", "first", "random"),
    "nav_feedback": ("sample", "argmax", "teacher"),
    "ask_feedback": ("teacher",),
}


def config_names() -> list[str]:
    """Names of the configs shipped in ``data_specs/configs``."""
    return sorted(p.stem for p in CONFIG_DIR.glob("*.json"))


def _read(path: Path) -> dict[str, Any]:
    value = read_json(path, "config file")
    if not isinstance(value, dict):
        raise DataError("a config must be a JSON object", path=path)
    return value


def config_path(name_or_file: str | Path) -> Path:
    """A shipped config name (``verbal_hard``) or a path to a JSON file."""
    text = str(name_or_file)
    candidate = Path(text)
    if candidate.suffix == ".json" or candidate.exists():
        return candidate
    path = CONFIG_DIR / f"{text}.json"
    if not path.exists():
        raise DataError(f"unknown config '{text}' (shipped: {', '.join(config_names())})", field="config")
    return path


def load_config(name_or_file: str | Path | None = None, overrides: dict[str, Any] | None = None) -> AgentConfig:
    """Resolve a config: spec defaults <- base chain <- file <- ``overrides`` (None values skipped)."""
    chain: list[tuple[Path, dict[str, Any]]] = []
    path: Path | None = config_path(name_or_file or DEFAULT_CONFIG)
    seen: set[Path] = set()
    while path is not None:
        if path.resolve() in seen:
            raise DataError("config 'base' chain loops", path=path, field="base")
        seen.add(path.resolve())
        values = _read(path)
        chain.append((path, values))
        base = values.get("base")
        path = config_path(base) if base else None
    merged: dict[str, Any] = {}
    for path, values in reversed(chain):
        for key, value in values.items():
            if key in META_KEYS:
                continue
            if key not in KEYS:
                raise DataError(f"unknown config key '{key}'", path=path, field=key)
            merged[key] = value
    for key, value in (overrides or {}).items():
        if value is not None:
            merged[key] = value
    merged["name"] = chain[0][0].stem
    return AgentConfig.from_dict(merged, chain[0][0])


def validate_config(config: AgentConfig, path: Path | None = None) -> None:
    """Check choices and the consistency rules the model and env rely on."""
    flat = config.to_dict()
    for key, options in CHOICES.items():
        if flat[key] not in options:
            raise DataError(f"'{flat[key]}' is not one of {', '.join(map(str, options))}", path=path, field=key)
    classes = config.model.nav_classes
    if FORWARD not in classes or END not in classes or IGNORE in classes:
        raise DataError("nav_classes must contain forward and <end> and not <ignore>", path=path, field="nav_classes")
    if len(set(classes)) != len(classes) or any(c not in range(FIRST_GOAL + 1) for c in classes):
        raise DataError("nav_classes must be distinct agent action indices", path=path, field="nav_classes")
    if START in classes and FIRST_GOAL in classes:
        raise DataError(
            "nav_classes holds either <start> (compat) or <first_goal> (intent)", path=path, field="nav_classes"
        )
    com_settings(config.com.spec)
    check_mp_tasks(config.mp.tasks)
    mix = config.mp.mix_original
    if not isinstance(mix, (int, float)) or isinstance(mix, bool) or not 0.0 <= mix < 1.0:
        raise DataError("must be a number in [0, 1)", path=path, field="mix_original")
    if mix and not config.mp.tasks:
        raise DataError(
            "mixing original tasks in needs a multi-priority config (mp_tasks)", path=path, field="mix_original"
        )
    if not isinstance(config.mp.mix_total, int) or config.mp.mix_total < 0:
        raise DataError("must be a non-negative integer", path=path, field="mix_total")
    for key in ("batch_size", "n_iters", "log_every", "save_every", "max_episode_length", "max_ask_budget"):
        if not isinstance(flat[key], int) or flat[key] <= 0:
            raise DataError("must be a positive integer", path=path, field=key)
