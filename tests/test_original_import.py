"""Parity with the original VNLA code on its reference run (``../shared/golden/original_vnla``).

An original checkpoint is imported; its evaluation with asks off must walk the original's
trajectories, its decoder must give the original's per-step logits from the same inputs, and
``vnla score`` of the original's results files must give what the original printed. The data
root (with the 478 MB fabricated feature TSV) is built once into the pytest cache.
"""

from __future__ import annotations

import argparse
import gzip
import hashlib
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from original_helpers import CHECKPOINT

from vnla_tools.agent.checkpoint import load_checkpoint, save_checkpoint
from vnla_tools.agent.data import AgentData
from vnla_tools.agent.env import EnvSettings, EpisodeBatch
from vnla_tools.agent.evaluator import DEFAULT_SEEDS, evaluate, run_config
from vnla_tools.agent.model import VNLAModel
from vnla_tools.agent.original_checkpoint import WEIGHT_TABLE, import_checkpoint
from vnla_tools.agent.original_results import score_results
from vnla_tools.agent.rollout import Rollout, RolloutMode
from vnla_tools.agent.trainer import train
from vnla_tools.agent.vocab import read_vocab
from vnla_tools.errors import DataError
from vnla_tools.io.connectivity import load_graphs
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.nav.actions import DOWN, END, FORWARD, LEFT, RIGHT, UP

TOL = 1e-4


@pytest.fixture(scope="session")
def original(original_reference: Path) -> dict:
    return torch.load(original_reference / CHECKPOINT, weights_only=False)


def _gz(path: Path):
    with gzip.open(path, "rt") as handle:
        return json.load(handle)


# --- the run folder -------------------------------------------------------------------------


def test_import_writes_a_run_folder(original_run: Path, original_reference: Path, original: dict) -> None:
    config = run_config(original_run)
    hp = original["hparams"]
    assert (
        config.model.hidden_size,
        config.model.word_embed_size,
        config.model.ask_hidden_size,
        config.training.batch_size,
    ) == (128, 64, 128, 20)
    assert config.episode.max_ask_budget == hp.max_ask_budget == 20 and config.episode.verbal_hard_repeats == "drop"
    assert read_vocab(original_run / "vocab.txt").tokens == original["vocab"]
    manifest = json.loads((original_run / "manifest.json").read_text())
    source = manifest["imported_from"]
    assert source["sha256"] == hashlib.sha256((original_reference / CHECKPOINT).read_bytes()).hexdigest()
    assert source["iteration"] == 400
    record = manifest["hparam_mapping"]
    assert set(record["mapped"]) | set(record["ignored"]) == set(vars(hp))
    state = load_checkpoint(original_run / "checkpoints" / "last.pt")
    for name, toolkit in WEIGHT_TABLE:
        assert torch.equal(state["model"][toolkit], original["model_state_dict"][name]), name
    assert set(state["original_unused"]) == {"encoder.encoder2decoder.weight", "encoder.encoder2decoder.bias"}
    assert (original_run / "checkpoints" / "best_val_seen.pt").exists()


# --- parity ---------------------------------------------------------------------------------


AGENT_OF_TRIPLE = {(0, -1, 0): LEFT, (0, 1, 0): RIGHT, (0, 0, 1): UP, (0, 0, -1): DOWN, (0, 0, 0): END}


