"""An independent recomputation of the original VNLA evaluation with asks off, for parity checks.

It shares nothing with ``vnla_tools.agent`` (model, import mapping, env, rollout, vocabulary,
time budgets, feature store): the model is rebuilt with the original's module structure and
parameter names and loaded *strictly* from the original checkpoint; features are recomputed by
the reference's own ``make_features.py``; instructions are encoded from the checkpoint's
vocabulary; the evaluation time budgets are recomputed from the train task file with
``scipy.stats.sem``. It uses only the navigation layer below the agent (``vnla_tools.nav``: the
simulator proven against MatterSim, and the forward reinterpretation proven against the
original teacher) and the graph reader.

Run: ``python tests/original_reference.py --data ROOT --run RUN_DIR --splits val_seen,test_seen``
compares ``vnla evaluate --ask-policy none`` of the imported run with this recomputation:
every trajectory viewpoint for viewpoint and every step's navigation and ask logits (the
toolkit's decoder hooked as in the tests, the same help budgets fed to both).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import scipy.stats
import torch
from torch import nn

from vnla_tools.io.connectivity import load_graphs
from vnla_tools.nav.actions import agent_to_sim
from vnla_tools.nav.sim import BatchSimulator, NavTables

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "golden" / "original_vnla"
CHECKPOINT = REFERENCE / "main_learned_nav_sample_ask_teacher_val_seen.ckpt"
NAV_START, ASK_START, FORWARD, END = 6, 2, 4, 5


class Encoder(nn.Module):
    def __init__(self, vocab: int, embed: int, hidden: int) -> None:
        super().__init__()
        self.embedding = nn.Embedding(vocab, embed, padding_idx=0)
        self.lstm = nn.LSTM(embed, hidden, 1, batch_first=True)
        self.encoder2decoder = nn.Linear(hidden, hidden)  # present in the file, its output unused

    def forward(self, ids: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        order = torch.argsort(lengths, descending=True, stable=True)
        packed = nn.utils.rnn.pack_padded_sequence(self.embedding(ids[order]), lengths[order], batch_first=True)
        out, _ = self.lstm(packed)
        ctx, _ = nn.utils.rnn.pad_packed_sequence(out, batch_first=True)
        return ctx[torch.argsort(order)]


class Attention(nn.Module):
    def __init__(self, dim: int, cov: int) -> None:
        super().__init__()
        self.linear_in = nn.Linear(dim, dim, bias=False)
        self.linear_out = nn.Linear(2 * dim, dim, bias=False)
        self.cov_rnn = nn.GRU(2 * dim + 1, cov, 1)
        self.cov_linear = nn.Linear(cov, dim)


class ObjectDetection(nn.Module):
    """VNLA_OC's COM module: sigmoid(detection(feature)) @ matrix."""

    def __init__(self, hp: argparse.Namespace, matrix: torch.Tensor) -> None:
        super().__init__()
        d = hp.img_feature_size
        self.matrix = matrix
        self.detection = nn.Sequential(
            nn.Linear(d, d // 2),
            nn.ReLU(),
            nn.Dropout(hp.dropout_ratio),
            nn.Linear(d // 2, d // 4),
            nn.ReLU(),
            nn.Dropout(hp.dropout_ratio),
            nn.Linear(d // 4, matrix.shape[0]),
            nn.Sigmoid(),
        )

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        return self.detection(feat) @ self.matrix


class Decoder(nn.Module):
    def __init__(self, hp: argparse.Namespace, matrix: torch.Tensor | None = None) -> None:
        super().__init__()
        h = hp.hidden_size
        extra = 0
        if matrix is not None:
            self.object_detection = ObjectDetection(hp, matrix)
            extra = matrix.shape[0]
        self.nav_embedding = nn.Embedding(8, hp.nav_embed_size, padding_idx=0)
        self.ask_embedding = nn.Embedding(4, hp.ask_embed_size)
        self.budget_embedding = nn.Embedding(hp.max_ask_budget, hp.budget_embed_size)
        self.lstm = nn.LSTM(hp.nav_embed_size + hp.ask_embed_size + hp.img_feature_size + extra, h, 1)
        self.attention_layer = Attention(h, hp.coverage_size)
        self.nav_predictor = nn.Linear(h, 6)
        self.ask_predictor = nn.Sequential(
            nn.Linear(2 * h + 6 + hp.img_feature_size + hp.budget_embed_size, h),
            nn.ReLU(),
            nn.Dropout(hp.dropout_ratio),
            nn.Linear(h, 2),
        )

    def step(self, nav_in, ask_in, feat, state, ctx, ctx_mask, cov, nav_mask, budget=None, ask_mask=None):
        """One pass: (new state, new coverage, nav logit, ask logit or None)."""
        parts = [self.nav_embedding(nav_in), self.ask_embedding(ask_in), feat]
        if hasattr(self, "object_detection"):
            parts.append(self.object_detection(feat))
        x = torch.cat(parts, 1)
        out, state = self.lstm(x.unsqueeze(0), state)
        h = out.squeeze(0)
        att = self.attention_layer
        context = ctx + att.cov_linear(cov)
        scores = torch.bmm(context, att.linear_in(h).unsqueeze(2)).squeeze(2).masked_fill(ctx_mask, -math.inf)
        alpha = torch.softmax(scores, 1)
        h_tilde = torch.tanh(att.linear_out(torch.cat([torch.bmm(alpha.unsqueeze(1), context).squeeze(1), h], 1)))
        b, n, d = context.shape
        gru_in = torch.cat(
            [context.reshape(b * n, d), h.unsqueeze(1).expand(b, n, d).reshape(b * n, d), alpha.reshape(b * n, 1)], 1
        )
        new_cov, _ = att.cov_rnn(gru_in.unsqueeze(0), cov.reshape(1, b * n, -1))
        nav_logit = self.nav_predictor(h_tilde).masked_fill(nav_mask, -math.inf)
        ask_logit = None
        if budget is not None:
            ask_in_vec = torch.cat([h_tilde, h, feat, torch.softmax(nav_logit, 1), self.budget_embedding(budget)], 1)
            ask_logit = self.ask_predictor(ask_in_vec).masked_fill(ask_mask, -math.inf)
        return state, new_cov.reshape(b, n, -1), nav_logit, ask_logit


class OriginalModel(nn.Module):
    def __init__(self, hp: argparse.Namespace, vocab: int, matrix: torch.Tensor | None = None) -> None:
        super().__init__()
        self.encoder = Encoder(vocab, hp.word_embed_size, hp.hidden_size)
        self.decoder = Decoder(hp, matrix)


def _features():
    spec = importlib.util.spec_from_file_location("make_features", REFERENCE / "make_features.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    offsets = np.random.RandomState(20190601).standard_normal((36, 2048))
    cache: dict[tuple[str, str], np.ndarray] = {}

    def lookup(scan: str, viewpoint: str, view: int) -> np.ndarray:
        if (scan, viewpoint) not in cache:
            cache[scan, viewpoint] = module.make_feature(scan, viewpoint, offsets)
        return cache[scan, viewpoint][view]

    return lookup


def eval_budgets(root: Path, max_len: int) -> dict[tuple[str, str], int]:
    lengths: dict[tuple[str, str], list[int]] = {}
    for item in json.loads((root / "asknav" / "asknav_train.json").read_text()):
        lengths.setdefault((item["start_region_name"], item["end_region_name"]), []).extend(
            len(t) for t in item["trajectories"]
        )
    return {k: min(max_len, float(np.average(v) + 1.95 * scipy.stats.sem(v))) for k, v in lengths.items()}


def episodes(root: Path, split: str) -> list[dict]:
    out = []
    for item in json.loads((root / "asknav" / f"asknav_{split}.json").read_text()):
        for j, text in enumerate(item["instructions"]):
            out.append(
                {
                    "instr_id": f"{item['path_id']}_{j}",
                    "scan": item["scan"],
                    "start": item["paths"][0][0],
                    "heading": item["heading"],
                    "goals": [p[-1] for p in item["paths"]],
                    "instruction": text,
                    "key": (item["start_region_name"], item["end_region_name"]),
                }
            )
    return out


def recompute(
    root: Path,
    split: str,
    budgets_of: dict[str, int],
    checkpoint: Path = CHECKPOINT,
    matrix: Path | None = None,
    limit: int | None = None,
) -> dict[str, dict]:
    """instr_id -> {path, nav1, ask, nav2} of the original no-ask evaluation, all episodes in one batch.

    ``matrix``: a VNLA_OC checkpoint's co-occurrence matrix file; ``limit``: the first episodes only.
    """
    raw = torch.load(checkpoint, weights_only=False)
    hp, vocab = raw["hparams"], raw["vocab"]
    model = OriginalModel(hp, len(vocab), None if matrix is None else torch.load(matrix).float())
    model.load_state_dict(raw["model_state_dict"], strict=True)
    model.eval()
    index = {w: i for i, w in enumerate(vocab)}
    eps = episodes(root, split)[:limit]
    table = eval_budgets(root, hp.max_episode_length)
    traj_len = np.array(
        [min(hp.max_episode_length, int(round(table.get(e["key"], hp.max_episode_length)))) for e in eps]
    )
    queries = np.array([budgets_of[e["instr_id"]] for e in eps])
    seqs = [[index.get(w, 1) for w in e["instruction"].split()[::-1]] + [2] for e in eps]
    width = max(map(len, seqs))
    ids = torch.zeros(len(eps), width, dtype=torch.long)
    for r, s in enumerate(seqs):
        ids[r, : len(s)] = torch.tensor(s)
    lengths = torch.tensor([len(s) for s in seqs])
    graphs = load_graphs(root, sorted({e["scan"] for e in eps}))
    sim = BatchSimulator(NavTables.build(graphs))
    sim.new_episodes([e["scan"] for e in eps], [e["start"] for e in eps], [e["heading"] for e in eps])
    goal_width = max(len(e["goals"]) for e in eps)
    goals = np.full((len(eps), goal_width), -1, dtype=np.intp)
    for r, e in enumerate(eps):
        goals[r, : len(e["goals"])] = [graphs[e["scan"]].ix(v) for v in e["goals"]]
    feature = _features()
    records = {e["instr_id"]: {"path": [e["start"]], "nav1": [], "ask": [], "nav2": []} for e in eps}
    ended = np.zeros(len(eps), dtype=bool)
    b = len(eps)
    with torch.no_grad():
        ctx = model.encoder(ids, lengths)
        mask = ids[:, : ctx.shape[1]] == 0
        cov = torch.zeros(b, ctx.shape[1], hp.coverage_size)
        state = None
        nav_in = torch.full((b,), NAV_START, dtype=torch.long)
        ask_in = torch.full((b,), ASK_START, dtype=torch.long)
        for t in range(int(traj_len.max())):
            names = sim.viewpoint_ids()
            feat = torch.from_numpy(
                np.stack([feature(e["scan"], names[r], int(sim.view_index[r])) for r, e in enumerate(eps)]).astype(
                    np.float32
                )
            )
            nav_mask = torch.zeros(b, 6, dtype=torch.bool)
            nav_mask[:, FORWARD] = torch.from_numpy(sim.nav_count <= 1)
            ask_mask = torch.zeros(b, 2, dtype=torch.bool)
            ask_mask[:, 1] = torch.from_numpy(queries <= 0)
            budget = torch.from_numpy(queries)
            _, _, nav1, ask = model.decoder.step(
                nav_in, ask_in, feat, state, ctx, mask, cov, nav_mask, budget, ask_mask
            )
            ask_in = torch.zeros(b, dtype=torch.long)
            state, cov, nav2, _ = model.decoder.step(nav_in, ask_in, feat, state, ctx, mask, cov, nav_mask)
            action = nav2.argmax(1).numpy()
            triples = agent_to_sim(sim, action, goals)
            sim.make_actions(triples)
            after = sim.viewpoint_ids()
            for r, e in enumerate(eps):
                if not ended[r]:
                    rec = records[e["instr_id"]]
                    rec["path"].append(after[r])
                    rec["nav1"].append(nav1[r].tolist())
                    rec["ask"].append(ask[r].tolist())
                    rec["nav2"].append(nav2[r].tolist())
                    if action[r] == END or t >= traj_len[r] - 1:
                        ended[r] = True
            nav_in = torch.from_numpy(action.astype(np.int64))
            if ended.all():
                break
    return records


def toolkit_logits(
    root: Path, run: Path, split: str, budgets_of: dict[str, int], limit: int | None = None
) -> dict[str, dict]:
    """instr_id -> {nav1, ask, nav2} from the toolkit's rollout of the imported run (decoder hooked), one batch."""
    from vnla_tools.agent.checkpoint import load_checkpoint
    from vnla_tools.agent.com_module import build_com_module
    from vnla_tools.agent.data import AgentData
    from vnla_tools.agent.env import EnvSettings, EpisodeBatch
    from vnla_tools.agent.evaluator import run_config
    from vnla_tools.agent.model import VNLAModel
    from vnla_tools.agent.rollout import Rollout, RolloutMode
    from vnla_tools.agent.vocab import read_vocab
    from vnla_tools.io.dataroot import DataRoot

    config = run_config(run)
    data = AgentData(DataRoot(root), config)
    data.load_scans(["train", split])
    tasks = data.tasks(split)[:limit]
    vocab = read_vocab(run / "vocab.txt")
    model = VNLAModel(
        config,
        len(vocab),
        build_com_module(
            config.com.settings, config.model.img_feature_size, config.model.dropout_ratio, DataRoot(root)
        ),
    )
    model.load_state_dict(load_checkpoint(run / "checkpoints" / "last.pt")["model"])
    model.eval()
    calls = []
    decode = model.decode

    def hooked(*args, **kwargs):
        out = decode(*args, **kwargs)
        calls.append((out.nav_logits.clone(), None if out.ask_logits is None else out.ask_logits.clone()))
        return out

    model.decode = hooked
    batch = EpisodeBatch(
        data.simulator(),
        data.features,
        tasks,
        np.asarray(data.time_budgets(tasks, "eval")),
        EnvSettings.from_config(config),
        np.random.default_rng(0),
    )
    batch.ask_budget = np.array([budgets_of[t.instr_id] for t in tasks], dtype=np.int64)
    batch.queries_unused = batch.ask_budget.copy()
    with torch.no_grad():
        Rollout(model, vocab, config)(batch, RolloutMode("model", "none"), torch.Generator(), np.random.default_rng(0))
    out = {}
    for r, task in enumerate(tasks):
        steps = len(batch.actions[r])
        out[task.instr_id] = {
            "nav1": [calls[2 * t][0][r].tolist() for t in range(steps)],
            "ask": [calls[2 * t][1][r].tolist() for t in range(steps)],
            "nav2": [calls[2 * t + 1][0][r].tolist() for t in range(steps)],
            "path": [data.graphs[task.scan].ids[v] for v in batch.trajectory[r]],
        }
    return out


def max_logit_difference(a: list[list[float]], b: list[list[float]]) -> float:
    x, y = np.array(a, dtype=np.float64), np.array(b, dtype=np.float64)
    if x.shape != y.shape or not (np.isinf(x) == np.isinf(y)).all():
        return math.inf
    finite = ~np.isinf(x)
    return float(np.abs(x[finite] - y[finite]).max()) if finite.any() else 0.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--splits", default="val_seen,val_unseen,test_seen")
    parser.add_argument("--work", type=Path, required=True, help="folder for the toolkit's evaluation output")
    args = parser.parse_args()
    failures = 0
    for split in args.splits.split(","):
        out = args.work / split
        subprocess.run(
            [
                str(Path(sys.executable).parent / "vnla"),
                "evaluate",
                "--data",
                str(args.data),
                "--run",
                str(args.run),
                "--split",
                split,
                "--ask-policy",
                "none",
                "--seeds",
                "1",
                "--out",
                str(out),
            ],
            check=True,
            stderr=subprocess.DEVNULL,
        )
        toolkit = pd.read_parquet(out / "episodes.parquet")
        budgets = dict(zip(toolkit["task_id"], toolkit["ask_budget"].astype(int)))
        reference = recompute(args.data, split, budgets)
        walked = {row.task_id: list(row.trajectory) for row in toolkit.itertuples()}
        paths_differ = [iid for iid, rec in reference.items() if walked.get(iid) != rec["path"]]
        logits = toolkit_logits(args.data, args.run, split, budgets)
        worst = 0.0
        steps = 0
        for iid, rec in reference.items():
            for key in ("nav1", "ask", "nav2"):
                worst = max(worst, max_logit_difference(rec[key], logits[iid][key]))
            steps += len(rec["nav2"])
        ok = not paths_differ and worst <= 1e-4
        failures += not ok
        print(
            f"{split}: {len(reference)} episodes, {steps} steps: trajectories differ on {len(paths_differ)}"
            f"{' (first ' + paths_differ[0] + ')' if paths_differ else ''}; worst logit difference {worst:.3g} -> {'OK' if ok else 'DIFFERENT'}"
        )
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
