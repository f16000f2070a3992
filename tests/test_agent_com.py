"""The COM module: fixed matrix from build-com (never trained), decoder input in both passes, detection loss."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
import torch
from agent_world import TINY_CONFIG, make_tiny_root

from vnla_tools.agent.checkpoint import build_model, load_checkpoint
from vnla_tools.agent.com_module import ComModule, detection_scores, held_out_views
from vnla_tools.agent.config import com_settings, load_config
from vnla_tools.agent.evaluator import evaluate, run_config
from vnla_tools.agent.trainer import train
from vnla_tools.com import load_com
from vnla_tools.com.build import build_com_files
from vnla_tools.errors import DataError
from vnla_tools.io.connectivity import load_graphs
from vnla_tools.io.features import open_feature_store


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = make_tiny_root(tmp_path_factory.mktemp("com_world") / "root")
    for variant in ("com", "ro", "ws"):
        build_com_files(root, variant=variant)
    return root


def com_config(tmp_path, variant="com", **com):
    path = tmp_path / f"tiny_{variant}.json"
    path.write_text(json.dumps({**TINY_CONFIG, "com": {"variant": variant, "hidden_sizes": [12, 10], **com}}))
    return load_config(path)


@pytest.mark.parametrize("variant, size", [("com", 289), ("ro", 320), ("ws", 320)])
def test_matrix_is_a_fixed_buffer_equal_to_build_com_output(root, tmp_path, variant, size):
    config = com_config(tmp_path, variant)
    model = build_model(config, 20, 1, torch.device("cpu"), root)
    module = model.extra_module
    written, labels = load_com(root.com_dir / f"{variant}_pmi")
    raw = torch.load(root.com_dir / f"{variant}_pmi.pt", weights_only=True)
    assert isinstance(module, ComModule) and module.output_size == size == len(labels)
    assert torch.equal(module.matrix, written) and torch.equal(module.matrix, raw.float())
    assert not module.matrix.requires_grad
    params = {id(p) for p in model.parameters()}
    assert id(module.matrix) not in params
    assert not any(p.data_ptr() == module.matrix.data_ptr() for p in model.parameters())
    assert not any("matrix" in name for name in model.state_dict())  # non-persistent: rebuilt from the file
    # the decoder LSTM input grows by N: [nav emb, ask emb, feature, Output B]
    base = config.model.nav_embed_size + config.model.ask_embed_size + config.model.img_feature_size
    assert model.lstm.input_size == base + size


def test_output_b_is_output_a_times_matrix(root, tmp_path):
    module = build_model(com_config(tmp_path), 20, 1, torch.device("cpu"), root).extra_module.eval()
    feature = torch.randn(5, 16, generator=torch.Generator().manual_seed(0))
    a = module.detect(feature)
    assert ((a > 0) & (a < 1)).all()
    assert torch.allclose(module(feature), a @ module.matrix)
    mean = build_model(com_config(tmp_path, output="mean"), 20, 1, torch.device("cpu"), root).extra_module.eval()
    mean.load_state_dict(module.state_dict())
    assert torch.allclose(mean(feature), a @ module.matrix / module.output_size)


def test_training_changes_weights_but_never_the_matrix(root, tmp_path):
    config = com_config(tmp_path).replace(n_iters=2)
    run = tmp_path / "run"
    train(config, root, run, progress=False)
    state = load_checkpoint(run / "checkpoints" / "last.pt")
    assert not any("matrix" in k for k in state["model"])
    manifest = json.loads((run / "manifest.json").read_text())["com_matrix"]
    assert manifest["sha256"] == hashlib.sha256((root.com_dir / "com_pmi.pt").read_bytes()).hexdigest()
    assert manifest["shape"] == [289, 289]
    model = build_model(run_config(run), 20, 1, torch.device("cpu"), root)
    written, _ = load_com(root.com_dir / "com_pmi")
    assert torch.equal(model.extra_module.matrix, written)
    first = build_model(config, 20, config.training.seed, torch.device("cpu"), root).extra_module.detector[0].weight
    trained = state["model"]["extra_module.detector.0.weight"]
    assert not torch.equal(first, trained)  # the detection head is trained
    metrics, out = evaluate(root, run_config(run), split="test_unseen", seeds=[123], run_dir=run, progress=False)
    assert metrics["num"] > 0 and 0.0 <= metrics["success_rate"] <= 1.0
    detection = metrics["com_detection"]
    assert detection["views"] > 0 and 0.0 <= detection["accuracy"] <= 1.0 and detection["detection_loss"] == 0.0


def test_detection_loss_raises_held_out_accuracy(root, tmp_path):
    store = open_feature_store(root, dim=16)
    graphs = load_graphs(root)
    scans = sorted(graphs)
    matrix, labels = load_com(root.com_dir / "com_pmi")
    module = ComModule(16, matrix, labels, (32, 32), dropout=0.0, detection_loss=1.0)
    torch.manual_seed(0)
    for layer in module.detector:
        if isinstance(layer, torch.nn.Linear):
            torch.nn.init.normal_(layer.weight, std=0.3, generator=torch.Generator().manual_seed(layer.in_features))
    names, vps, views = held_out_views(graphs, scans[:3])
    held = held_out_views(graphs, scans[3:])
    before = detection_scores(module, store, *held)
    optim = torch.optim.Adam(module.parameters(), lr=0.01)
    rng = np.random.default_rng(0)
    features = torch.from_numpy(store.features(names, vps, views))
    in_view = store.labels_in_view(names, vps, views)
    for _ in range(60):
        pick = rng.choice(len(vps), size=256, replace=False)
        loss = module.detection_loss(features[pick], in_view[pick])
        optim.zero_grad()
        loss.backward()
        optim.step()
    after = detection_scores(module, store, *held)
    assert after["accuracy"] > before["accuracy"] + 0.2
    assert after["accuracy"] > 1 - after["positive_rate"] - 0.01  # at least the all-absent baseline
    assert after["auc"] > before["auc"]


def test_detection_loss_enters_the_training_loss(root, tmp_path):
    from vnla_tools.agent.data import AgentData
    from vnla_tools.agent.trainer import Trainer

    results = {}
    for coef in (0.0, 5.0):
        config = com_config(tmp_path, detection_loss=coef)
        data = AgentData(root, config)
        data.load_scans(["train"])
        trainer = Trainer(config, data, data.build_vocab(), torch.device("cpu"))
        results[coef] = trainer.step()
    extra = {c: r["loss"] - r["nav_loss"] - r["ask_loss"] for c, r in results.items()}
    assert extra[0.0] == pytest.approx(0.0, abs=1e-5)  # off: the loss is nav + ask only
    assert extra[5.0] > 0.1  # on: plus the weighted detection BCE


def test_com_settings_values():
    assert com_settings(None) is None
    assert com_settings("ro").variant == "ro"
    assert com_settings("some/where.pt").path == "some/where.pt"
    assert com_settings({"detection_loss": True}).detection_loss == 1.0
    assert com_settings({"pos_weight": 40}).pos_weight == 40.0
    assert com_settings("com").output == "sum" and com_settings({"output": "mean"}).output == "mean"
    for bad in (
        {"variant": "xx"},
        {"norm": "log"},
        {"colour": 1},
        {"hidden_sizes": [4]},
        {"detection_loss": -1},
        {"pos_weight": 0},
        {"output": "max"},
        3,
    ):
        with pytest.raises(DataError):
            com_settings(bad)


def test_missing_matrix_is_a_clear_error(tmp_path):
    from vnla_tools.io.dataroot import DataRoot

    config = com_config(tmp_path, "ro")
    with pytest.raises(DataError, match="COM matrix is missing; build it first with `vnla build-com --variant ro"):
        build_model(config, 20, 1, torch.device("cpu"), DataRoot(tmp_path))


def test_house_frustum_labels_contain_the_synthetic_labels_in_view(root):
    """Real-data labels (.house objects in the frustum, no wall test) ⊇ the synthetic store's (frustum + walls)."""
    from vnla_tools.agent.com_module import label_source
    from vnla_tools.agent.view_labels import HouseViewLabels

    graphs = load_graphs(root)
    names, vps, views = held_out_views(graphs, sorted(graphs)[:2])
    store = open_feature_store(root, dim=16)
    synthetic = store.labels_in_view(names, vps, views)
    frustum = HouseViewLabels(root, graphs).labels_in_view(names, vps, views)
    assert synthetic.any() and not (synthetic & ~frustum).any()
    assert frustum.sum() >= synthetic.sum()
    assert label_source(store, graphs) is store

    class NoLabels:  # a store of real features: labels come from the root's .house files
        def __init__(self, root):
            self.root = root

    assert isinstance(label_source(NoLabels(root), graphs), HouseViewLabels)