def test_evaluate_no_ask_walks_the_original_trajectories(
    original_run: Path, original_root: DataRoot, original_reference: Path, tmp_path: Path
) -> None:
    config = run_config(original_run)
    metrics, out = evaluate(
        original_root,
        config,
        split="test_unseen",
        seeds=DEFAULT_SEEDS[:2],
        ask_policy="none",
        run_dir=original_run,
        out_dir=tmp_path / "eval",
        progress=False,
    )
    episodes = pd.read_parquet(out / "episodes.parquet")
    results = _gz(original_reference / "results_noask_test_unseen.json.gz")
    assert len(episodes) == 2 * len(results) == 300
    for seed, group in episodes.groupby("seed"):
        ours = {row.task_id: row for row in group.itertuples()}
        assert set(ours) == {r["instr_id"] for r in results}
        for item in results:
            row = ours[item["instr_id"]]
            assert list(row.trajectory) == [p[0] for p in item["trajectory"]], (seed, item["instr_id"])
            kinds = [FORWARD if t[0] >= 1 else AGENT_OF_TRIPLE[tuple(t)] for t in item["agent_nav"]]
            assert list(row.actions) == kinds, (seed, item["instr_id"])
    printed = json.loads((original_reference / "score_summaries_test_unseen.json").read_text())["noask_unseen"][
        "multi_seed_summary_printed"
    ]
    for key in ("success_rate", "oracle_rate", "room_success_rate"):
        assert abs(100 * metrics[key] - printed[key]["mean"]) <= 0.005
    for key in ("nav_error", "length", "steps"):
        assert abs(metrics[key] - printed[key]["mean"]) <= 0.005


def test_decoder_logits_equal_the_originals_at_every_step(
    original_run: Path, original_root: DataRoot, original_reference: Path
) -> None:
    """Every captured episode of the 5 seeds, with the original's help budgets (an ask-head input)."""
    config = run_config(original_run)
    capture = _gz(original_reference / "logits_noask_test_unseen.json.gz")
    data = AgentData(original_root, config)
    data.load_scans(["train", "test_unseen"])
    tasks = {t.instr_id: t for t in data.tasks("test_unseen")}
    vocab = read_vocab(original_run / "vocab.txt")
    model = VNLAModel(config, len(vocab))
    model.load_state_dict(load_checkpoint(original_run / "checkpoints" / "last.pt")["model"])
    model.eval()
    rollout = Rollout(model, vocab, config)
    calls: list[dict] = []
    decode = model.decode

    def recording_decode(prev_action, ask, feature, h, c, ctx, mask, cov, nav_mask, budget=None, extra=None):
        out = decode(prev_action, ask, feature, h, c, ctx, mask, cov, nav_mask, budget=budget, extra=extra)
        calls.append(
            {
                "nav_in": prev_action.clone(),
                "ask_in": ask.clone(),
                "budget": None if budget is None else budget.clone(),
                "nav": out.nav_logits.clone(),
                "ask": None if out.ask_logits is None else out.ask_logits.clone(),
            }
        )
        return out

    model.decode = recording_decode
    compared = 0
    worst = 0.0
    for run in capture["runs"]:
        order = run["episode_order"]
        episodes = [run["episodes"][iid] for iid in order]
        batch_tasks = [tasks[iid] for iid in order]
        budgets = np.asarray(data.time_budgets(batch_tasks, "eval"))
        assert budgets.tolist() == [e["traj_len"] for e in episodes]  # the evaluation time budget rule
        batch = EpisodeBatch(
            data.simulator(),
            data.features,
            batch_tasks,
            budgets,
            EnvSettings.from_config(config),
            np.random.default_rng(0),
        )
        batch.ask_budget = np.array([e["max_queries"] for e in episodes], dtype=np.int64)
        batch.queries_unused = batch.ask_budget.copy()
        calls.clear()
        with torch.no_grad():
            rollout(batch, RolloutMode("model", "none"), torch.Generator(), np.random.default_rng(0))
        first = {
            k: torch.stack([c[k] for c in calls[0::2]]).numpy() for k in ("nav_in", "ask_in", "budget", "nav", "ask")
        }
        second = {k: torch.stack([c[k] for c in calls[1::2]]).numpy() for k in ("nav_in", "ask_in", "nav")}
        for row, episode in enumerate(episodes):
            steps = episode["steps"]
            t = np.array([step["t"] for step in steps])
            for ours, key in (
                (first["nav_in"], "pass1_nav_in"),
                (first["ask_in"], "pass1_ask_in"),
                (first["budget"], "pass1_budget"),
                (second["nav_in"], "pass2_nav_in"),
                (second["ask_in"], "pass2_ask_in"),
            ):
                assert ours[t, row].tolist() == [step[key] for step in steps], (run["seed"], episode["instr_id"], key)
            for ours, key in (
                (first["nav"], "pass1_nav_logit"),
                (first["ask"], "ask_logit"),
                (second["nav"], "nav_logit"),
            ):
                want = np.array([[float(x) for x in step[key]] for step in steps], dtype=np.float64)
                got = ours[t, row].astype(np.float64)
                assert (np.isinf(got) == np.isinf(want)).all(), (run["seed"], episode["instr_id"], key)
                finite = ~np.isinf(want)
                diff = float(np.abs(got[finite] - want[finite]).max())
                worst = max(worst, diff)
                assert diff <= TOL, (run["seed"], episode["instr_id"], key, diff)
                compared += len(steps)
            ids = batch.sim.tables.graphs[batch_tasks[row].scan].ids
            assert [ids[v] for v in batch.trajectory[row]] == [p[0] for p in episode["agent_path"]]
    assert compared == 3 * sum(len(e["steps"]) for r in capture["runs"] for e in r["episodes"].values())
    assert worst < TOL


