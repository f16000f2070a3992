"""The GPU-path options on CPU: device feature table equivalence, bf16 autocast, compile fallback, checks."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from agent_world import make_tiny_root, write_tiny_config

from vnla_tools.agent.accel import AccelOptions, CompiledOrEager, DeviceFeatures, compile_decoder, device_features
from vnla_tools.agent.config import load_config
from vnla_tools.agent.data import AgentData
from vnla_tools.agent.trainer import Trainer, train
from vnla_tools.errors import DataError


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("accel")
    root = make_tiny_root(folder / "world")
    config_file = write_tiny_config(folder)
    return root, load_config(config_file)


def _trainer(root, config, accel=None) -> Trainer:
    data = AgentData(root, config)
    data.load_scans(["train"])
    return Trainer(config, data, data.build_vocab(), torch.device("cpu"), accel=accel)


def _flat(trainer: Trainer) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in trainer.model.parameters()])


def test_device_table_serves_the_same_features_and_training(tiny):
    root, config = tiny
    host = _trainer(root, config)
    assert device_features(host.features, host.data.tables, torch.device("cpu"), AccelOptions()) is host.features
    table = DeviceFeatures(host.features, host.data.tables, torch.device("cpu"))
    rng = np.random.default_rng(0)
    rows = rng.integers(0, len(host.data.tables.local_ix), 50)
    views = rng.integers(0, 36, 50)
    assert torch.equal(table.tensor_at(rows, views), torch.from_numpy(host.features.features_at(rows, views)))
    other = _trainer(root, config)
    other.features = DeviceFeatures(other.features, other.data.tables, torch.device("cpu"))
    for _ in range(2):
        a, b = host.step(), other.step()
        assert a == b
    assert torch.equal(_flat(host), _flat(other))


def test_bf16_autocast_trains_and_differs_only_slightly(tiny):
    root, config = tiny
    fp32, bf16 = _trainer(root, config), _trainer(root, config, AccelOptions(precision="bf16"))
    start = _flat(fp32).clone()
    a, b = fp32.step(), bf16.step()
    assert np.isfinite(b["loss"]) and abs(a["loss"] - b["loss"]) < 0.05 * abs(a["loss"])
    moved32, moved16 = _flat(fp32) - start, _flat(bf16) - start
    assert not torch.equal(moved32, moved16)
    assert torch.nn.functional.cosine_similarity(moved32, moved16, dim=0) > 0.9


def test_precision_and_compile_options_are_checked_and_recorded(tiny, tmp_path):
    root, config = tiny
    with pytest.raises(DataError, match="fp16 autocast needs a CUDA device"):
        _trainer(root, config, AccelOptions(precision="fp16"))
    with pytest.raises(DataError, match="precision must be one of"):
        AccelOptions(precision="int8").check(torch.device("cpu"))
    summary = train(
        config.replace(n_iters=1), root, tmp_path / "run", progress=False, accel=AccelOptions(precision="bf16")
    )
    manifest = json.loads((summary.run_dir / "manifest.json").read_text())
    assert manifest["accel"]["precision"] == "bf16"
    plain = train(config.replace(n_iters=1), root, tmp_path / "plain", progress=False)
    assert "accel" not in json.loads((plain.run_dir / "manifest.json").read_text())


def test_compiled_call_failure_falls_back_to_eager_once(capsys):
    calls = []

    def broken(x):
        calls.append("compiled")
        raise RuntimeError("no compiler\nmore")

    wrapper = CompiledOrEager(broken, lambda x: x + 1, "f")
    assert wrapper(1) == 2 and wrapper(2) == 3
    assert calls == ["compiled"] and wrapper.failed == "RuntimeError: no compiler"
    assert capsys.readouterr().err.count("running it eagerly") == 1
    ok = CompiledOrEager(lambda x: x * 10, lambda x: x + 1, "g")
    assert ok(2) == 20 and ok.failed is None


def test_compile_with_a_failing_backend_trains_like_eager(tiny):
    root, config = tiny

    def failing_backend(graph, example_inputs):
        raise RuntimeError("backend unavailable")

    eager = _trainer(root, config)
    compiled = _trainer(root, config)
    torch._dynamo.reset()
    wrapper = compile_decoder(compiled.model, backend=failing_backend)
    a, b = eager.step(), compiled.step()
    assert wrapper.failed is not None
    assert a == b and torch.equal(_flat(eager), _flat(compiled))
