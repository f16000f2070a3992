"""Checkpoints written by the original VNLA ``train.py`` -> toolkit run folders (docs/from_original.md).

The original saves ``{model_state_dict, optim_state_dict, hparams (argparse.Namespace), iter,
best_metrics, data_idx, vocab}`` with ``torch.save``. It is read with torch's restricted
(``weights_only``) unpickler that admits only plain containers, tensors and
``argparse.Namespace``; a file that needs anything else is refused before any of it runs.

Every original tensor maps onto one toolkit tensor (:data:`WEIGHT_TABLE`, plus
:data:`OC_WEIGHT_TABLE` for the VNLA_OC fork's COM module); the original's
``encoder.encoder2decoder`` layer, whose output the original rollout discards, has no toolkit
counterpart and is carried along unused in the checkpoint (:data:`UNUSED_WEIGHTS`). The Adam
state follows the same table. Every hparam is mapped (:data:`HPARAM_MAP`), checked to hold the
one value the toolkit's model supports (:data:`HPARAM_FIXED`) or ignored with a reason
(:data:`HPARAM_IGNORED`).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

import torch

from vnla_tools import __version__
from vnla_tools.agent.com_module import build_com_module, com_manifest
from vnla_tools.agent.config import DEFAULTS, AgentConfig
from vnla_tools.agent.model import VNLAModel
from vnla_tools.agent.vocab import Vocab
from vnla_tools.errors import DataError
from vnla_tools.io.atomic import write_json
from vnla_tools.io.dataroot import DataRoot

KINDS = ("auto", "vnla", "oc", "mp")
CHECKPOINT_KEYS = ("model_state_dict", "optim_state_dict", "hparams", "iter", "best_metrics", "data_idx", "vocab")

# original name -> toolkit name (nn.LSTM/nn.GRU layer 0 -> the toolkit's LSTMCell/GRUCell: same gates, same layout)
WEIGHT_TABLE: tuple[tuple[str, str], ...] = (
    ("encoder.embedding.weight", "encoder.embedding.weight"),
    ("encoder.lstm.weight_ih_l0", "encoder.lstm.weight_ih_l0"),
    ("encoder.lstm.weight_hh_l0", "encoder.lstm.weight_hh_l0"),
    ("encoder.lstm.bias_ih_l0", "encoder.lstm.bias_ih_l0"),
    ("encoder.lstm.bias_hh_l0", "encoder.lstm.bias_hh_l0"),
    ("decoder.nav_embedding.weight", "nav_embedding.weight"),
    ("decoder.ask_embedding.weight", "ask_embedding.weight"),
    ("decoder.budget_embedding.weight", "budget_embedding.weight"),
    ("decoder.lstm.weight_ih_l0", "lstm.weight_ih"),
    ("decoder.lstm.weight_hh_l0", "lstm.weight_hh"),
    ("decoder.lstm.bias_ih_l0", "lstm.bias_ih"),
    ("decoder.lstm.bias_hh_l0", "lstm.bias_hh"),
    ("decoder.attention_layer.linear_in.weight", "attn_in.weight"),
    ("decoder.attention_layer.linear_out.weight", "attn_out.weight"),
    ("decoder.attention_layer.cov_rnn.weight_ih_l0", "cov_gru.weight_ih"),
    ("decoder.attention_layer.cov_rnn.weight_hh_l0", "cov_gru.weight_hh"),
    ("decoder.attention_layer.cov_rnn.bias_ih_l0", "cov_gru.bias_ih"),
    ("decoder.attention_layer.cov_rnn.bias_hh_l0", "cov_gru.bias_hh"),
    ("decoder.attention_layer.cov_linear.weight", "cov_proj.weight"),
    ("decoder.attention_layer.cov_linear.bias", "cov_proj.bias"),
    ("decoder.nav_predictor.weight", "nav_head.weight"),
    ("decoder.nav_predictor.bias", "nav_head.bias"),
    ("decoder.ask_predictor.0.weight", "ask_head.0.weight"),
    ("decoder.ask_predictor.0.bias", "ask_head.0.bias"),
    ("decoder.ask_predictor.3.weight", "ask_head.3.weight"),
    ("decoder.ask_predictor.3.bias", "ask_head.3.bias"),
)
UNUSED_WEIGHTS = ("encoder.encoder2decoder.weight", "encoder.encoder2decoder.bias")
# VNLA_OC: the COM module's detection head (Linear, ReLU, Dropout twice, Linear, Sigmoid) -> the toolkit's ComModule
OC_WEIGHT_TABLE: tuple[tuple[str, str], ...] = tuple(
    (f"decoder.object_detection.detection.{i}.{kind}", f"extra_module.detector.{i}.{kind}")
    for i in (0, 3, 6)
    for kind in ("weight", "bias")
)

# hparam -> toolkit config key (same meaning, same value)
HPARAM_MAP: dict[str, str] = {
    name: name
    for name in (
        "seed",
        "max_input_length",
        "batch_size",
        "max_episode_length",
        "word_embed_size",
        "nav_embed_size",
        "ask_embed_size",
        "hidden_size",
        "dropout_ratio",
        "nav_feedback",
        "ask_feedback",
        "lr",
        "weight_decay",
        "n_iters",
        "min_word_count",
        "split_by_spaces",
        "start_lr_decay",
        "lr_decay_rate",
        "decay_lr_every",
        "save_every",
        "log_every",
        "advisor",
        "deviate_threshold",
        "uncertain_threshold",
        "unmoved_threshold",
        "query_ratio",
        "max_ask_budget",
        "budget_embed_size",
        "backprop_ask_features",
        "backprop_softmax",
        "success_radius",
        "coverage_size",
        "n_subgoal_steps",
        "img_feature_size",
    )
}
# hparams whose only value the toolkit's model implements
HPARAM_FIXED: dict[str, Any] = {"bidirectional": False, "num_lstm_layers": 1, "num_ask_layers": 1}
HPARAM_IGNORED: dict[str, str] = {
    "data_dir": "the data root is given to each command (--data); its task kind is read from no_room",
    "img_features": "a path on the machine that trained; features come from the data root",
    "exp_dir": "a path on the machine that trained; the run folder is --out",
    "load_path": "a path on the machine that trained",
    "data_path": "a path on the machine that trained",
    "config_file": "the config's values are already in the hparams",
    "exp_name": "naming only",
    "model_prefix": "naming only",
    "device_id": "device choice (--device of each command)",
    "subgoal_vocab": "the checkpoint's own vocabulary (subgoal words included) becomes vocab.txt",
    "external_main_vocab": "the checkpoint's own vocabulary becomes vocab.txt",
    "reg_feedback": "not read by the verbal agent",
    "reg_embed_size": "not read by the verbal agent",
    "eval_only": "evaluation mode of train.py; `vnla evaluate` is the toolkit's",
    "multi_seed_eval": "`vnla evaluate --seeds 5` runs the same five seeds",
    "teacher_interpret": "an evaluation-time flag; the toolkit evaluates without it, as the original does by default",
    "no_ask": "an evaluation-time flag; `vnla evaluate --ask-policy none`",
    "bidrectional": "the flag's misspelt name, never read (the model reads bidirectional)",
    "action_embed_size": "not read by the model (nav_embed_size is)",
}
# training baselines of the original flags -> ask_baseline
ASK_BASELINE_FLAGS = {"random_ask": "random", "ask_first": "first"}


def _restricted_load(path: Path) -> dict[str, Any]:
    """torch.load with the weights-only unpickler admitting ``argparse.Namespace`` besides tensors and containers."""
    try:
        with torch.serialization.safe_globals([argparse.Namespace]):
            value = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise DataError("checkpoint not found", path=path) from None
    except Exception as exc:  # refused global, torn file, not a torch file
        text = str(exc)
        found = re.search(r"Unsupported global: GLOBAL ([\w.]+)", text) or re.search(r"GLOBAL ([\w.]+)", text)
        if found:
            raise DataError(
                f"refused: the checkpoint's pickle references '{found.group(1)}' (allowed: tensors, plain containers, argparse.Namespace)",
                path=path,
            ) from None
        raise DataError(
            f"unreadable checkpoint ({type(exc).__name__}: {text.splitlines()[0] if text else ''})", path=path
        ) from None
    if not isinstance(value, dict) or not set(CHECKPOINT_KEYS) <= set(value):
        keys = sorted(value) if isinstance(value, dict) else type(value).__name__
        raise DataError(
            f"not a VNLA train.py checkpoint (needs keys {', '.join(CHECKPOINT_KEYS)}; found {keys})", path=path
        )
    if not isinstance(value["hparams"], argparse.Namespace):
        raise DataError("hparams is not an argparse.Namespace", path=path, field="hparams")
    return value


def detect_kind(state: dict[str, torch.Tensor]) -> str:
    """``mp`` (7-class navigation head), ``oc`` (a COM module's tensors) or ``vnla``."""
    nav = state.get("decoder.nav_predictor.weight")
    if nav is not None and nav.shape[0] == 7:
        return "mp"
    if any(re.search(r"com|detect|cooc", name, re.IGNORECASE) for name in state):
        return "oc"
    return "vnla"


def config_from_hparams(
    hparams: argparse.Namespace, path: Path, com_matrix: Path | None = None
) -> tuple[AgentConfig, dict[str, Any]]:
    """(toolkit config, mapping record) from the original hparams; an unsupported value is a DataError.

    ``com_matrix`` (VNLA_OC): the co-occurrence matrix file the run was trained with.
    """
    values = vars(hparams)
    config: dict[str, Any] = dict(DEFAULTS)
    mapped: dict[str, str] = {}
    for name, value in values.items():
        if name in HPARAM_MAP:
            config[HPARAM_MAP[name]] = value
            mapped[name] = HPARAM_MAP[name]
        elif name in HPARAM_FIXED:
            if value != HPARAM_FIXED[name]:
                raise DataError(
                    f"the toolkit's model supports only {name} = {HPARAM_FIXED[name]!r}, not {value!r}",
                    path=path,
                    field=f"hparams.{name}",
                )
            mapped[name] = f"checked: {HPARAM_FIXED[name]!r}"
        elif name == "no_room":
            config["task_kind"] = "noroom" if value else "asknav"
            config["no_room"] = int(bool(value))
            mapped[name] = "task_kind, no_room"
        elif name in ("rule_a_e", "rule_b_d"):
            if value:
                config["ask_rules"] = name
            mapped[name] = "ask_rules"
        elif name in ASK_BASELINE_FLAGS:
            if value:
                config["ask_baseline"] = ASK_BASELINE_FLAGS[name]
            mapped[name] = "ask_baseline"
        elif name == "num_detection_layers" and com_matrix is not None:
            if value != 2:
                raise DataError(
                    f"the toolkit's COM module has 2 detection layers, not {value!r}",
                    path=path,
                    field=f"hparams.{name}",
                )
            mapped[name] = "checked: 2 (com.hidden_sizes)"
        elif name == "teacher_ask":
            if value:
                raise DataError(
                    "training with teacher_ask (asks by the teacher, no ask loss) has no toolkit counterpart",
                    path=path,
                    field="hparams.teacher_ask",
                )
            mapped[name] = "checked: 0"
        elif name not in HPARAM_IGNORED:
            raise DataError(
                f"unknown hparam '{name}' (not in the original flags or configs)", path=path, field=f"hparams.{name}"
            )
    missing = sorted(set(HPARAM_MAP) - set(values) - {"backprop_softmax", "img_feature_size", "max_ask_budget"})
    if missing:
        raise DataError(f"hparams lack {', '.join(missing)}", path=path, field="hparams")
    config["ask_hidden_size"] = config["hidden_size"]  # num_ask_layers 1: one hidden layer of hidden_size
    config["split_by_spaces"] = bool(config["split_by_spaces"])
    # the original code's own phrase behaviour (docs/reference/oracles.md §2)
    config["verbal_hard_repeats"] = "drop"
    config["verbal_easy_empty"] = "keep"
    config["reencode"] = "all"
    if com_matrix is not None:
        feat = int(config["img_feature_size"])
        config["com"] = {"path": str(Path(com_matrix).resolve()), "hidden_sizes": [feat // 2, feat // 4]}
    config["name"] = "imported"
    typed = AgentConfig.from_dict(config, path)
    record = {
        "mapped": mapped,
        "ignored": {k: HPARAM_IGNORED[k] for k in values if k in HPARAM_IGNORED},
        "derived": {
            "ask_hidden_size": "= hidden_size (num_ask_layers 1)",
            "verbal_hard_repeats": "drop (the original code's phrases)",
            "verbal_easy_empty": "keep (the original code's phrases)",
            "reencode": "all (the original re-encodes every row after a request)",
            **(
                {"com": "the matrix file given; detection head D/2, D/4 as VNLA_OC builds it"}
                if com_matrix is not None
                else {}
            ),
        },
    }
    return typed, record


def weight_table(kind: str) -> tuple[tuple[str, str], ...]:
    """The original -> toolkit tensor names of a checkpoint kind (``vnla`` or ``oc``)."""
    return WEIGHT_TABLE + (OC_WEIGHT_TABLE if kind == "oc" else ())


def map_weights(
    state: dict[str, torch.Tensor], model: VNLAModel, path: Path, kind: str = "vnla"
) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """(toolkit state dict, unused original tensors); every missing, extra or mis-shaped tensor listed in one DataError."""
    target = model.state_dict()
    table = weight_table(kind)
    problems = []
    out: dict[str, torch.Tensor] = {}
    for original, toolkit in table:
        if original not in state:
            problems.append(f"missing {original}")
            continue
        tensor = state[original]
        want = tuple(target[toolkit].shape)
        if not isinstance(tensor, torch.Tensor) or tuple(tensor.shape) != want:
            shape = tuple(tensor.shape) if isinstance(tensor, torch.Tensor) else type(tensor).__name__
            problems.append(f"{original} has shape {shape}, expected {want}")
            continue
        out[toolkit] = tensor.detach().clone().to(target[toolkit].dtype)
    known = {o for o, _ in table} | set(UNUSED_WEIGHTS)
    problems.extend(f"unexpected {name}" for name in state if name not in known)
    if problems:
        raise DataError(
            "model_state_dict does not match VNLA's model: " + "; ".join(problems), path=path, field="model_state_dict"
        )
    unused = {name: state[name].detach().clone() for name in UNUSED_WEIGHTS if name in state}
    return out, unused


def map_optimizer(
    optim: dict[str, Any], state: dict[str, torch.Tensor], model: VNLAModel, path: Path, kind: str = "vnla"
) -> dict[str, Any]:
    """The original Adam state re-indexed onto the toolkit's parameter order (unused layer's state dropped)."""
    names = list(state)  # the original's parameters in registration order = its optimizer indices
    toolkit_index = {name: i for i, (name, _) in enumerate(model.named_parameters())}
    to_toolkit = dict(weight_table(kind))
    groups = optim.get("param_groups")
    if not isinstance(groups, list) or len(groups) != 1 or not isinstance(optim.get("state"), dict):
        raise DataError("optim_state_dict is not a one-group Adam state", path=path, field="optim_state_dict")
    per_param: dict[int, Any] = {}
    for index, entry in optim["state"].items():
        if not isinstance(index, int) or not 0 <= index < len(names):
            raise DataError(
                f"optimizer state for parameter {index!r}, model has {len(names)}", path=path, field="optim_state_dict"
            )
        name = names[index]
        if name in UNUSED_WEIGHTS:
            continue
        per_param[toolkit_index[to_toolkit[name]]] = entry
    group = dict(groups[0])
    group["params"] = list(range(len(toolkit_index)))
    return {"state": dict(sorted(per_param.items())), "param_groups": [group]}


def _check_vocab(vocab: Vocab, root: DataRoot, config: AgentConfig, path: Path) -> None:
    """The checkpoint's vocabulary must begin with the data root's train vocabulary, word for word."""
    train = root.path / config.data.task_kind / "train_vocab.txt"
    if not train.exists():
        return
    words = [w for w in train.read_text().split("\n") if w]
    for n, word in enumerate(words):
        if n >= len(vocab) or vocab.tokens[n] != word:
            have = vocab.tokens[n] if n < len(vocab) else "nothing"
            raise DataError(
                f"the checkpoint's vocabulary has '{have}' at line {n + 1}, {train} has '{word}'",
                path=path,
                field="vocab",
            )


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def checkpoint_role(path: Path) -> str | None:
    """The toolkit checkpoint name a ``train.py`` file name implies (``*_val_seen.ckpt`` -> ``best_val_seen``)."""
    stem = path.name[: -len(".ckpt")] if path.name.endswith(".ckpt") else path.stem
    for suffix, role in (
        ("_val_seen", "best_val_seen"),
        ("_val_unseen", "best_val_unseen"),
        ("_combined", "best_combined"),
    ):
        if stem.endswith(suffix):
            return role
    return None


def import_checkpoint(
    path: Path, out: Path, kind: str = "auto", root: DataRoot | None = None, com_matrix: Path | None = None
) -> dict[str, Any]:
    """Import an original ``train.py`` checkpoint into run folder ``out``; returns its manifest.

    Writes ``config.json``, ``vocab.txt``, ``checkpoints/last.pt`` (and ``best_<split>.pt`` named
    after the source file) and ``manifest.json``, all or nothing. With ``root`` the vocabulary is
    checked against the data root's ``train_vocab.txt`` (the original's encoding reads it).
    A VNLA_OC checkpoint needs ``com_matrix``, the co-occurrence matrix file it was trained with
    (the original keeps the matrix outside the checkpoint).
    """
    path, out = Path(path), Path(out)
    if kind not in KINDS:
        raise DataError(f"unknown kind '{kind}' (expected {', '.join(KINDS)})", field="kind")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise DataError("output folder exists and is not empty", path=out)
    raw = _restricted_load(path)
    state = raw["model_state_dict"]
    if not isinstance(state, dict):
        raise DataError("model_state_dict is not a dict", path=path, field="model_state_dict")
    found = detect_kind(state)
    kind = found if kind == "auto" else kind
    if kind == "mp":
        raise DataError(
            "--kind mp: importing VNLA_MP checkpoints (7-class navigation head with <start>, LSTM ask head) onto the "
            "seed-compatible multi-priority agent (mp_ask_head: lstm) is not implemented yet: its tensor table is missing",
            path=path,
        )
    if found != kind:
        raise DataError(
            f"the checkpoint's tensors are those of a {found} checkpoint, not of --kind {kind}", path=path, field="kind"
        )
    if kind == "oc" and com_matrix is None:
        raise DataError(
            "a VNLA_OC checkpoint needs the co-occurrence matrix it was trained with (--com FILE, e.g. matrix.pt)",
            path=path,
            field="com",
        )
    if kind == "vnla" and com_matrix is not None:
        raise DataError("--com is for VNLA_OC checkpoints; this is a VNLA one", path=path, field="com")
    config, record = config_from_hparams(raw["hparams"], path, com_matrix if kind == "oc" else None)
    vocab_tokens = raw["vocab"]
    if not isinstance(vocab_tokens, list) or not all(isinstance(t, str) for t in vocab_tokens):
        raise DataError("vocab is not a list of words", path=path, field="vocab")
    vocab = Vocab(vocab_tokens)
    if root is not None:
        _check_vocab(vocab, root, config, path)
    model = VNLAModel(
        config,
        len(vocab),
        build_com_module(config.com.settings, config.model.img_feature_size, config.model.dropout_ratio, root),
    )
    weights, unused = map_weights(state, model, path, kind)
    model.load_state_dict(weights)
    optimizer = map_optimizer(raw["optim_state_dict"], state, model, path, kind)
    torch.optim.Adam(
        model.parameters(), lr=config.training.lr, weight_decay=config.training.weight_decay
    ).load_state_dict(optimizer)
    iteration = raw["iter"]
    if not isinstance(iteration, int) or iteration < 0:
        raise DataError("iter is not a non-negative integer", path=path, field="iter")
    best = {k: float(v) for k, v in dict(raw["best_metrics"]).items()}
    sha = _sha256(path)
    manifest = {
        "imported_from": {
            "path": str(path),
            "sha256": sha,
            "kind": kind,
            "iteration": iteration,
            "data_idx": raw["data_idx"],
            "best_metrics": best,
        },
        "hparams": {
            k: v if isinstance(v, (int, float, str, bool, type(None))) else repr(v)
            for k, v in vars(raw["hparams"]).items()
        },
        "hparam_mapping": record,
        "weights": [{"original": o, "toolkit": t, "shape": list(weights[t].shape)} for o, t in weight_table(kind)],
        "unused_weights": {
            name: {"shape": list(t.shape), "why": "the original rollout discards the encoder's final state"}
            for name, t in unused.items()
        },
        "seed": config.training.seed,
        "tool_version": __version__,
    }
    if root is not None:
        manifest["data"] = {"data_root": str(root.path)}
    manifest.update(com_manifest(model))
    ckpt = {
        "model": weights,
        "optimizer": optimizer,
        "iteration": iteration,
        "best": best,
        "config": config.to_dict(),
        "vocab": vocab.tokens,
        "version": __version__,
        "manifest": manifest,
        "original_unused": unused,
    }
    _write_run(out, config, vocab, ckpt, manifest, checkpoint_role(path))
    return manifest


def _write_run(
    out: Path, config: AgentConfig, vocab: Vocab, ckpt: dict[str, Any], manifest: dict[str, Any], role: str | None
) -> None:
    """Build the run folder beside ``out`` and rename it into place (no half-written folder)."""
    from vnla_tools.agent.checkpoint import save_checkpoint
    from vnla_tools.agent.vocab import write_vocab

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o777 & ~mask)  # mkdtemp makes 0700; the run folder gets the usual permissions
        write_json(tmp / "config.json", config.to_dict())
        write_vocab(vocab, tmp / "vocab.txt")
        write_json(tmp / "manifest.json", manifest)
        save_checkpoint(ckpt, tmp / "checkpoints" / "last.pt")
        if role is not None:
            save_checkpoint(ckpt, tmp / "checkpoints" / f"{role}.pt")
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