@pytest.mark.parametrize(
    "name,key",
    [("results_noask_test_unseen.json.gz", "noask_unseen"), ("results_learned_test_unseen.json.gz", "learned_unseen")],
)
def test_score_reproduces_what_the_original_printed(
    name: str, key: str, original_root: DataRoot, original_reference: Path, tmp_path: Path
) -> None:
    metrics = score_results(
        original_reference / name,
        original_root.task_file("asknav", "test_unseen"),
        original_root,
        tmp_path / "score",
        seed=983,
    )
    printed = json.loads((original_reference / "score_summaries_test_unseen.json").read_text())[key][
        "per_seed_printed (seeds 123,435,6757,867,983)"
    ][-1]
    stats = metrics["original_ask_stats"]
    for field in ("success_rate", "oracle_rate", "room_success_rate", "agent_ratio", "teacher_ratio"):
        value = stats[field] if field in stats else metrics[field]
        assert abs(value - printed[field]) <= 0.0005 + 1e-9, field
    for field in ("nav_error", "oracle_error", "length", "steps"):
        assert abs(metrics[field] - printed[field]) <= 0.005 + 1e-9, field
    assert abs(stats["queries_per_ep"] - printed["queries_per_ep"]) <= 0.05
    episodes = pd.read_parquet(tmp_path / "score" / "episodes.parquet")
    results = _gz(original_reference / name)
    assert [len(a) for a in episodes["ask_steps"]] == [sum(x == 1 for x in r["agent_ask"]) for r in results]


# --- training continues ---------------------------------------------------------------------


def test_train_resume_continues_an_imported_run(original_run: Path, original_root: DataRoot, tmp_path: Path) -> None:
    import shutil

    run = tmp_path / "run"
    shutil.copytree(original_run, run)
    last = run / "checkpoints" / "last.pt"
    state = load_checkpoint(last)
    state["config"]["val_max_tasks"] = 20  # keep the validation at the end short
    save_checkpoint(state, last)
    before = {k: v.clone() for k, v in state["model"].items()}
    summary = train(state["config"], original_root, run, resume=True, n_iters=402, progress=False)
    assert summary.iterations == 402
    after = load_checkpoint(last)
    assert after["iteration"] == 402
    assert any(not torch.equal(before[k], after["model"][k]) for k in before)
    assert int(after["optimizer"]["state"][0]["step"]) == int(state["optimizer"]["state"][0]["step"]) + 2


# --- refusals -------------------------------------------------------------------------------


