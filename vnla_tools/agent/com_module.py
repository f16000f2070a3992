"""The COM module (docs/reference/model_training.md §5): object detection head and a fixed co-occurrence matrix.

The raw image feature f [B, D] passes through Linear(D→1024) → ReLU → dropout → Linear(1024→512)
→ ReLU → dropout → Linear(512→N) → sigmoid = **Output A** (one "object seen" score per COM item);
**Output B** = A · M with M the fixed N×N matrix written by ``vnla build-com``. The model appends B
to the decoder LSTM input in both decoding passes (``VNLAModel.extra_module``). With ``com.output:
mean`` B is A · M / N: a PMI matrix in [0, 1] makes the sum 8-70 per entry at the start (A = 0.5,
the embedded world), tens of times an image feature's scale, which swamps the LSTM input; the
CPU presets use the mean.

M is never trained: it is a *non-persistent buffer* — it follows ``.to(device)``, is not a
parameter (so no optimizer sees it) and is **not in the checkpoint's state dict**; it is re-read
from the data root's COM file every time the model is built, as in the original code. The file's
SHA-256 is kept in :attr:`ComModule.matrix_sha256` and in a run's ``manifest.json``
(``com_matrix``, :func:`com_manifest`) so a rebuilt matrix can be told apart.

Beyond the dissertation (whose Output A is unconstrained): ``com.detection_loss`` > 0 adds, at
every training step, ``coefficient · BCE(A_objects, labels in view)`` where the labels come from
the synthetic feature store (``labels_in_view``) or, on real data, from the ``.house`` objects in
the view frustum (:mod:`vnla_tools.agent.view_labels`). :func:`detection_scores` measures how
well A predicts the labels in view on held-out views.

Config value ``com``: None (off), a variant name (``"com"``/``"ro"``/``"ws"``), a path to a COM
prefix or ``.pt`` file, or a dict with keys of :data:`COM_DEFAULTS`.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from vnla_tools.agent.config import ComSettings
from vnla_tools.agent.model import SeededDropout
from vnla_tools.agent.view_labels import HouseViewLabels
from vnla_tools.com import load_com
from vnla_tools.errors import DataError
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.features import SyntheticFeatureStore
from vnla_tools.io.labels import accepted_objects


def _file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _pt_file(source: Path) -> Path:
    return source if source.suffix == ".pt" else source.with_name(source.name + ".pt")


class ComModule(nn.Module):
    """Detection head (Output A) and fixed COM (Output B = A · M); see module docstring."""

    matrix: torch.Tensor  # buffers
    object_ids: torch.Tensor
    object_columns: torch.Tensor

    def __init__(
        self,
        feature_size: int,
        matrix: torch.Tensor,
        labels: Sequence[str],
        hidden_sizes: Sequence[int] = (1024, 512),
        dropout: float = 0.5,
        detection_loss: float = 0.0,
        matrix_sha256: str = "",
        matrix_file: str = "",
        pos_weight: float = 1.0,
        output: str = "sum",
    ) -> None:
        super().__init__()
        n = int(matrix.shape[0])
        if matrix.ndim != 2 or matrix.shape[1] != n or len(labels) != n:
            raise DataError(
                f"COM matrix {tuple(matrix.shape)} with {len(labels)} labels is not N x N with N labels", field="com"
            )
        h1, h2 = hidden_sizes
        self.detector = nn.Sequential(
            nn.Linear(feature_size, h1),
            nn.ReLU(),
            SeededDropout(dropout),
            nn.Linear(h1, h2),
            nn.ReLU(),
            SeededDropout(dropout),
            nn.Linear(h2, n),
        )
        self.register_buffer("matrix", matrix.detach().to(torch.float32).clone(), persistent=False)
        self.labels = list(labels)
        self.output_size = n
        self.detection_coefficient = float(detection_loss)
        self.pos_weight = float(pos_weight)
        self.output_divisor = float(n) if output == "mean" else 1.0
        self.matrix_sha256 = matrix_sha256
        self.matrix_file = matrix_file
        self._labels: Any = None  # labels-in-view source, found on the first detection-loss step
        objects = {name: k for k, name in enumerate(accepted_objects())}
        pairs = [(objects[name], col) for col, name in enumerate(self.labels) if name in objects]
        self.register_buffer("object_ids", torch.tensor([p[0] for p in pairs], dtype=torch.long), persistent=False)
        self.register_buffer("object_columns", torch.tensor([p[1] for p in pairs], dtype=torch.long), persistent=False)

    def detect_logits(self, feature: torch.Tensor) -> torch.Tensor:
        """Pre-sigmoid Output A [B, N]."""
        return self.detector(feature)

    def detect(self, feature: torch.Tensor) -> torch.Tensor:
        """Output A: per-item "seen" scores in (0, 1), [B, N]."""
        return torch.sigmoid(self.detect_logits(feature))

    def forward(self, feature: torch.Tensor) -> torch.Tensor:
        """Output B = A · M, [B, N] (the decoder's extra input); divided by N with ``output: mean``."""
        product = self.detect(feature) @ self.matrix
        return product if self.output_divisor == 1.0 else product / self.output_divisor

    def detection_loss(self, feature: torch.Tensor, in_view: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Coefficient · mean BCE (present entries weighted by ``pos_weight``) of Output A's object items against ``in_view`` bool [B, 289]."""
        logits = self.detect_logits(feature)[:, self.object_columns]
        target = torch.as_tensor(np.asarray(in_view), device=logits.device)[:, self.object_ids].to(logits.dtype)
        weight = torch.full((), self.pos_weight, device=logits.device, dtype=logits.dtype)
        return self.detection_coefficient * F.binary_cross_entropy_with_logits(logits, target, pos_weight=weight)

    def auxiliary_loss(self, batch: Any, feature: torch.Tensor) -> torch.Tensor | None:
        """The rollout's per-step extra loss: detection BCE on the batch's current views (None when off)."""
        if self.detection_coefficient <= 0:
            return None
        if self._labels is None:
            store = getattr(
                batch.features_store, "store", batch.features_store
            )  # AgentData's dense table wraps the store
            self._labels = label_source(store, batch.sim.tables.graphs)
        in_view = self._labels.labels_in_view(batch.scans, batch.sim.viewpoint_ix, batch.sim.view_index)
        return self.detection_loss(feature, in_view)


def label_source(store: Any, graphs: dict) -> Any:
    """Where labels in view come from: a synthetic feature store itself, else the root's ``.house``
    objects in the view frustum (:class:`~vnla_tools.agent.view_labels.HouseViewLabels`, real data)."""
    if isinstance(store, SyntheticFeatureStore):
        return store
    root = getattr(store, "root", None)
    if root is None:
        raise DataError(
            "labels in view need a synthetic feature store or a data root with .house files", field="com.detection_loss"
        )
    return HouseViewLabels(root, graphs)


def build_com_module(
    settings: ComSettings | None, img_feature_size: int, dropout_ratio: float, root: DataRoot | None
) -> ComModule | None:
    """The COM module of a config's ``com`` settings (None when off), its matrix read from ``root``."""
    if settings is None:
        return None
    source = settings.source(root)
    pt = source if source.suffix == ".pt" else Path(f"{source}.pt")
    if not pt.is_file():
        hint = (
            f"`vnla build-com --variant {settings.variant} --norm {settings.norm}"
            + (f" --data {root.path}" if root is not None else "")
            + (f" --out {pt.with_suffix('')}`" if settings.path is not None else "`")
        )
        raise DataError(f"the config's COM matrix is missing; build it first with {hint}", path=pt, field="com")
    matrix, labels = load_com(source)
    return ComModule(
        img_feature_size,
        matrix,
        labels,
        settings.hidden_sizes,
        dropout_ratio,
        settings.detection_loss,
        _file_sha256(_pt_file(source)),
        str(_pt_file(source)),
        settings.pos_weight,
        settings.output,
    )


def com_manifest(model: nn.Module) -> dict[str, Any]:
    """``{"com_matrix": {file, sha256, shape}}`` for a model with a COM module (``{}`` without), for run manifests."""
    module = getattr(model, "extra_module", None)
    if not isinstance(module, ComModule):
        return {}
    return {
        "com_matrix": {"file": module.matrix_file, "sha256": module.matrix_sha256, "shape": list(module.matrix.shape)}
    }


def detection_scores(
    module: ComModule,
    store: Any,
    scans: Sequence[str],
    viewpoint_ix: np.ndarray,
    view_index: np.ndarray,
    batch_size: int = 2048,
    threshold: float = 0.5,
    labels: Any = None,
) -> dict[str, float]:
    """How well Output A (object items, eval mode) predicts the labels in the given views.

    ``labels`` gives labels in view (default: ``store``; see :func:`label_source`).
    ``accuracy``: share of (view, label) entries with ``A > threshold`` equal to "in view";
    ``positive_rate`` the share of true entries, so ``1 - positive_rate`` is the all-absent
    baseline; ``precision``, ``recall``, ``f1`` over the positive class; ``auc``: probability
    that a random present label scores above a random absent one (ties count half).
    """
    was_training = module.training
    module.eval()
    device = module.matrix.device
    scores, truths = [], []
    with torch.no_grad():
        for lo in range(0, len(viewpoint_ix), batch_size):
            sl = slice(lo, lo + batch_size)
            feat = torch.from_numpy(store.features(list(scans[sl]), viewpoint_ix[sl], view_index[sl])).to(device)
            a = module.detect(feat)[:, module.object_columns].cpu().numpy()
            truth = np.asarray(
                (labels if labels is not None else store).labels_in_view(
                    list(scans[sl]), viewpoint_ix[sl], view_index[sl]
                )
            )
            scores.append(a)
            truths.append(truth[:, module.object_ids.cpu().numpy()])
    module.train(was_training)
    a = np.concatenate(scores).ravel()
    t = np.concatenate(truths).ravel().astype(bool)
    pred = a > threshold
    tp = float((pred & t).sum())
    precision = tp / max(float(pred.sum()), 1.0)
    recall = tp / max(float(t.sum()), 1.0)
    return {
        "views": int(len(viewpoint_ix)),
        "accuracy": float((pred == t).mean()),
        "positive_rate": float(t.mean()),
        "precision": precision,
        "recall": recall,
        "f1": 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0,
        "auc": _auc(a, t),
        "threshold": threshold,
    }


def _auc(score: np.ndarray, truth: np.ndarray) -> float:
    """Mann-Whitney AUC with average ranks for ties (NaN when one class is empty)."""
    n_pos, n_neg = int(truth.sum()), int((~truth).sum())
    if not n_pos or not n_neg:
        return float("nan")
    order = np.argsort(score, kind="stable")
    sorted_scores = score[order]
    ranks = np.empty(len(score), dtype=np.float64)
    _, first, counts = np.unique(sorted_scores, return_index=True, return_counts=True)
    avg = first + (counts - 1) / 2.0 + 1.0
    ranks[order] = np.repeat(avg, counts)
    return float((ranks[truth].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


def held_out_views(graphs: dict, scans: Sequence[str]) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Every (viewpoint, view 0..35) of ``scans``: the views :func:`detection_scores` uses."""
    names, vps, views = [], [], []
    for scan in scans:
        n = len(graphs[scan].ids)
        names.extend([scan] * (n * 36))
        vps.append(np.repeat(np.arange(n), 36))
        views.append(np.tile(np.arange(36), n))
    return names, np.concatenate(vps), np.concatenate(views)


def detection_report(model: nn.Module | None, data: Any, scans: Iterable[str]) -> dict[str, Any]:
    """``{"com_detection": detection_scores(...)}`` over every view of ``scans`` for a model with a COM
    module (``{}`` without one; an ``error`` entry when the store has no labels, e.g. real features)."""
    module = getattr(model, "extra_module", None)
    if not isinstance(module, ComModule):
        return {}
    store = getattr(data.features, "store", data.features)  # AgentData's dense table wraps the store
    try:
        labels = label_source(store, data.graphs)
        scores = detection_scores(module, store, *held_out_views(data.graphs, sorted(scans)), labels=labels)
    except DataError as exc:
        return {"com_detection": {"error": exc.message}}
    scores["scans"] = len(set(scans))
    scores["detection_loss"] = module.detection_coefficient
    return {"com_detection": scores}
