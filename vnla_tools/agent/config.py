"""Agent configurations: spec defaults, JSON config files in ``data_specs/configs/`` and overrides.

A config file is a flat JSON object; an optional ``"base"`` key names another config whose
values it overrides. Every key a config may hold is in :data:`DEFAULTS` (the spec's
``verbal_hard`` values, model_training.md §1, with ``max_ask_budget`` 20 as in effect in the
original runs); unknown keys are a :class:`DataError`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import data_specs
from vnla_tools.agent.com_module import com_settings
from vnla_tools.agent.multipriority import check_mp_tasks
from vnla_tools.errors import DataError
from vnla_tools.nav.actions import END, FIRST_GOAL, FORWARD, IGNORE, START

CONFIG_DIR = Path(data_specs.__file__).parent / "configs"
DEFAULT_CONFIG = "cpu_default"

DEFAULTS: dict[str, Any] = {
    # data
    "task_kind": "asknav",  # asknav | noroom: which task files of the data root
    "no_room": 0,
    "max_input_length": 50,
    "min_word_count": 1,
    "split_by_spaces": True,
    # episode
    "max_episode_length": 25,
    "success_radius": 2.0,
    "query_ratio": 0.4,
    "max_ask_budget": 20,
    "n_subgoal_steps": 4,
    "advisor": "verbal_hard",  # verbal_hard | verbal_easy
    "verbal_hard_repeats": "emit",  # emit | drop (compat: repeated look up/down dropped)
    "verbal_easy_empty": "drop",  # drop | keep (compat: empty <ignore> phrases kept)
    "ended_agents": "step",  # step (original) | freeze
    "reencode": "changed",  # changed | all (original: after a request every row is re-encoded, fresh dropout masks)
    "first_goal": "intent",  # intent | compat (multi-priority <first_goal> handling, oracles.md §6)
    "mp_lookahead": "copy",  # copy | compat (the MP code: a look-ahead passing a goal switches the agent's subtask)
    "sem_single": "mean",  # evaluation time budget of a key with a single training trajectory
    # asking teacher
    "deviate_threshold": 8.0,
    "uncertain_threshold": 1.0,
    "unmoved_threshold": 9,
    "ask_rules": "all",  # all | rule_a_e | rule_b_d
    "ask_baseline": "teacher",  # training ask feedback: teacher (learned head) | none | first | random
    # model
    "word_embed_size": 256,
    "nav_embed_size": 32,
    "ask_embed_size": 32,
    "hidden_size": 512,
    "dropout_ratio": 0.5,
    "coverage_size": 10,
    "img_feature_size": 2048,
    "budget_embed_size": 16,
    "ask_hidden_size": 512,
    "backprop_softmax": 1,
    "backprop_ask_features": 0,
    "mp_ask_head": "mlp",  # mlp (VNLA) | lstm (the MP code's LSTM ask head, model_training.md §3)
    "ask_loss_on_probabilities": False,  # True: the MP code's ask loss, cross-entropy over softmax outputs
    "nav_classes": [0, 1, 2, 3, 4, 5],  # agent actions the nav head predicts; MP: append 8 (<first_goal>)
    "extra_input_size": 0,  # size of an extra decoder input vector per step (COM module hook)
    # training
    "seed": 1,
    "batch_size": 100,
    "n_iters": 100000,
    "log_every": 1000,
    "save_every": 1000,
    "lr": 1e-4,
    "weight_decay": 5e-4,
    "start_lr_decay": 5000,
    "decay_lr_every": 1000,
    "lr_decay_rate": 1.0,
    "nav_feedback": "sample",  # sample | argmax | teacher
    "ask_feedback": "teacher",
    "val_splits": ["val_seen", "val_unseen"],
    "val_max_tasks": 0,  # 0 = every validation task
    "init_from": None,  # warm start: a run folder or checkpoint whose weights start this run (agent/warm_start.py)
    "com": None,  # COM module settings (issue 7); None = off
    "mp_tasks": None,  # multi-priority task folder <root>/mp/<mp_tasks>/ (explicit, implicit, noroom, explicit_3, ...)
    "mix_original": 0.0,  # fraction of original episodes mixed into the MP training set (0 = off; MIX05 = 0.5)
    "mix_total": 0,  # size of the mixed training set (0 = the largest both task files can fill)
}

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
    try:
        value = json.loads(path.read_text())
    except FileNotFoundError:
        raise DataError("config file not found", path=path) from None
    except json.JSONDecodeError as exc:
        raise DataError(f"invalid JSON: {exc.msg}", path=path, line=exc.lineno, column=exc.colno) from None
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


def load_config(name_or_file: str | Path | None = None, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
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
    config = dict(DEFAULTS)
    for path, values in reversed(chain):
        for key, value in values.items():
            if key in ("base", "name", "description"):
                continue
            if key not in DEFAULTS:
                raise DataError(f"unknown config key '{key}'", path=path, field=key)
            config[key] = value
    for key, value in (overrides or {}).items():
        if value is not None:
            config[key] = value
    config["name"] = chain[0][0].stem
    validate_config(config, chain[0][0])
    return config


def validate_config(config: dict[str, Any], path: Path | None = None) -> None:
    """Check choices and the consistency rules the model and env rely on."""
    for key, options in CHOICES.items():
        if config[key] not in options:
            raise DataError(f"'{config[key]}' is not one of {', '.join(map(str, options))}", path=path, field=key)
    classes = config["nav_classes"]
    if FORWARD not in classes or END not in classes or IGNORE in classes:
        raise DataError("nav_classes must contain forward and <end> and not <ignore>", path=path, field="nav_classes")
    if len(set(classes)) != len(classes) or any(c not in range(FIRST_GOAL + 1) for c in classes):
        raise DataError("nav_classes must be distinct agent action indices", path=path, field="nav_classes")
    if START in classes and FIRST_GOAL in classes:
        raise DataError("nav_classes holds either <start> (compat) or <first_goal> (intent)", path=path, field="nav_classes")
    com_settings(config.get("com"))
    check_mp_tasks(config.get("mp_tasks"))
    mix = config["mix_original"]
    if not isinstance(mix, (int, float)) or isinstance(mix, bool) or not 0.0 <= mix < 1.0:
        raise DataError("must be a number in [0, 1)", path=path, field="mix_original")
    if mix and not config.get("mp_tasks"):
        raise DataError("mixing original tasks in needs a multi-priority config (mp_tasks)", path=path, field="mix_original")
    if not isinstance(config["mix_total"], int) or config["mix_total"] < 0:
        raise DataError("must be a non-negative integer", path=path, field="mix_total")
    for key in ("batch_size", "n_iters", "log_every", "save_every", "max_episode_length", "max_ask_budget"):
        if not isinstance(config[key], int) or config[key] <= 0:
            raise DataError("must be a positive integer", path=path, field=key)