class Intruder:
    """A class a checkpoint must not make the importer load (unpickling it would leave a marker file)."""

    def __setstate__(self, state):
        Path("/tmp/vnla-import-must-not-run").touch()


def _tampered(original: dict, tmp_path: Path, change) -> Path:
    ckpt = {k: v for k, v in original.items()}
    ckpt["model_state_dict"] = dict(original["model_state_dict"])
    change(ckpt)
    path = tmp_path / "tampered.ckpt"
    torch.save(ckpt, path)
    return path


@pytest.mark.parametrize(
    "change,message",
    [
        (
            lambda c: c["model_state_dict"].__setitem__(
                "decoder.nav_head.weight", c["model_state_dict"].pop("decoder.nav_predictor.weight")
            ),
            r"missing decoder\.nav_predictor\.weight.*unexpected decoder\.nav_head\.weight",
        ),
        (
            lambda c: c["model_state_dict"].__setitem__("decoder.ask_predictor.3.bias", torch.zeros(3)),
            r"decoder\.ask_predictor\.3\.bias has shape \(3,\), expected \(2,\)",
        ),
        (lambda c: c.__setitem__("data_idx", Intruder()), r"references 'test_original_import\.Intruder'"),
        (
            lambda c: (
                setattr(c["hparams"], "bidirectional", True)
                or c.__setitem__("hparams", argparse.Namespace(**vars(c["hparams"])))
            ),
            r"bidirectional",
        ),
    ],
    ids=["renamed", "shape", "foreign-class", "hparam"],
)
def test_tampered_checkpoints_are_refused_and_nothing_written(
    original: dict, tmp_path: Path, change, message: str
) -> None:
    marker = Path("/tmp/vnla-import-must-not-run")
    marker.unlink(missing_ok=True)
    saved = original["hparams"]
    original = dict(original, hparams=argparse.Namespace(**vars(saved)))
    path = _tampered(original, tmp_path, change)
    out = tmp_path / "run"
    with pytest.raises(DataError, match=message):
        import_checkpoint(path, out)
    assert not out.exists() and not marker.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["tampered.ckpt"]


def test_mp_is_refused_and_a_wrong_kind_named(original_reference: Path, tmp_path: Path) -> None:
    with pytest.raises(DataError, match="multi-priority agent"):
        import_checkpoint(original_reference / CHECKPOINT, tmp_path / "mp", kind="mp")
    with pytest.raises(DataError, match="those of a vnla checkpoint, not of --kind oc"):
        import_checkpoint(original_reference / CHECKPOINT, tmp_path / "oc", kind="oc")
    assert not any(tmp_path.iterdir())


# --- score refusals -------------------------------------------------------------------------


def _write(tmp_path: Path, items: list) -> Path:
    path = tmp_path / "results.json"
    path.write_text(json.dumps(items))
    return path


def test_score_locates_bad_results(original_root: DataRoot, original_reference: Path, tmp_path: Path) -> None:
    items = _gz(original_reference / "results_noask_test_unseen.json.gz")
    tasks = original_root.task_file("asknav", "test_unseen")
    out = tmp_path / "out"
    bad = [dict(i) for i in items]
    bad[3] = dict(bad[3], instr_id="999999_0")
    with pytest.raises(DataError, match=r"item 3: instr_id 999999_0 is not a task"):
        score_results(_write(tmp_path, bad), tasks, original_root, out)
    with pytest.raises(DataError, match=r"have no results item"):
        score_results(_write(tmp_path, items[:-1]), tasks, original_root, out)
    bad = [dict(i) for i in items]
    other = next(
        i["trajectory"][0]
        for i in items
        if i["scan"] == bad[5]["scan"] and i["trajectory"][0][0] != bad[5]["trajectory"][0][0]
    )
    bad[5] = dict(bad[5], trajectory=[other] + bad[5]["trajectory"][1:])
    with pytest.raises(DataError, match=r"item 5 .*starts at"):
        score_results(_write(tmp_path, bad), tasks, original_root, out)
    bad = [dict(i) for i in items]
    graph = load_graphs(original_root, [bad[7]["scan"]])[bad[7]["scan"]]
    start = graph.index[bad[7]["trajectory"][0][0]]
    far = graph.ids[int(np.argmax(graph.distances[start]))]
    bad[7] = dict(
        bad[7],
        trajectory=bad[7]["trajectory"][:1] + [[far, 0.0, 0.0]],
        agent_nav=[[1, 0, 0]],
        agent_ask=[0],
        teacher_ask=[0],
        teacher_ask_reason=["pass"],
    )
    with pytest.raises(DataError, match=r"item 7 .*step 0 .* is not an edge"):
        score_results(_write(tmp_path, bad), tasks, original_root, out)
    assert not out.exists()


# --- VNLA_OC ---------------------------------------------------------------------------------


def _oc_checkpoint(original: dict, tmp_path: Path) -> tuple[Path, Path]:
    """The reference checkpoint grown into a VNLA_OC one: a detection head (2048 -> 1024 -> 512 -> 320)
    and 320 more decoder LSTM inputs, drawn from a seeded generator; a random 320 x 320 matrix."""
    gen = torch.Generator().manual_seed(7)
    state = dict(original["model_state_dict"])
    for i, (n_in, n_out) in zip((0, 3, 6), ((2048, 1024), (1024, 512), (512, 320))):
        state[f"decoder.object_detection.detection.{i}.weight"] = (torch.rand(n_out, n_in, generator=gen) - 0.5) * (
            2 / n_in**0.5
        )
        state[f"decoder.object_detection.detection.{i}.bias"] = (torch.rand(n_out, generator=gen) - 0.5) * 0.1
    w = state["decoder.lstm.weight_ih_l0"]
    state["decoder.lstm.weight_ih_l0"] = torch.cat([w, (torch.rand(w.shape[0], 320, generator=gen) - 0.5) * 0.2], dim=1)
    hparams = argparse.Namespace(**vars(original["hparams"]), num_detection_layers=2)
    optim = {
        "state": {},
        "param_groups": [dict(original["optim_state_dict"]["param_groups"][0], params=list(range(len(state))))],
    }
    path = tmp_path / "oc_learned_val_seen.ckpt"
    torch.save(dict(original, model_state_dict=state, hparams=hparams, optim_state_dict=optim), path)
    matrix = tmp_path / "matrix.pt"
    torch.save(torch.rand(320, 320, generator=gen) / 16, matrix)
    return path, matrix


def test_oc_checkpoint_imports_and_matches_an_independent_forward(
    original: dict, original_root: DataRoot, tmp_path: Path
) -> None:
    from original_reference import max_logit_difference, recompute, toolkit_logits

    path, matrix = _oc_checkpoint(original, tmp_path)
    with pytest.raises(DataError, match="needs the co-occurrence matrix"):
        import_checkpoint(path, tmp_path / "no_matrix")
    run = tmp_path / "oc_run"
    manifest = import_checkpoint(path, run, com_matrix=matrix)
    assert manifest["imported_from"]["kind"] == "oc" and manifest["com_matrix"]["shape"] == [320, 320]
    budgets = {
        t: 2
        for t in [f"{i['path_id']}_0" for i in json.loads(original_root.task_file("asknav", "test_unseen").read_text())]
    }
    ours = toolkit_logits(original_root.path, run, "test_unseen", budgets, limit=40)
    theirs = recompute(original_root.path, "test_unseen", budgets, checkpoint=path, matrix=matrix, limit=40)
    assert set(ours) == set(theirs) and len(ours) == 40
    for iid, rec in theirs.items():
        assert ours[iid]["path"] == rec["path"], iid
        for key in ("nav1", "ask", "nav2"):
            assert max_logit_difference(ours[iid][key], rec[key]) <= TOL, (iid, key)
